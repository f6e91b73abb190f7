"""The WTA-family study on synthetic multimodal scenes (issue 7, part 1), resumable run by run.

    python -m benchmarks.study_wta run    [--models wayformer_tiny mtr_tiny] [--losses wta rwta ewta dac awta]
                                          [--seeds 0 1 2] [--epochs 10] [--parallel 2]
    python -m benchmarks.study_wta report [--out docs/study]

`run` launches one `train.py -m` job per (model, loss, seed) that has no `metrics.json` yet (a Hydra
multirun of one job each, so each run is its own process and its own folder under
`benchmarks/results/study/`; a killed run restarts from its `last.ckpt`). All runs share one synthetic
split (seed 0) and one budget (epochs, batch size). `report` evaluates every finished run's last
checkpoint on the validation split and writes the table (mean ± std over seeds), per-branch miss rates,
learning curves with the temperature, and WTA-vs-aWTA plots of the same scenes.

Definitions used in the table:
- effective hypotheses: exp(entropy) of the histogram of which of the 6 kept modes is closest to the
  ground truth (by FDE) over the validation set; 6 = every mode wins equally often, 1 = one mode wins all.
- branch covered: some hypothesis ends within 5 m of the true endpoint (looser than MR@2m, which also
  asks for the right speed profile); per-branch MR uses the generator's branch label (0 = straight,
  the likeliest, ... 3 = U-turn, the rarest).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "study"
DATA = ROOT / "data" / "study"
COVER_RADIUS = 5.0


def run_dir(model: str, loss: str, seed: int, tag: str = "") -> Path:
    return RESULTS / f"{model}__{loss}{tag}__s{seed}"


def study_overrides(args: argparse.Namespace) -> list[str]:
    """What every run shares: data, budget, logging."""
    return [
        f"paths.data_dir={DATA}", "data=synthetic", "data.synthetic.seed=0",
        f"data.synthetic.train_scenes={args.train_scenes}", f"data.synthetic.val_scenes={args.val_scenes}",
        f"trainer.max_epochs={args.epochs}", "trainer.enable_progress_bar=false",
        "trainer.enable_model_summary=false", "logger=csv", "callbacks.plots=null",
        f"loss.T0={args.T0}" if args.T0 is not None else None,
        f"loss.rho={args.rho}" if args.rho is not None else None,
        f"loss.schedule={args.schedule}", f"loss.linear_end={args.epochs}",
    ]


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


def launch(model: str, loss: str, seed: int, args: argparse.Namespace) -> tuple[str, int]:
    out = run_dir(model, loss, seed, args.tag)
    if finished(out, args.epochs):
        return f"{out.name}: done", 0
    last = out / "checkpoints" / "last.ckpt"
    extra = [f"ckpt_path={last}"] if last.is_file() else []
    awta_only = loss == "awta"
    overrides = [o for o in study_overrides(args) if o and (awta_only or not o.startswith(("loss.T0", "loss.rho", "loss.sched", "loss.linear")))]
    cmd = [sys.executable, "train.py", "-m", f"model={model}", f"loss={loss}", f"seed={seed}", *overrides,
           *extra, f"hydra.sweep.dir={out.parent}", f"hydra.sweep.subdir={out.name}"]
    env = dict(os.environ, WANDB_MODE="disabled", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "train.log", "a") as log:
        rc = subprocess.call(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    return f"{out.name}: {'ok' if rc == 0 else f'failed (rc {rc}, see train.log)'}", rc


def cmd_run(args: argparse.Namespace) -> int:
    jobs = [(m, lo, s) for s in args.seeds for m in args.models for lo in args.losses]
    with ThreadPoolExecutor(max_workers=args.parallel) as pool:
        results = list(pool.map(lambda j: launch(*j, args), jobs))
    for line, _ in results:
        print(line)
    return 1 if any(rc for _, rc in results) else 0


# ------------------------------------------------------------------------------------------- report


def evaluate_run(path: Path) -> dict:
    """Per-sample validation results of a run's last checkpoint (cached in eval.npz)."""
    cache = path / "eval.npz"
    ckpt = path / "checkpoints" / "last.ckpt"
    if cache.is_file() and cache.stat().st_mtime >= ckpt.stat().st_mtime:
        return dict(np.load(cache))
    import torch

    from unitraj_awta.metrics import forecasting_metrics
    from unitraj_awta.module import datamodule_for, load_module

    torch.set_num_threads(1)
    module = load_module(ckpt).eval()
    dm = datamodule_for(module, {"synthetic": None, "val_batch_size": 64})
    dm.setup("validate")
    parts: dict[str, list] = {k: [] for k in ("minFDE", "minADE", "miss", "brier", "winner", "cover", "label",
                                              "trajs", "probs", "index")}
    with torch.no_grad():
        for batch in dm.val_dataloader():
            sel = module.model.select_modes(module.model(batch), k=6)
            trajs, probs = sel.trajs[..., 0:2].float(), sel.probabilities().float()
            m = forecasting_metrics(trajs, probs, batch.target[..., 0:2], batch.target_mask)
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
            parts["trajs"].append(trajs)
            parts["probs"].append(probs)
            parts["index"].append(batch.sample_index)
    out = {k: torch.cat(v).numpy() for k, v in parts.items()}
    np.savez(cache, **out)
    return out


def summarise(ev: dict) -> dict[str, float]:
    hist = np.bincount(ev["winner"], minlength=6) / len(ev["winner"])
    nz = hist[hist > 0]
    row = {"minADE6": ev["minADE"].mean(), "minFDE6": ev["minFDE"].mean(), "MR": ev["miss"].mean(),
           "brier_minFDE6": ev["brier"].mean(), "eff_hyp": float(np.exp(-(nz * np.log(nz)).sum())),
           "covered": ev["cover"].mean()}
    for b in range(4):
        sel = ev["label"] == b
        row[f"MR_branch{b}"] = ev["miss"][sel].mean() if sel.any() else float("nan")
        row[f"n_branch{b}"] = int(sel.sum())
    return {k: float(v) for k, v in row.items()}


def _fmt(values: list[float], digits: int = 2) -> str:
    v = np.array(values, float)
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} ± {v.std(ddof=1):.{digits}f}"


def cmd_report(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from unitraj_awta.module import read_history

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = sorted(p for p in RESULTS.glob("*__*__s*") if finished(p, _planned_epochs(p)))
    if not runs:
        print(f"no finished runs under {RESULTS}; run `python -m benchmarks.study_wta run` first")
        return 1
    table: dict[tuple[str, str], list[dict]] = {}
    evals = {}
    for p in runs:
        model, loss, seed = p.name.split("__")
        ev = evaluate_run(p)
        evals[(model, loss, seed)] = ev
        table.setdefault((model, loss), []).append(summarise(ev))
    cols = ["minADE6", "minFDE6", "MR", "brier_minFDE6", "eff_hyp", "covered",
            "MR_branch0", "MR_branch1", "MR_branch2", "MR_branch3"]
    lines = ["| model | loss | seeds | " + " | ".join(cols) + " |", "|---|---|---|" + "---|" * len(cols)]
    for (model, loss), rows in sorted(table.items()):
        lines.append(f"| {model} | {loss} | {len(rows)} | " +
                     " | ".join(_fmt([r[c] for r in rows], 3 if c.startswith(("MR", "cov")) else 2) for c in cols)
                     + " |")
    n_branch = {b: table[next(iter(table))][0][f"n_branch{b}"] for b in range(4)}
    lines.append("")
    lines.append("Validation samples per branch (0 straight … 3 U-turn): " +
                 ", ".join(f"{b}: {int(n)}" for b, n in n_branch.items()))
    text = "\n".join(lines)
    (out / "table.md").write_text(text + "\n")
    json.dump({f"{m}/{lo}": rows for (m, lo), rows in table.items()}, open(out / "table.json", "w"), indent=2)
    print(text)

    # learning curves (mean over seeds) with aWTA's temperature on a second axis
    models = sorted({m for m, _ in table})
    fig, axes = plt.subplots(1, len(models), figsize=(6.5 * len(models), 4.2), squeeze=False)
    for ax, model in zip(axes[0], models):
        for loss in sorted({lo for m, lo in table if m == model}):
            hists = [read_history(run_dir(model, loss, int(s[1:])) / "history.csv")
                     for (m, lo, s) in evals if m == model and lo == loss]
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

    # the same validation scenes under WTA and aWTA (paper's Figure 1 analogue)
    for model in models:
        pair = [(lo, evals.get((model, lo, "s0"))) for lo in ("wta", "awta")]
        if any(ev is None for _, ev in pair):
            continue
        _scene_grid(plt, pair, model, out / f"wta_vs_awta_{model}.png")
    print(f"wrote {out}/table.md, table.json, learning_curves.png, wta_vs_awta_*.png")
    return 0


def _scene_grid(plt, pair, model: str, path: Path, n: int = 4) -> None:
    """Rows: WTA, aWTA; columns: the same validation samples (rare branches first)."""
    from unitraj_awta.data.dataset import collate_samples
    from unitraj_awta.module import datamodule_for, load_module

    dm = datamodule_for(load_module(run_dir(model, "wta", 0) / "checkpoints" / "last.ckpt"), {"synthetic": None})
    dm.setup("validate")
    ds = dm.datasets["val"]
    ev0 = pair[0][1]
    order = np.argsort(-ev0["label"], kind="stable")[:n]
    fig, axes = plt.subplots(2, n, figsize=(4 * n, 8), squeeze=False)
    for row, (loss, ev) in enumerate(pair):
        for col, k in enumerate(order):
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
            for t, p in zip(ev["trajs"][k], ev["probs"][k]):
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
    r = sub.add_parser("run")
    r.add_argument("--models", nargs="+", default=["wayformer_tiny", "mtr_tiny"])
    r.add_argument("--losses", nargs="+", default=["wta", "rwta", "ewta", "dac", "awta"])
    r.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    r.add_argument("--epochs", type=int, default=10)
    r.add_argument("--train-scenes", type=int, default=500)
    r.add_argument("--val-scenes", type=int, default=120)
    # a 10-epoch budget needs a faster anneal than the paper's 150 epochs: T falls from 10 m to ~0.2 m of ADE
    r.add_argument("--T0", type=float, default=10.0, help="aWTA T0 (metres of ADE)")
    r.add_argument("--rho", type=float, default=0.65)
    r.add_argument("--schedule", choices=["exp", "linear"], default="exp", help="aWTA temperature schedule")
    r.add_argument("--tag", default="", help="suffix of the loss name in the run folders (sensitivity runs)")
    r.add_argument("--parallel", type=int, default=2, help="runs at once (one thread each)")
    rep = sub.add_parser("report")
    rep.add_argument("--out", default=str(ROOT / "docs" / "study"))
    args = ap.parse_args(argv)
    return cmd_run(args) if args.cmd == "run" else cmd_report(args)


if __name__ == "__main__":
    sys.exit(main())
