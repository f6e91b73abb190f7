"""The cost of subnormal floats in a trained model's training step, with and without `flush_denormal`.

    .venv/bin/python -m benchmarks.bench_subnormals [CKPT ...] [--steps 4] [--repeats 2]

Without a checkpoint (as `make bench` runs it) it first trains the default run, `python train.py` (10
epochs of Wayformer-tiny + awta_auto on the synthetic split, ~7-15 CPU-minutes), in a temporary folder and
measures its `last.ckpt`: the row BENCHMARKS.md reports.

For each checkpoint of a `train.py` run (its model and AdamW state; the run's own resolved config beside
it), forward + loss + backward of real batches of its training split, with torch's flush-to-zero off and
on, interleaved `--repeats` times in this one process (one thread: set before the thread pool exists, so
the mode holds). Reported: CPU seconds per step (user + sys, robust to other jobs), and the count of
subnormal values in the parameters and the optimizer state. A model at init has none; trained ones
produce them in activations and gradients (SELU / softmax underflow), where x86 arithmetic on them is
~20x slower (conf/train.yaml `flush_denormal`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

OUT = Path(__file__).parent / "results" / "bench_subnormals.json"


def subnormal_count(tensors) -> int:
    n = 0
    for t in tensors:
        if torch.is_tensor(t) and t.is_floating_point():
            n += int(((t != 0) & (t.abs() < torch.finfo(t.dtype).tiny)).sum())
    return n


def measure(ckpt_path: Path, steps: int, repeats: int) -> dict:
    from omegaconf import OmegaConf

    from unitraj_awta.checkpoints import verify_checkpoint
    from unitraj_awta.data.dataset import SampleDataset, collate_samples
    from unitraj_awta.losses.schedules import Progress
    from unitraj_awta.module import ForecastModule
    from unitraj_awta.optim import configure_optimization, split_model_config

    run_dir = ckpt_path.parent.parent
    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    ckpt = verify_checkpoint(str(ckpt_path))
    module = ForecastModule.from_config(cfg)
    module.load_state_dict(ckpt["state_dict"])
    module.on_load_checkpoint(ckpt)  # the loss method's own state (e.g. the measured T0 of T0=auto)
    optim = split_model_config(cfg.model)[1]
    if "optimizer" not in optim:
        raise ValueError(f"{run_dir}/resolved_config.yaml has no model.optimizer")
    optimizer = configure_optimization(optim, module.parameters())["optimizer"]
    optimizer.load_state_dict(ckpt["optimizer_states"][0])
    state = [v for s in optimizer.state.values() for v in s.values()]
    data = SampleDataset(cfg.data.train_dir)
    batches = [collate_samples([data[i] for i in range(j * 32, j * 32 + 32)]) for j in range(steps)]
    progress_epoch = int(ckpt.get("epoch", 0))
    progress = Progress(epoch=progress_epoch, step=int(ckpt.get("global_step", 0)),
                        max_epochs=int(cfg.trainer.max_epochs), max_steps=None)
    rows: dict[str, list[float]] = {"off": [], "on": []}
    for _ in range(repeats):
        for mode in ("off", "on"):
            torch.set_flush_denormal(mode == "on")
            start = time.process_time()
            for batch in batches:
                pred = module.model(batch)
                loss, _ = module.objective(pred, batch, progress)
                optimizer.zero_grad()
                loss.backward()
            rows[mode].append((time.process_time() - start) / len(batches))
    torch.set_flush_denormal(False)
    off, on = min(rows["off"]), min(rows["on"])
    return {"checkpoint": str(ckpt_path), "epoch": progress_epoch, "model": cfg.model._target_,
            "subnormal_params": subnormal_count(module.parameters()), "subnormal_optimizer_state": subnormal_count(state),
            "cpu_s_per_step_flush_off": off, "cpu_s_per_step_flush_on": on, "speedup": off / on}


def train_default_run(folder: Path) -> Path:
    """`python train.py` (the defaults) into `folder`; returns its last.ckpt."""
    root = Path(__file__).resolve().parents[1]
    run = folder / "run"
    subprocess.run([sys.executable, "train.py", f"hydra.run.dir={run}", f"paths.output_dir={folder}",
                    "logger=csv", "callbacks.plots=null", "trainer.enable_progress_bar=false"],
                   cwd=root, check=True)
    return run / "checkpoints" / "last.ckpt"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="*", type=Path)
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(1)
    from unitraj_awta.config_resolvers import register_resolvers

    register_resolvers()
    with tempfile.TemporaryDirectory() as tmp:
        checkpoints = args.checkpoints or [train_default_run(Path(tmp))]
        results = [measure(c, args.steps, args.repeats) for c in checkpoints]
    for r in results:
        print(json.dumps(r))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
