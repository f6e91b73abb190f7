"""Two CPU processes (ddp_spawn) give the same epoch metrics as one process on the same data and
weights: sums and counts are reduced, and the samples a DistributedSampler repeats are not counted."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from data_prep.splits import ensure_synthetic_splits

# end-to-end runs of train.py: among the longest of the suite (--durations); CI runs them
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]


def test_ddp_spawn_metrics_equal_single_process(tmp_path):
    import evaluate
    from unitraj_awta.data.cache import CacheReader

    run = tmp_path / "run"
    env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONPATH": str(REPO)}
    # 6 validation scenes give an odd number of samples: two ranks need a repeated (padding) sample
    proc = subprocess.run(
        [sys.executable, "train.py", f"paths.data_dir={tmp_path / 'data'}", f"hydra.run.dir={run}", "logger=none",
         "data.synthetic.train_scenes=12", "data.synthetic.val_scenes=6", "data.batch_size=8",
         "data.val_batch_size=4", "trainer.max_epochs=1", "trainer.accelerator=cpu", "trainer.devices=2",
         "trainer.strategy=ddp_spawn", "trainer.num_sanity_val_steps=0", "callbacks.plots=null",
         "trainer.enable_progress_bar=false", "trainer.enable_model_summary=false"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    ddp = json.loads((run / "metrics.json").read_text())
    val_dir = next((tmp_path / "data").glob("synthetic_s0_*")) / "val"
    n_val = len(CacheReader(val_dir))
    assert n_val % 2 == 1, "the check needs an odd number of validation samples"
    assert ddp["count"] == n_val

    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("evaluate", [f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "output=null",
                                   "trainer.devices=1", "trainer.accelerator=cpu", "data.val_batch_size=5",
                                   "trainer.enable_progress_bar=false"])
    single = evaluate.evaluate(cfg)
    for key in ("minADE6", "minFDE6", "miss_rate", "brier_minFDE6", "wADE6", "wFDE6", "count"):
        assert single[key] == pytest.approx(ddp[key], rel=1e-6), key


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_nodes_one_process_each_metrics_equal_single_process(tmp_path):
    """`trainer.num_nodes=2`, one process per node, started externally as a cluster launcher does
    (MASTER_ADDR / MASTER_PORT / NODE_RANK / LOCAL_RANK / WORLD_SIZE, gloo on localhost): both ranks train
    together, the metrics equal a single process evaluating the same checkpoint."""

    import evaluate

    run = tmp_path / "run"
    data = [f"paths.data_dir={tmp_path / 'data'}", "data.synthetic.train_scenes=12", "data.synthetic.val_scenes=6",
            "data.batch_size=8", "data.val_batch_size=4"]
    # the split exists before the ranks start (each "node" has a local rank 0 that would prepare it)
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        ensure_synthetic_splits(OmegaConf.to_container(compose("train", data).data, resolve=True))
    args = [sys.executable, "train.py", *data, f"hydra.run.dir={run}", "logger=none", "trainer.max_epochs=1",
            "trainer.accelerator=cpu", "trainer.devices=1", "trainer.num_nodes=2", "trainer.strategy=ddp",
            "trainer.num_sanity_val_steps=0", "callbacks.plots=null", "trainer.enable_progress_bar=false",
            "trainer.enable_model_summary=false"]
    port = str(_free_port())
    procs = []
    for node in (0, 1):
        env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONPATH": str(REPO), "MASTER_ADDR": "127.0.0.1",
               "MASTER_PORT": port, "NODE_RANK": str(node), "LOCAL_RANK": "0", "WORLD_SIZE": "2",
               "OMP_NUM_THREADS": "1"}
        env.pop("SLURM_NTASKS", None)
        procs.append(subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True))
    outs = [p.communicate(timeout=900) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, out[-3000:] + err[-6000:]
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in outs[1][1] + outs[1][0]  # rank 1 joined as the second member
    ddp = json.loads((run / "metrics.json").read_text())
    assert len(json.loads((run / "machine.json").read_text())) == 1  # the launch is noted by rank 0 only
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("evaluate", [f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "output=null",
                                   "trainer.devices=1", "trainer.accelerator=cpu", "data.val_batch_size=5",
                                   "trainer.enable_progress_bar=false"])
    single = evaluate.evaluate(cfg)
    assert ddp["count"] == single["count"] and single["count"] % 2 == 1  # an odd count: one padded sample
    for key in ("minADE6", "minFDE6", "miss_rate", "brier_minFDE6", "wADE6", "wFDE6"):
        assert single[key] == pytest.approx(ddp[key], rel=1e-6), key
