"""The WTA-family study on synthetic multimodal scenes (issue 7, part 1), resumable run by run.

    python -m studies.wta run    [--models wayformer_tiny mtr_tiny mlp_reference]
                                          [--losses wta rwta ewta dac awta awta_auto]
                                          [--seeds 0 1 2] [--epochs 30] [--parallel 2]
    python -m studies.wta evaluate [RUN_DIR ...]   # eval.npz from a local checkpoint (run does it itself)
    python -m studies.wta report [--out docs/study]

`run` launches one `train.py -m` job per (model, loss, seed) that has not finished (its `metrics.json`,
rewritten after every validation, does not hold the last epoch yet). Each is a Hydra multirun of one job,
so each run is its own process and its own folder under `studies/results/wta/`; a killed run restarts from
its `last.ckpt`. All runs share one synthetic split (seed 0; 4,000 training scenes = about 13.6k samples,
426 optimizer steps of 32 per epoch) and one budget (epochs, batch size). aWTA runs twice: ``awta`` with
the official schedule (T0 = 10 m, rho = 0.834 per epoch: T = 0.05 m at the last of 30 epochs) and
``awta_auto`` with the paper's rule (T0 = the hypotheses' mean ADE over the first batches, rho such that T
= 0.1 m at 2/3 of training). ``mlp_reference`` (a plain MLP, `unitraj_awta/models/mlp_reference.py`)
trains on mean L2. `report` evaluates every finished run's last checkpoint on the validation split and
writes the table (mean ± std over seeds), per-branch miss rates, learning curves with the temperature, and
WTA-vs-aWTA plots of the same scenes.

Definitions used in the table:
- reference rows (`studies/references.py`): the oracle (the 6 nearest of the generator's own possible
  futures of each sample), the best single trajectory (the possible future with the least expected
  FDE under the generator's probabilities) and constant velocity; ``gain`` = a run's fraction of the
  attainable gain, (CV - minFDE6) / (CV - oracle).
- effective hypotheses: exp(entropy) of the histogram of which of the 6 kept modes is closest to the
  ground truth (by FDE) over the validation set; 6 = every mode wins equally often, 1 = one mode wins all.
- least won: the share of validation samples won by the mode that wins least (1/6 = 0.167 when all win
  equally; near 0 = a hypothesis WTA left behind, which eff_hyp alone hides).
- branch covered: some hypothesis ends within 5 m of the true endpoint (looser than MR@2m, which also
  asks for the right speed profile); per-branch MR uses the generator's branch label (0 = straight,
  the likeliest, ... 3 = U-turn, the rarest); table.json also holds each run's median minFDE6 per branch
  (``medFDE_branch<b>``).
- minFDE6 of misses (``FDE_missed``, the fewer-hypotheses table): the mean minFDE6 of the missed samples;
  a run with fewer misses but a higher minFDE6 has lost whole branches where the other is metres off.
- the gap by branch (`studies/branch_gap.py`): each branch's share of a run's paired minFDE6 gap to its WTA
  partner (`wta_partner`); the shares add up to the gap.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from studies import branch_gap
from unitraj_awta.atomic_io import write_json_atomic, write_npz_atomic, write_text_atomic
from unitraj_awta.machine import MACHINE_FILE, run_machines

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "studies" / "results" / "wta"
DATA = ROOT / "data" / "study"
COVER_RADIUS = 5.0
#: study losses that are a loss config plus overrides (run folders are named by the key)
LOSS_VARIANTS = {"awta_auto": ("awta", ("loss.T0=auto", "loss.T0_auto_batches=50", "loss.cool_by=0.66",
                                        "loss.T_end=0.1"))}
#: overrides a model always trains with in the study. Wayformer-tiny: the 10-epoch default's OneCycle peak
#: (5e-3) holds it at ~10 m for 30 epochs of 426 steps; 1e-3 reaches 4.58 ± 0.48 m (seeds 0-2, Xeon;
#: 4.93 ± 0.90 m on the AMD EPYC). MTR-tiny: at 5e-3 it diverges (16.7 -> 31.1 m over epochs 0-5); at 1e-3
#: it ends at 3.39 m, MR 0.43 (seed 0, with MTR's map PointNet; 5.14 m with the narrow one). docs/method.md
#: §7.10.
_MTR_TINY = ("model.optimizer.lr=1e-3",)  # mtr_tiny_nms shares mtr_tiny's optimiser (conf/model/optim/mtr_tiny)
MODEL_SETTINGS = {"mlp_reference": ("loss.regression=l2",), "wayformer_tiny": ("model.scheduler.max_lr=1e-3",),
                  "mtr_tiny": _MTR_TINY, "mtr_tiny_nms": _MTR_TINY}


def run_dir(model: str, loss: str, seed: int, tag: str = "") -> Path:
    return RESULTS / f"{model}__{loss}{tag}__s{seed}"


def study_overrides(args: argparse.Namespace) -> list[str]:
    """What every run shares: data, budget, logging."""
    return [
        f"paths.data_dir={DATA}", "data=synthetic", "data.synthetic.seed=0",
        f"data.synthetic.train_scenes={args.train_scenes}", f"data.synthetic.val_scenes={args.val_scenes}",
        f"trainer.max_epochs={args.epochs}", "trainer.enable_progress_bar=false",
        "trainer.enable_model_summary=false", "logger=csv", "callbacks.plots=null",
    ]


def schedule_overrides(args: argparse.Namespace) -> list[str]:
    """aWTA's temperature schedule (only aWTA runs get these)."""
    return [f"loss.T0={args.T0}", f"loss.rho={args.rho}", f"loss.schedule={args.schedule}",
            f"loss.linear_end={args.epochs}"]


def intention_points(args: argparse.Namespace) -> Path:
    """64 MTR intention points from the study's training split, made once (k-means, seed 0).

    MTR's own points come from AV2 / WOMD motion (up to ~190 m ahead); the synthetic 6 s futures end
    within ~110 m, so the queries are fitted to the data the study trains on, as a user would do."""
    from hydra import compose, initialize_config_dir

    from unitraj_awta.config_resolvers import register_resolvers

    register_resolvers()  # conf/'s derived sizes (data.agent_feat_dim), as train.py registers them
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        data_cfg = compose("train", overrides=study_overrides(args)).data
    train_dir = Path(data_cfg.train_dir)
    out = DATA / f"intention_points_64_{train_dir.parent.name}.npz"
    if not out.is_file():
        from omegaconf import OmegaConf

        from data_prep.splits import ensure_synthetic_splits

        ensure_synthetic_splits(OmegaConf.to_container(data_cfg, resolve=True))  # the split, if missing
        subprocess.check_call([sys.executable, "-m", "data_prep", "intention-points", "--cache",
                               str(train_dir), "--k", "64", "--output", str(out), "--seed", "0"], cwd=ROOT)
    return out


def model_overrides(model: str, args: argparse.Namespace) -> list[str]:
    fixed = list(MODEL_SETTINGS.get(model, ()))
    return fixed + ([f"model.intention_points={intention_points(args)}"] if model.startswith("mtr") else [])


def finished(path: Path, epochs: int) -> bool:
    """metrics.json is rewritten after every validation: a run is done when it holds the last epoch."""
    try:
        return int(json.loads((path / "metrics.json").read_text())["epoch"]) >= epochs - 1
    except (OSError, ValueError, KeyError):
        return False


def _planned_epochs(path: Path) -> int:
    """trainer.max_epochs of a run, from the config it wrote (a huge number when unknown)."""
    from omegaconf import OmegaConf

    try:
        return int(OmegaConf.load(path / "resolved_config.yaml").trainer.max_epochs)
    except (OSError, AttributeError, ValueError):
        return 1 << 30


def launch(model: str, loss: str, seed: int, args: argparse.Namespace, extra: tuple[str, ...] = (),
           tag: str | None = None, model_args: list[str] | tuple[str, ...] = ()) -> tuple[str, int]:
    """One training run (skipped when finished, resumed from last.ckpt when killed); `model_args` are
    the model's overrides (`model_overrides`), made once per model before the runs start."""
    tag = args.tag if tag is None else tag
    out = run_dir(model, loss, seed, tag)
    if finished(out, args.epochs):
        if read_eval(out) is not None:
            return f"{out.name}: done", 0
        if (out / "checkpoints" / "last.ckpt").is_file():
            return _evaluate_in_subprocess(out, "done")  # trained before runs wrote their evaluation
        # its history would be continued, not restarted, by a new run in the same folder
        return f"{out.name}: done, but no {EVAL_FILE} and no checkpoint: remove the folder to train it again", 0
    last = out / "checkpoints" / "last.ckpt"
    resume = [f"ckpt_path={last}"] if last.is_file() else []
    if not resume:
        _drop_partial(out)
    base, variant = LOSS_VARIANTS.get(loss, (loss, ()))
    extra = (*variant, *extra)
    sched = schedule_overrides(args) if base == "awta" and not any(e.startswith("loss.T0") for e in extra) else []
    cmd = [sys.executable, "train.py", "-m", f"model={model}", f"loss={base}", f"seed={seed}",
           *study_overrides(args), *model_args, *sched, *args.set, *extra, *resume,
           f"hydra.sweep.dir={out.parent}", f"hydra.sweep.subdir={out.name}"]
    env = dict(os.environ, WANDB_MODE="disabled", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out.mkdir(parents=True, exist_ok=True)  # train.py notes each launch's machine in it (MACHINE_FILE)
    with open(out / "train.log", "a") as log:
        rc = subprocess.call(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    if rc != 0:
        return f"{out.name}: failed (rc {rc}, see train.log)", rc
    return _evaluate_in_subprocess(out, "ok")


def _drop_partial(out: Path) -> None:
    """Before a run starts from scratch: remove what an unfinished earlier start left without its checkpoint
    (e.g. trained in another checkout). Its history.csv would otherwise be continued by the new run."""
    stale = [f for f in ("history.csv", "metrics.json", EVAL_FILE, MACHINE_FILE) if (out / f).is_file()]
    for f in stale:
        (out / f).unlink()
    if stale:
        print(f"{out.name}: no checkpoint to resume from; removed the partial {', '.join(stale)}", flush=True)


def cross_machine_pairs(table: dict, machines: dict[str, list[str]]) -> list[str]:
    """Runs whose WTA partner of the same seed (`wta_partner`) trained on another CPU model or kernel set;
    `machines`: run folder name -> its `run_machines`. With the same initial weights and batch order, their
    numbers still differ from the first epoch on for that reason as well as the loss."""
    crossed = []
    for name, cpus in machines.items():
        model, loss, seed = name.split("__")
        partner = f"{model}__{wta_partner(table, model, loss)}__{seed}"
        if not loss.startswith("wta") and partner in machines and machines[partner] != cpus:
            crossed.append(name)
    return crossed


def _evaluate_in_subprocess(out: Path, status: str) -> tuple[str, int]:
    """`EVAL_FILE` of a finished run, in its own process (one thread, as the training), logged to train.log."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with open(out / "train.log", "a") as log:
        rc = subprocess.call([sys.executable, "-m", "studies.wta", "evaluate", str(out)], cwd=ROOT, env=env,
                             stdout=log, stderr=subprocess.STDOUT)
    return (f"{out.name}: {status}, " + (EVAL_FILE if rc == 0 else f"evaluation failed (rc {rc}, see train.log)"),
            rc)


def _pool(jobs: list, args: argparse.Namespace) -> int:
    # once per model, here: the threads below must not compose Hydra configs (a global) at the same time
    per_model = {m: model_overrides(m, args) for m in {j[0] for j in jobs}}
    with ThreadPoolExecutor(max_workers=args.parallel) as pool:
        results = list(pool.map(lambda j: launch(*j[:3], args, *j[3:], model_args=per_model[j[0]]), jobs))
    for line, _ in results:
        print(line)
    return 1 if any(rc for _, rc in results) else 0


def cmd_run(args: argparse.Namespace) -> int:
    return _pool([(m, lo, s) for s in args.seeds for m in args.models for lo in args.losses], args)


def grid_tag(T0: float, rho: float, schedule: str) -> str:
    return f"_T{T0:g}_rho{rho:g}" if schedule == "exp" else f"_T{T0:g}_linear"


def cmd_grid(args: argparse.Namespace) -> int:
    """aWTA sensitivity: every (T0, rho) of the grid, exponential schedule, plus the linear schedule
    from each T0; tagged runs `<model>__awta_T<T0>_rho<rho>__s<seed>`."""
    jobs = []
    for s in args.seeds:
        for m in args.models:
            for T0 in args.T0s:
                for rho in args.rhos:
                    # the table's own aWTA run is the grid point at the default schedule
                    tag = "" if (T0, rho) == (args.T0, args.rho) else grid_tag(T0, rho, "exp")
                    jobs.append((m, "awta", s, (f"loss.T0={T0}", f"loss.rho={rho}", "loss.schedule=exp"), tag))
                if args.linear:
                    jobs.append((m, "awta", s, (f"loss.T0={T0}", "loss.schedule=linear",
                                                f"loss.linear_end={args.epochs}"), grid_tag(T0, 0, "linear")))
    return _pool(jobs, args)


# ------------------------------------------------------------------------------------------- report


#: per-run evaluation, committed beside metrics.json: the report's per-sample inputs, so that it can be
#: rebuilt on any machine (checkpoints stay where they were trained)
EVAL_FILE = "eval.npz"
#: branch labels of the samples whose hypotheses the report draws, rarest first (U-turn, left, right, straight)
SHOWN_BRANCHES = (3, 2, 1, 0)
#: (name, dtype) of the per-sample arrays of `EVAL_FILE`, one entry per validation sample
PER_SAMPLE = (("minFDE", np.float32), ("minADE", np.float32), ("miss", np.float32), ("brier", np.float32),
              ("winner", np.int8), ("cover", np.float32), ("label", np.int8), ("index", np.int32),
              ("cv_fde", np.float32))


def resolved_config(path: Path):
    """A run's resolved_config.yaml (the full Hydra config it trained with)."""
    from omegaconf import OmegaConf

    return OmegaConf.load(path / "resolved_config.yaml")


def local_data_config(path: Path, run_cfg=None):
    """The data config of a run (`run_cfg`, else its resolved_config.yaml), with split folders that are
    not on this machine moved under `DATA` (a run trained in another checkout names that checkout's
    folders); the synthetic block stays, so `data_prep.splits.ensure_synthetic_splits` can remake a
    missing split. A copy: the caller may change it."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.create(OmegaConf.to_container((run_cfg or resolved_config(path)).data, resolve=True))
    for key in ("train_dir", "val_dir"):
        split = Path(str(cfg[key]))
        if not split.is_dir():
            cfg[key] = str(DATA / split.parent.name / split.name)
    return cfg


def val_datamodule(path: Path, **overrides):
    """The validation datamodule of a run's split as it is on disk (`local_data_config`, set up for
    "validate"); never generates a split (`_ensure_split` does that). `overrides` set data config keys."""
    from hydra.utils import instantiate

    data_cfg = local_data_config(path)
    data_cfg.synthetic = None
    for key, value in overrides.items():
        data_cfg[key] = value
    dm = instantiate(data_cfg)
    dm.setup("validate")
    return dm


def in_order_loader(dm, split: str, samples: int):
    """The first `samples` of `dm`'s `split` in cache order (no shuffling, so every run of a probe sees the
    same ones), batches of 64."""
    from torch.utils.data import DataLoader, Subset

    dataset = dm.dataset(split)
    return DataLoader(Subset(dataset, range(min(samples, len(dataset)))), batch_size=64, shuffle=False,
                      **dm.loader_kw)


def _ensure_split(path: Path, run_cfg=None) -> None:
    """The synthetic splits a run trained on, made here if this machine lacks them (same seed, same scenes)."""
    from omegaconf import OmegaConf

    from data_prep.splits import ensure_synthetic_splits

    cfg = local_data_config(path, run_cfg)
    if not (Path(str(cfg.val_dir)) / "manifest.json").is_file():
        ensure_synthetic_splits(OmegaConf.to_container(cfg, resolve=True))


def probe_runs(doc: str, samples_help: str, header: str, rows, argv: list[str] | None,
               options: argparse.ArgumentParser | None = None) -> int:
    """The command line of a probe of finished runs' local ``checkpoints/last.ckpt`` (`train_fit`,
    `layer_errors`, `nms_selection`): prints the markdown `header`, then the lines of ``rows(name, path,
    module, samples)`` for each run folder named in `argv`; 1, with the reason, when a run lacks its
    checkpoint (checkpoints are not committed) or `rows` refuses it (ValueError). `options` (a parser made
    with ``add_help=False``) holds a probe's own options: they are accepted and listed in ``--help``."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter,
                                 parents=[options] if options is not None else [])
    ap.add_argument("runs", nargs="+", help="run folder names under studies/results/wta")
    ap.add_argument("--samples", type=int, default=1024, help=samples_help)
    args = ap.parse_args(argv)
    import torch

    from unitraj_awta.module import load_module

    torch.set_num_threads(1)
    print(header)
    for name in args.runs:
        path = RESULTS / name
        ckpt = path / "checkpoints" / "last.ckpt"
        try:
            if not ckpt.is_file():
                raise FileNotFoundError(f"{path}: no checkpoints/last.ckpt on this machine (checkpoints are not "
                                        "committed)")
            for line in rows(name, path, load_module(ckpt).eval(), args.samples):
                print(line, flush=True)
        except (FileNotFoundError, ValueError) as err:
            print(err, file=sys.stderr)
            return 1
    return 0


def read_eval(path: Path) -> dict | None:
    """A run's `EVAL_FILE` (no pickle), or None when it is missing, from an older layout, or older than
    the run's local checkpoint (the run was resumed and trained further)."""
    cache, ckpt = path / EVAL_FILE, path / "checkpoints" / "last.ckpt"
    if not cache.is_file() or (ckpt.is_file() and cache.stat().st_mtime < ckpt.stat().st_mtime):
        return None
    with np.load(cache, allow_pickle=False) as f:
        ev = {k: f[k] for k in f.files}
    return ev if all(k in ev for k, _ in PER_SAMPLE) and "shown_trajs" in ev else None


def predict_batches(module, loader):
    """Per batch of `loader`: (batch, trajs [B, 6, T, 2], probs [B, 6], per-sample `forecasting_metrics`) of
    `module`'s 6 selected modes, without gradients."""
    import torch

    from unitraj_awta.metrics import forecasting_metrics

    for batch in loader:
        with torch.no_grad():
            sel = module.model.select_modes(module.model(batch), k=6)
            trajs, probs = sel.trajs[..., 0:2].float(), sel.probabilities().float()
            m = forecasting_metrics(trajs, probs, batch.target[..., 0:2], batch.target_mask)
        yield batch, trajs, probs, m


def evaluate_run(path: Path) -> dict:
    """Per-sample validation results of a run's last checkpoint, written to `EVAL_FILE`.

    Holds the `PER_SAMPLE` arrays (N validation samples) and, for the first sample of each of
    `SHOWN_BRANCHES`: ``shown`` [S] positions in the arrays, ``shown_trajs`` [S, 6, T, 2] and
    ``shown_probs`` [S, 6] (the report's scene plots). Returns the cached file when it is current."""
    ev = read_eval(path)
    if ev is not None:
        return ev
    ckpt = path / "checkpoints" / "last.ckpt"
    if not ckpt.is_file():
        raise FileNotFoundError(f"{path}: neither a current {EVAL_FILE} nor checkpoints/last.ckpt to evaluate")
    import torch

    from unitraj_awta.module import load_module

    torch.set_num_threads(1)
    module = load_module(ckpt).eval()
    dm = val_datamodule(path, val_batch_size=64)
    parts: dict[str, list] = {k: [] for k, _ in PER_SAMPLE}
    trajs_all, probs_all = [], []
    for batch, trajs, probs, m in predict_batches(module, dm.val_dataloader()):
        idx = batch.target_final_idx
        end = batch.target[torch.arange(batch.batch_size), idx, 0:2]
        fde = torch.linalg.norm(trajs[torch.arange(batch.batch_size), :, idx] - end[:, None], dim=-1)
        parts["minFDE"].append(m["minFDE"])
        parts["minADE"].append(m["minADE"])
        parts["miss"].append(m["miss"].float())
        parts["brier"].append(m["brier_minFDE"])
        parts["winner"].append(fde.argmin(-1))
        parts["cover"].append((fde.min(-1).values < COVER_RADIUS).float())
        parts["label"].append(batch.mode_label)
        parts["index"].append(batch.sample_index)
        parts["cv_fde"].append(batch.kalman_difficulty)  # a constant-velocity forecast's FDE
        trajs_all.append(trajs)
        probs_all.append(probs)
    out = {k: torch.cat(parts[k]).numpy().astype(dtype) for k, dtype in PER_SAMPLE}
    shown = np.array([int(np.flatnonzero(out["label"] == b)[0]) for b in SHOWN_BRANCHES
                      if (out["label"] == b).any()], dtype=np.int32)
    out["shown"] = shown
    out["shown_trajs"] = torch.cat(trajs_all).numpy()[shown].astype(np.float32)
    out["shown_probs"] = torch.cat(probs_all).numpy()[shown].astype(np.float32)
    write_npz_atomic(path / EVAL_FILE, compressed=True, **out)
    return out


def cmd_evaluate(args: argparse.Namespace) -> int:
    """`EVAL_FILE` of the named runs (default: every finished run with a local checkpoint)."""
    runs = [Path(r) for r in args.runs] or sorted(
        p for p in RESULTS.glob("*__*__s*") if finished(p, _planned_epochs(p)) and
        (p / "checkpoints" / "last.ckpt").is_file())
    failed = 0
    for p in runs:
        try:
            ev = evaluate_run(p)
        except (OSError, ValueError, RuntimeError) as err:
            print(f"{p.name}: not evaluated: {err}")
            failed += 1
            continue
        print(f"{p.name}: {EVAL_FILE}, minFDE6 {ev['minFDE'].mean():.2f} m, MR {ev['miss'].mean():.3f} "
              f"({len(ev['minFDE'])} samples)")
    return 1 if failed else 0


def epoch_seconds(hist: list[dict]) -> float:
    """Median over a run's epochs of the training wall time per epoch (NaN if not logged): the median,
    because an epoch that shared the machine with another job (the report, a test) reads long."""
    vals = [h["train_epoch_s"] for h in hist if not math.isnan(h.get("train_epoch_s", math.nan))]
    return float(np.median(vals)) if vals else math.nan


def summarise(ev: dict) -> dict[str, float]:
    import torch

    from studies.references import missed_fde
    from unitraj_awta.metrics import effective_hypotheses

    counts = torch.from_numpy(np.bincount(np.asarray(ev["winner"], np.int64), minlength=6))
    row = {"minADE6": ev["minADE"].mean(), "minFDE6": ev["minFDE"].mean(), "MR": ev["miss"].mean(),
           "brier_minFDE6": ev["brier"].mean(), "eff_hyp": effective_hypotheses(counts),
           "covered": ev["cover"].mean(), "least_won": counts.min() / counts.sum()}
    row["FDE_missed"] = missed_fde(ev["minFDE"], ev["miss"])
    for b in range(4):
        sel = ev["label"] == b
        row[f"MR_branch{b}"] = ev["miss"][sel].mean() if sel.any() else float("nan")
        # the median, not the mean: whether a run has a hypothesis on a branch shows as a jump of metres
        row[f"medFDE_branch{b}"] = float(np.median(ev["minFDE"][sel])) if sel.any() else float("nan")
        row[f"n_branch{b}"] = int(sel.sum())
    return {k: float(v) for k, v in row.items()}


def _fmt(values: list[float], digits: int = 2) -> str:
    v = np.array(values, float)
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} ± {v.std(ddof=1):.{digits}f}"


def run_settings(path: Path, run_cfg=None) -> dict:
    """What a run was: model, loss method and schedule, regression, queries, from its resolved config
    (`run_cfg`, else read from `path`)."""
    cfg = run_cfg or resolved_config(path)
    loss = cfg.loss
    T0, rho = loss.get("T0", math.nan), float(loss.get("rho", math.nan))
    measured = isinstance(T0, str) or loss.get("cool_by") is not None
    if measured:  # T0=auto / cool_by: the values the run used, from its history (logged every epoch)
        from unitraj_awta.history import read_history

        last = (read_history(path / "history.csv") or [{}])[-1]
        T0, rho = last.get("T0", math.nan), last.get("rho", math.nan)
    return {"method": loss.method, "T0": float(T0), "rho": float(rho), "measured": measured,
            "schedule": str(loss.get("schedule", "-")), "regression": str(loss.get("regression", "nll")),
            "assign": str(loss.get("assign", "ade")), "queries": cfg.model.get("num_queries"),
            "epochs": int(cfg.trainer.max_epochs), "val_dir": str(local_data_config(path, cfg).val_dir)}


def repo_relative(path: str) -> str:
    """`path` relative to the repository when it lies inside it, so committed reports name no machine's folders."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return path


def is_grid(loss: str) -> bool:
    """Sensitivity runs (tagged with their schedule by `grid_tag`, nothing else) stay out of the main table.
    Another tag that starts with a T0 (awta_T2_detach_qc: a model option) is not a cell of the grid."""
    return re.fullmatch(r"awta_T[^_]+_(rho[^_]+|linear)", loss) is not None


def _table(table: dict, cols: list[str], keys: list[tuple[str, str]], epochs: dict) -> list[str]:
    lines = ["| model | loss | epochs | seeds | " + " | ".join(cols) + " |", "|---|---|---|---|" + "---|" * len(cols)]
    for key in keys:
        rows = table[key]
        lines.append(f"| {key[0]} | {key[1]} | {epochs[key]} | {len(rows)} | " +
                     " | ".join(_fmt([r[c] for r in rows], 3 if c.startswith(("MR", "cov")) else 2) for c in cols)
                     + " |")
    return lines


def reference_rows(val_dir: str) -> dict[str, dict[str, float]]:
    """The reference rows of a synthetic validation split (oracle, best single, constant velocity),
    cached beside the split as JSON."""
    from studies import references

    cache = Path(val_dir) / "references.json"
    if cache.is_file() and cache.stat().st_mtime >= (Path(val_dir) / "manifest.json").stat().st_mtime:
        rows = json.loads(cache.read_text())
        # a cache written before a column was added is made again, not shown with that column blank
        if all(set(references.SUMMARY_KEYS) <= set(row) for row in rows.values()):
            return rows
    rows = references.summary(references.reference_forecasts(val_dir))
    write_json_atomic(cache, rows)  # unsorted: the rows' order is the table's
    return rows


def _reference_lines(refs: dict[str, dict[str, float]] | None, cols: list[str], lead: int = 4) -> list[str]:
    """Table rows of the references: "reference", the name, `lead` - 2 dashes, then `cols` ('-' where a
    reference has no such value; ``gain`` from the references themselves)."""
    from studies.references import attainable_gain

    if not refs:
        return []
    cv, oracle = refs["constant_velocity"]["minFDE6"], refs["oracle"]["minFDE6"]
    lines = []
    for name, row in refs.items():
        row = {**row, "gain": attainable_gain(row["minFDE6"], cv, oracle)}
        cells = [f"{row[c]:.{3 if c == 'MR' else 2}f}" if c in row else "-" for c in cols]
        lines.append("| " + " | ".join(["reference", name] + ["-"] * (lead - 2) + cells) + " |")
    return lines


def wta_partner(table: dict, model: str, loss: str) -> str:
    """The WTA run a run is compared with: WTA with the longest tail of the run's tag that has a WTA run
    (awta_late_lr -> wta_late_lr and awta_T2_late_lr -> wta_late_lr: the same lr decay; awta_l2 ->
    wta_l2), else plain wta (awta_auto, the grid, rwta: a schedule or method of the run's own)."""
    tag = loss.split("_")[1:]  # "awta_T2_late_lr" -> ["T2", "late", "lr"]
    for start in range(len(tag)):
        tagged = "_".join(["wta", *tag[start:]])
        if (model, tagged) in table:
            return tagged
    return "wta"


def wta_pairs(table: dict, model: str, loss: str) -> tuple[str, list[tuple[dict, dict]]]:
    """The WTA partner of an aWTA run (`wta_partner`) and its (aWTA row, WTA row) pairs of the same seed;
    no pairs where the partner has none of the run's seeds."""
    partner = wta_partner(table, model, loss)
    wta = {r["seed"]: r for r in table.get((model, partner), [])}
    return partner, [(r, wta[r["seed"]]) for r in table[(model, loss)] if r["seed"] in wta]


def ratio_table(table: dict, keys: list[tuple[str, str]]) -> str:
    """aWTA / WTA per model: the ratio of minFDE6 (and MR) paired by seed, mean ± std over the seeds."""
    lines = ["| model | aWTA run | WTA run | seeds paired | minFDE6 aWTA / WTA | MR aWTA / WTA | aWTA better in |",
             "|---|---|---|---|---|---|---|"]
    for model, loss in keys:
        if not loss.startswith("awta"):
            continue
        partner, pairs = wta_pairs(table, model, loss)
        if not pairs:
            continue
        fde = [a["minFDE6"] / w["minFDE6"] for a, w in pairs]
        mr = [a["MR"] / w["MR"] if w["MR"] > 0 else math.nan for a, w in pairs]
        lines.append(f"| {model} | {loss} | {partner} | {len(pairs)} | {_fmt(fde, 3)} | {_fmt(mr, 3)} | "
                     f"{sum(f < 1 for f in fde)} of {len(pairs)} seeds |")
    return "\n".join(lines)


def _histories(evals: dict, model: str, loss: str) -> list[list[dict]]:
    from unitraj_awta.history import read_history

    return [read_history(run_dir(model, loss, int(s[1:])) / "history.csv")
            for (m, lo, s) in evals if m == model and lo == loss]


def cmd_report(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from studies.references import attainable_gain
    from unitraj_awta.history import read_history

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = sorted(p for p in RESULTS.glob("*__*__s*") if finished(p, _planned_epochs(p)))
    if not runs:
        print(f"no finished runs under {RESULTS}; run `python -m studies.wta run` first")
        return 1
    # the per-sample tables need each run's eval.npz (committed; `run` writes it when a run ends) or its
    # local checkpoint to make one from
    local = [p for p in runs if read_eval(p) is not None or (p / "checkpoints" / "last.ckpt").is_file()]
    if not local:
        print(f"{len(runs)} finished runs under {RESULTS}, none with {EVAL_FILE} or a local checkpoint: "
              "these runs predate the evaluation file; train them again (`make study`)")
        return 1
    if len(local) < len(runs):
        print(f"skipping {len(runs) - len(local)} finished runs without {EVAL_FILE} or a local checkpoint: "
              + ", ".join(p.name for p in runs if p not in local))
    runs = local
    table: dict[tuple[str, str], list[dict]] = {}
    settings: dict[tuple[str, str], dict] = {}
    evals = {}
    for p in runs:
        model, loss, seed = p.name.split("__")
        ev = evaluate_run(p)
        run_cfg = resolved_config(p)
        _ensure_split(p, run_cfg)  # the reference rows and scene plots read the validation split
        evals[(model, loss, seed)] = ev
        row = summarise(ev)
        hist = read_history(p / "history.csv")
        row["train_epoch_s"] = epoch_seconds(hist)
        row["seed"] = int(seed[1:])
        st = run_settings(p, run_cfg)
        refs = reference_rows(st["val_dir"])
        row["gain"] = attainable_gain(row["minFDE6"], refs["constant_velocity"]["minFDE6"], refs["oracle"]["minFDE6"])
        table.setdefault((model, loss), []).append(row)
        settings[(model, loss)] = st
    cols = ["minADE6", "minFDE6", "MR", "brier_minFDE6", "gain", "eff_hyp", "least_won", "covered",
            "MR_branch0", "MR_branch1", "MR_branch2", "MR_branch3"]
    main_keys = sorted(k for k in table if not is_grid(k[1]) and not k[0].endswith("_nms"))
    lines = _table(table, cols, main_keys, {k: settings[k]["epochs"] for k in main_keys})
    val_dirs = sorted({settings[k]["val_dir"] for k in main_keys})
    for val_dir in val_dirs:
        lines += _reference_lines(reference_rows(val_dir), cols)
    main_refs = reference_rows(val_dirs[0]) if val_dirs else None
    if len(val_dirs) > 1:
        lines.append(f"(runs on {len(val_dirs)} validation splits; reference rows of each: "
                     f"{', '.join(repo_relative(v) for v in val_dirs)})")
    n_branch = {b: table[main_keys[0]][0][f"n_branch{b}"] for b in range(4)} if main_keys else {}
    lines += ["", "Validation samples per branch (0 straight … 3 U-turn): " +
              ", ".join(f"{b}: {int(n)}" for b, n in n_branch.items())]
    if main_keys:
        cv = evals[next(k for k in evals if k[:2] == main_keys[0])]["cv_fde"]
        lines.append(f"Constant-velocity reference (one hypothesis, Kalman filter on the history): FDE {cv.mean():.2f} m, "
                     f"MR@2m {(cv > 2.0).mean():.3f}.")
    machines = {p.name: run_machines(p) for p in runs}
    cpus: dict[str, int] = {}
    for kinds in machines.values():
        for cpu in kinds or ["not recorded"]:
            cpus[cpu] = cpus.get(cpu, 0) + 1
    lines += ["", "Trained on (runs per CPU model and kernel set, `machine.json`; float results differ between them): " +
              "; ".join(f"{cpu}: {n}" for cpu, n in sorted(cpus.items()))]
    crossed = cross_machine_pairs(table, machines)
    if crossed:
        lines += ["", "Paired with a WTA run of the same seed that trained on another CPU model or kernel set "
                  f"(float results differ from the first epoch; such a pair is no closer than two seeds): {', '.join(crossed)}"]
    lines += ["", "gain: the fraction of the attainable gain, (CV - minFDE6) / (CV - oracle), with the reference "
              "rows of the run's validation split (`studies/references.py`)."]
    ratios = ratio_table(table, main_keys)
    lines += ["", "aWTA against WTA, paired by seed (< 1: aWTA better):", "", ratios]
    gaps = branch_gap.gap_table(evals, sorted(table), lambda m, lo: None if lo.startswith("wta")
                                else wta_partner(table, m, lo))
    lines += ["", "Where each run's minFDE6 differs from its WTA partner's, by branch (`studies/branch_gap.py`: "
              "each branch's share of the paired gap of the means, in m; the shares add up to the gap; "
              "> 0: the run is worse):", "", gaps]
    text = "\n".join(lines)
    (out / "table.md").write_text(text + "\n")
    (out / "table.json").write_text(json.dumps(
        {f"{m}/{lo}": {"settings": {**settings[(m, lo)], "val_dir": repo_relative(settings[(m, lo)]["val_dir"])},
                      "runs": rows} for (m, lo), rows in table.items()}, indent=2))
    print(text)

    sens = _sensitivity(plt, table, settings, evals, out, main_refs)
    few = _fewer_hypotheses(table, settings, out, main_refs)
    _learning_curves(plt, evals, main_keys, out)
    _hypotheses_curves(plt, evals, main_keys, out)
    for old in out.glob("wta_vs_awta_*.png"):  # a model without both seed-0 runs gets no (stale) figure
        old.unlink()
    for model in sorted({m for m, _ in main_keys}):
        pair = [(lo, evals.get((model, lo, "s0"))) for lo in ("wta", "awta")]
        if any(ev is None for _, ev in pair):
            continue
        _scene_grid(plt, pair, model, out / f"wta_vs_awta_{model}.png")
    print(sens + "\n\n" + few)
    if args.benchmarks:
        fill_blocks(Path(args.benchmarks), {"table": text, "sensitivity": sens, "fewer_hypotheses": few,
                                            "ratios": ratios})
    grid_figures = "sensitivity.png, awta_phase.png, " if (out / "awta_phase.png").is_file() else ""
    print(f"wrote {out}/table.md, table.json, sensitivity.md, {grid_figures}"
          "fewer_hypotheses.md, learning_curves.png, wta_vs_awta_*.png")
    return 0


def fill_blocks(path: Path, blocks: dict[str, str]) -> None:
    """Replace the text between `<!-- study:NAME -->` and `<!-- /study:NAME -->` in `path` (BENCHMARKS.md),
    so the tables there are the ones the report just computed. Missing markers are left alone."""
    if not path.is_file():
        return
    doc = path.read_text()
    for name, body in blocks.items():
        start, end = f"<!-- study:{name} -->", f"<!-- /study:{name} -->"
        i, j = doc.find(start), doc.find(end)
        if i >= 0 and j > i:
            doc = doc[:i + len(start)] + "\n" + body.strip() + "\n" + doc[j:]
    write_text_atomic(path, doc)


def grid_seeds(table: dict, keys: list[tuple[str, str]]) -> set[int]:
    """The seeds every one of `keys` has run: a heatmap cell averaged over seeds its neighbours lack would
    compare seed spread, not schedules (the grid fills one seed at a time)."""
    return set.intersection(*({r["seed"] for r in table[k]} for k in keys)) if keys else set()


def sensitivity_rows(table: dict, settings: dict, keys: list[tuple[str, str]]) -> list[str]:
    """The sensitivity table: one row per aWTA schedule in `keys`, with the WTA run on the same seeds
    beside it and the aWTA / WTA ratio of minFDE6 paired by seed (the grid fills one seed at a time, so a
    mean over all of WTA's seeds would set one seed against three), then each model's WTA run."""
    lines = ["| model | run | schedule | T0 (m of ADE) | rho | epochs | T at the last epoch (m) | seeds | minFDE6 | MR | "
             "eff_hyp | WTA minFDE6, same seeds | minFDE6 aWTA / WTA |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in keys:
        st, rows = settings[k], table[k]
        e = st["epochs"] - 1
        T_end = st["T0"] * st["rho"] ** e if st["schedule"] == "exp" else max(st["T0"] * (1 - e / st["epochs"]), 0.0)
        _, pairs = wta_pairs(table, *k)
        paired = (f"{_fmt([w['minFDE6'] for _, w in pairs])} | {_fmt([a['minFDE6'] / w['minFDE6'] for a, w in pairs], 3)}"
                  if pairs else "- | -")
        lines.append(f"| {k[0]} | {k[1]} | {st['schedule']} | {st['T0']:g} | {st['rho'] if st['schedule'] == 'exp' else '-'} | "
                     f"{st['epochs']} | {T_end:.3g} | {len(rows)} | {_fmt([r['minFDE6'] for r in rows])} | "
                     f"{_fmt([r['MR'] for r in rows], 3)} | {_fmt([r['eff_hyp'] for r in rows])} | {paired} |")
    for model in sorted({m for m, _ in keys}):
        if (model, "wta") in table:
            rows = table[(model, "wta")]
            lines.append(f"| {model} | wta | WTA (reference) | - | - | {settings[(model, 'wta')]['epochs']} | 0 | "
                         f"{len(rows)} | {_fmt([r['minFDE6'] for r in rows])} | {_fmt([r['MR'] for r in rows], 3)} | "
                         f"{_fmt([r['eff_hyp'] for r in rows])} | - | - |")
    return lines


def grid_cells(keys: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The runs that are cells of the T0 x rho grid: the table's aWTA run (the default schedule's cell) and
    the grid's tagged runs. An aWTA run with other overrides (`awta_late_lr`) has a cell's T0 and rho but
    not its training, so it would overwrite that cell."""
    return [k for k in keys if k[1] == "awta" or is_grid(k[1])]


def _sensitivity(plt, table, settings, evals, out: Path, refs: dict | None = None) -> str:
    """aWTA over T0 x rho (exp) and the linear schedule, Gaussian-NLL regression, per model: a table,
    a heatmap of minFDE6, and the phase-transition plot (val minADE6 against the temperature)."""
    keys = sorted((k for k, st in settings.items()
                   if st["method"] == "awta" and st["regression"] == "nll" and not st["measured"]),
                  key=lambda k: (k[0], settings[k]["schedule"], settings[k]["T0"], settings[k]["rho"]))
    lines = sensitivity_rows(table, settings, keys)
    lines += _reference_lines(refs, ["minFDE6", "MR", "eff_hyp", "WTA", "ratio"], lead=8)
    text = "\n".join(lines)
    (out / "sensitivity.md").write_text(text + "\n")

    budget = max(set(st["epochs"] for st in settings.values()), key=[st["epochs"] for st in settings.values()].count)
    cells = grid_cells(keys)
    exp_keys = [k for k in cells if settings[k]["schedule"] == "exp" and settings[k]["epochs"] == budget]
    # a grid needs a second schedule per model; a model with only the table's one aWTA run is left out
    models = sorted(m for m in {m for m, _ in exp_keys} if sum(k[0] == m for k in exp_keys) >= 2)
    if models:
        from matplotlib.colors import LogNorm  # imported lazily, as the caller imports pyplot (Agg first)
        from matplotlib.ticker import FormatStrFormatter

        fig, axes = plt.subplots(1, len(models), figsize=(5.5 * len(models), 4.2), squeeze=False)
        for ax, model in zip(axes[0], models):
            mk = [k for k in exp_keys if k[0] == model]
            T0s = sorted({settings[k]["T0"] for k in mk})
            rhos = sorted({settings[k]["rho"] for k in mk})
            seeds = grid_seeds(table, mk)
            grid = np.full((len(T0s), len(rhos)), np.nan)
            for k in mk:
                grid[T0s.index(settings[k]["T0"]), rhos.index(settings[k]["rho"])] = \
                    np.mean([r["minFDE6"] for r in table[k] if r["seed"] in seeds])
            # log colours: one cell that never split (~20 m) would otherwise flatten the 4-7 m cells
            norm = LogNorm(vmin=np.nanmin(grid), vmax=np.nanmax(grid))
            im = ax.imshow(grid, cmap="viridis_r", aspect="auto", norm=norm)
            for i in range(len(T0s)):
                for j in range(len(rhos)):
                    if np.isfinite(grid[i, j]):
                        # dark text on the light (low) end of viridis_r, white on the dark end
                        ax.text(j, i, f"{grid[i, j]:.1f}", ha="center", va="center", fontsize=10,
                                color="k" if norm(grid[i, j]) < 0.5 else "w")
            ax.set_xticks(range(len(rhos)), [f"{r:g}" for r in rhos])
            ax.set_yticks(range(len(T0s)), [f"{t:g}" for t in T0s])
            ax.set_xlabel("rho (per epoch)")
            ax.set_ylabel("T0 (metres of ADE)")
            ref = [r["minFDE6"] for r in table.get((model, "wta"), []) if r["seed"] in seeds]
            seed_list = f"seed{'s' * (len(seeds) > 1)} {', '.join(map(str, sorted(seeds)))}"
            ax.set_title(f"{model}: aWTA val minFDE6 (m), {seed_list}" +
                         (f"; WTA {np.mean(ref):.2f}" if len(ref) == len(seeds) else ""), fontsize=10)
            bar = fig.colorbar(im, ax=ax)
            metres = FormatStrFormatter("%g")  # a log axis would print 5 x 10^0
            bar.ax.yaxis.set_major_formatter(metres)
            bar.ax.yaxis.set_minor_formatter(metres)
        fig.tight_layout()
        fig.savefig(out / "sensitivity.png", dpi=110)
        plt.close(fig)

        # phase transitions: if the hypotheses split at a critical temperature, every schedule's curve
        # drops at the same T, whatever T0 and rho
        fig, axes = plt.subplots(1, len(models), figsize=(6.5 * len(models), 4.2), squeeze=False)
        for ax, model in zip(axes[0], models):
            mk = [k for k in cells if k[0] == model]
            colours = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(mk), 1)))
            for colour, k in zip(colours, mk):
                for hist in _histories(evals, *k)[:1]:
                    T = [h.get("temperature", math.nan) for h in hist]
                    st = settings[k]
                    label = f"T0={st['T0']:g} " + (f"rho={st['rho']:g}" if st["schedule"] == "exp" else "linear")
                    label += f" ({st['epochs']} ep)" if st["epochs"] != budget else ""
                    ax.semilogx(T, [h["minADE6"] for h in hist], marker=".", label=label, color=colour,
                                linestyle="--" if st["schedule"] == "linear" else "-")
            ax.invert_xaxis()
            ax.set_xlabel("temperature T of the epoch (m of ADE, falling to the right)")
            ax.set_ylabel("val minADE6 after the epoch (m, the unit of T)")
            ax.set_title(f"{model}: aWTA, seed 0")
            ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        fig.savefig(out / "awta_phase.png", dpi=110)
        plt.close(fig)
    else:  # no grid among the finished runs: a figure left from an earlier report would not match the table
        for name in ("sensitivity.png", "awta_phase.png"):
            (out / name).unlink(missing_ok=True)
        print("no T0 x rho grid among the finished runs (`python -m studies.wta grid`): "
              "sensitivity.png and awta_phase.png not written")
    return text


def _fewer_hypotheses(table, settings, out: Path, refs: dict | None = None) -> str:
    """MTR with 6 queries + aWTA against 64 queries + WTA + NMS (paper Table IV analogue), with the 6-query
    WTA runs beside them: what NMS over 64 hypotheses adds to WTA, and what aWTA adds without it. The T0 x rho
    grid (`is_grid`) and the L2 ablation stay in their own tables."""
    keys = [k for k in sorted(table) if k[0].startswith("mtr") and
            (k[0].endswith("_nms") or settings[k]["method"] in ("awta", "wta") and not is_grid(k[1])
             and settings[k]["regression"] == "nll")]
    cols = ["minADE6", "minFDE6", "MR", "FDE_missed", "brier_minFDE6", "train_epoch_s"]
    lines = ["| model | loss | queries | seeds | minADE6 | minFDE6 | MR | minFDE6 of misses | brier_minFDE6 "
             "| train s / epoch |", "|---|---|---|---|---|---|---|---|---|---|"]
    for k in keys:
        rows, st = table[k], settings[k]
        lines.append(f"| {k[0]} | {k[1]} | {st['queries']} | {len(rows)} | " +
                     " | ".join(_fmt([r[c] for r in rows], 3 if c == "MR" else 2) for c in cols) + " |")
    lines += _reference_lines(refs, cols)
    text = "\n".join(lines)
    (out / "fewer_hypotheses.md").write_text(text + "\n")
    return text


def _learning_curves(plt, evals, main_keys, out: Path) -> None:
    """Mean val minFDE6 over seeds per epoch, aWTA's temperature on a second axis."""
    models = sorted({m for m, _ in main_keys})
    fig, axes = plt.subplots(1, len(models), figsize=(6.5 * len(models), 4.2), squeeze=False)
    for ax, model in zip(axes[0], models):
        for loss in sorted(lo for m, lo in main_keys if m == model):
            hists = _histories(evals, model, loss)
            n = min(len(h) for h in hists)
            if n == 0:
                continue
            ep = [hists[0][i]["epoch"] for i in range(n)]
            ax.plot(ep, [np.mean([h[i]["minFDE6"] for h in hists]) for i in range(n)], label=loss, marker=".")
            if loss == "awta":
                tax = ax.twinx()
                tax.semilogy(ep, [hists[0][i].get("temperature", math.nan) for i in range(n)], "k:", label="T")
                tax.set_ylabel("aWTA temperature T (m, dotted)")
        ax.set_title(model)
        ax.set_xlabel("epoch")
        ax.set_ylabel("val minFDE6 (m)")
        ax.legend(loc="upper center", ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=110)
    plt.close(fig)


def _hypotheses_curves(plt, evals, main_keys, out: Path) -> None:
    """Effective number of hypotheses (val ``eff_hyp``, logged every epoch) per epoch, mean over seeds, per
    model and loss; aWTA's temperature on a second axis. Runs whose history predates the column are left out."""
    curves = {}
    for model, loss in main_keys:
        hists = [h for h in _histories(evals, model, loss) if h and "eff_hyp" in h[0]]
        if hists:
            curves[(model, loss)] = hists
    path = out / "effective_hypotheses.png"
    models = sorted({m for m, _ in curves})
    if not models:
        path.unlink(missing_ok=True)  # a figure of an earlier report would not match these runs
        return
    fig, axes = plt.subplots(1, len(models), figsize=(6.5 * len(models), 4.2), squeeze=False)
    for ax, model in zip(axes[0], models):
        for (m, loss), hists in sorted(curves.items()):
            if m != model:
                continue
            n = min(len(h) for h in hists)
            ep = [hists[0][i]["epoch"] for i in range(n)]
            ax.plot(ep, [np.mean([h[i]["eff_hyp"] for h in hists]) for i in range(n)], marker=".",
                    label=f"{loss} ({len(hists)} seeds)")
            if loss == "awta":
                tax = ax.twinx()
                tax.semilogy(ep, [hists[0][i].get("temperature", math.nan) for i in range(n)], "k:")
                tax.set_ylabel("aWTA temperature T (m, dotted)")
        ax.set_ylim(0.9, 6.1)
        ax.set_title(f"{model}: hypotheses that win, exp(entropy of the winner shares)", fontsize=9)
        ax.set_xlabel("epoch")
        ax.set_ylabel("effective hypotheses on val (1 = collapsed, 6 = all used)")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _scene_grid(plt, pair, model: str, path: Path) -> None:
    """Rows: WTA, aWTA; columns: the same validation samples, one per branch (rarest first), drawn from
    each run's `EVAL_FILE` (``shown_*``) on the validation split of the WTA run."""
    from unitraj_awta.data.dataset import collate_samples

    ds = val_datamodule(run_dir(model, "wta", 0)).dataset("val")
    n = len(pair[0][1]["shown"])
    fig, axes = plt.subplots(2, n, figsize=(4 * n, 8), squeeze=False)
    for row, (loss, ev) in enumerate(pair):
        for col, k in enumerate(ev["shown"]):
            ax = axes[row, col]
            i = int(ev["index"][k])
            b = collate_samples([ds[i]])
            mp, mm = b.map_feats[0].numpy(), b.map_mask[0].numpy()
            for poly, m in zip(mp, mm):
                ax.plot(poly[m, 0], poly[m, 1], color="0.8", lw=0.6)
            hist = b.agent_feats[0, 0].numpy()[b.agent_mask[0, 0].numpy()]
            ax.plot(hist[:, 0], hist[:, 1], "k-", lw=2)
            gt = b.target[0].numpy()[b.target_mask[0].numpy()]
            ax.plot(gt[:, 0], gt[:, 1], "g--", lw=2, label="ground truth")
            for t, p in zip(ev["shown_trajs"][col], ev["shown_probs"][col]):
                ax.plot(t[:, 0], t[:, 1], color="tab:red", alpha=0.25 + 0.75 * float(p), lw=1.5)
                ax.plot(t[-1, 0], t[-1, 1], "o", color="tab:red", alpha=0.25 + 0.75 * float(p), ms=3)
            ax.set_aspect("equal")
            ax.set_xlim(-30, 90)
            ax.set_ylim(-60, 60)
            ax.set_title(f"{loss}: sample {i}, branch {int(ev['label'][k])}", fontsize=9)
    fig.suptitle(f"{model}: the same validation scenes under WTA (top) and aWTA (bottom); "
                 "6 hypotheses, opacity = score")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="the table: models x losses x seeds")
    g = sub.add_parser("grid", help="aWTA sensitivity: T0 x rho (+ linear schedule)")
    for p in (r, g):
        p.add_argument("--models", nargs="+", default=["wayformer_tiny", "mtr_tiny", "mlp_reference"])
        p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
        p.add_argument("--epochs", type=int, default=30)
        # >= 4,000 scenes: >= 400 optimizer steps of 32 per epoch, the schedule's unit
        p.add_argument("--train-scenes", type=int, default=4000)
        p.add_argument("--val-scenes", type=int, default=600)
        # T0 in metres of ADE; the official schedule: T0 10, rho 0.834 per epoch (T = 0.05 m at epoch 30)
        p.add_argument("--T0", type=float, default=10.0, help="aWTA T0 (metres of ADE)")
        p.add_argument("--rho", type=float, default=0.834)
        p.add_argument("--schedule", choices=["exp", "linear"], default="exp", help="aWTA temperature schedule")
        p.add_argument("--set", nargs="*", default=[], help="extra Hydra overrides for every run (with --tag)")
        p.add_argument("--tag", default="", help="suffix of the loss name in the run folders")
        p.add_argument("--parallel", type=int, default=2, help="runs at once (one thread each)")
    r.add_argument("--losses", nargs="+", default=["wta", "rwta", "ewta", "dac", "awta", *LOSS_VARIANTS])
    g.add_argument("--T0s", nargs="+", type=float, default=[2.0, 10.0, 30.0])
    g.add_argument("--rhos", nargs="+", type=float, default=[0.7, 0.834, 0.9])
    g.add_argument("--linear", action="store_true", help="also the linear schedule from each T0")
    ev = sub.add_parser("evaluate", help=f"write {EVAL_FILE} of finished runs from their local checkpoints")
    ev.add_argument("runs", nargs="*", help="run folders (default: every finished run with a checkpoint)")
    rep = sub.add_parser("report")
    rep.add_argument("--out", default=str(ROOT / "docs" / "study"))
    rep.add_argument("--benchmarks", default=str(ROOT / "BENCHMARKS.md"),
                     help="fill its <!-- study:NAME --> blocks with the tables ('' = leave it alone)")
    args = ap.parse_args(argv)
    return {"run": cmd_run, "grid": cmd_grid, "evaluate": cmd_evaluate, "report": cmd_report}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
