"""Plots: a sample with map, agents, history, ground truth and the K hypotheses shaded by score; the
training curves (minADE / minFDE and temperature per epoch: the paper's phase-transition figure).

    python -m unitraj_awta.viz ckpt_path=RUN/checkpoints/last.ckpt n=16 out=DIR [data.val_dir=...]
    python -m unitraj_awta.viz history=RUN/history.csv out=curves.png

Everything draws on `matplotlib.figure.Figure` objects (no pyplot state), so it is safe in callbacks.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import lightning as L
import matplotlib
import numpy as np
import torch
from lightning.pytorch.loggers import TensorBoardLogger, WandbLogger
from matplotlib.figure import Figure

from unitraj_awta.data.batch import Batch
from unitraj_awta.geometry import last_valid_index

CMAP = "plasma"


def _np(x) -> np.ndarray:
    return x.detach().float().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def plot_sample(ax, batch: Batch, i: int, trajs=None, probs=None, title: str | None = None) -> None:
    """Draw sample `i` of `batch` on `ax` in its agent frame.

    Args:
        trajs: [B, K, T, >=2] predicted positions (or None); probs: [B, K] scores (shade and width).
    """
    mpts, mmask = _np(batch.map_feats[i, :, :, 0:2]), _np(batch.map_mask[i]).astype(bool)
    for pts, m in zip(mpts, mmask):
        if m.sum() > 1:
            ax.plot(pts[m, 0], pts[m, 1], color="0.75", lw=0.6, zorder=1)
    apos, amask = _np(batch.agent_feats[i, :, :, 0:2]), _np(batch.agent_mask[i]).astype(bool)
    for n in range(1, apos.shape[0]):  # context agents: history and current position
        m = amask[n]
        if m.any():
            ax.plot(apos[n, m, 0], apos[n, m, 1], color="tab:blue", alpha=0.35, lw=1.0, zorder=2)
            last = last_valid_index(m)
            ax.scatter(apos[n, last, 0], apos[n, last, 1], s=10, color="tab:blue", alpha=0.5, zorder=2)
    m0 = amask[0]
    ax.plot(apos[0, m0, 0], apos[0, m0, 1], color="navy", lw=2.0, zorder=4, label="history")
    gt, gmask = _np(batch.target[i, :, 0:2]), _np(batch.target_mask[i]).astype(bool)
    shown = [apos[0, m0], gt[gmask]]
    if trajs is not None:
        tr = _np(trajs[i])[..., 0:2]
        p = _np(probs[i]) if probs is not None else np.full(tr.shape[0], 1.0 / tr.shape[0])
        cmap = matplotlib.colormaps[CMAP]
        scale = p / max(float(p.max()), 1e-12)
        for k in np.argsort(p):  # most likely drawn last, on top
            c = cmap(0.15 + 0.8 * scale[k])
            ax.plot(tr[k, :, 0], tr[k, :, 1], color=c, lw=0.8 + 2.2 * scale[k], alpha=0.4 + 0.6 * scale[k], zorder=5)
            ax.scatter(tr[k, -1, 0], tr[k, -1, 1], color=c, s=14, zorder=6)
            ax.annotate(f"{p[k]:.2f}", tr[k, -1], fontsize=6, color=c, zorder=7)
        shown.append(tr.reshape(-1, 2))
    ax.plot(gt[gmask, 0], gt[gmask, 1], color="tab:green", lw=2.0, ls="--", zorder=8, label="ground truth")
    if gmask.any():
        ax.scatter(*gt[gmask][-1], marker="*", s=60, color="tab:green", zorder=9)
    pts = np.concatenate([s for s in shown if len(s)] or [np.zeros((1, 2))])
    lo, hi = pts.min(0), pts.max(0)
    half = max(float((hi - lo).max()) / 2 + 10.0, 20.0)
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ax.set_title(title or f"{batch.scenario_id[i]} / {batch.track_id[i]}", fontsize=7)


def sample_figure(batch: Batch, i: int, trajs=None, probs=None, title: str | None = None) -> Figure:
    fig = Figure(figsize=(5, 5), dpi=110)
    plot_sample(fig.add_subplot(1, 1, 1), batch, i, trajs, probs, title)
    fig.tight_layout()
    return fig


def save_sample_plots(batch: Batch, trajs, probs, out_dir: str | Path, prefix: str = "sample",
                      indices: Sequence[int] | None = None, start: int = 0) -> list[Path]:
    """One PNG per sample of `indices` (default: all of the batch) as ``{prefix}_{start + j:03d}.png``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for j, i in enumerate(range(batch.batch_size) if indices is None else indices):
        fig = sample_figure(batch, i, trajs, probs)
        path = out / f"{prefix}_{start + j:03d}.png"
        fig.savefig(path)
        paths.append(path)
    return paths


class ValidationPlots(L.Callback):
    """Every `every_n_epochs` validations, plots the first `num_plots` samples of the first val batch
    with the kept hypotheses: PNGs in `out_dir`, and images in the logger when it is wandb / TensorBoard."""

    def __init__(self, num_plots: int = 4, every_n_epochs: int = 1, out_dir: str | Path = "plots") -> None:
        self.num_plots, self.every_n_epochs, self.out_dir = int(num_plots), int(every_n_epochs), Path(out_dir)

    def on_validation_batch_end(self, trainer: L.Trainer, pl_module, outputs, batch, batch_idx: int,
                                dataloader_idx: int = 0) -> None:
        if (batch_idx != 0 or dataloader_idx != 0 or self.num_plots <= 0 or trainer.sanity_checking
                or not trainer.is_global_zero or not isinstance(outputs, dict)):
            return
        epoch = trainer.current_epoch
        last = trainer.max_epochs is not None and epoch == trainer.max_epochs - 1
        if epoch % self.every_n_epochs != 0 and not last:
            return
        n = min(self.num_plots, batch.batch_size)
        paths = save_sample_plots(batch, outputs["trajs"], outputs["probs"], self.out_dir, f"epoch{epoch:03d}",
                                  range(n))
        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger):
                logger.log_image(key="val/samples", images=[str(p) for p in paths], step=trainer.global_step)
            elif isinstance(logger, TensorBoardLogger):
                for j in range(n):
                    logger.experiment.add_figure(f"val/sample_{j}", sample_figure(batch, j, outputs["trajs"],
                                                                                  outputs["probs"]), epoch)


def training_curves_figure(rows: list[dict[str, float]], num_modes: int = 6) -> Figure:
    """minADE / minFDE (left axis) and the aWTA temperature (right axis, log) per epoch."""
    fig = Figure(figsize=(6.5, 4), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    epochs = [r["epoch"] for r in rows]
    for key, style in ((f"minADE{num_modes}", "-o"), (f"minFDE{num_modes}", "-s")):
        if rows and key in rows[0]:
            ax.plot(epochs, [r[key] for r in rows], style, ms=3, label=key)
    ax.set_xlabel("epoch")
    ax.set_ylabel("metres")
    temps = [r.get("temperature", float("nan")) for r in rows]
    if any(math.isfinite(t) and t > 0 for t in temps):
        ax2 = ax.twinx()
        ax2.plot(epochs, temps, "--", color="tab:red", label="temperature")
        ax2.set_yscale("log")
        ax2.set_ylabel("temperature", color="tab:red")
        ax2.legend(loc="upper center", fontsize=7)
    ax.legend(loc="upper right", fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_training_curves(history: str | Path, out: str | Path, num_modes: int = 6) -> Path:
    """Render a run's ``history.csv`` (written by `unitraj_awta.history.HistoryLogger`) to `out` (PNG)."""
    from unitraj_awta.history import read_history

    rows = read_history(history)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    training_curves_figure(rows, num_modes).savefig(out)
    return out


@torch.no_grad()
def render_checkpoint(ckpt_path: str | Path, n: int = 16, out: str | Path = "plots",
                      data_overrides: dict | None = None, device: str = "cpu") -> list[Path]:
    """Plot the first `n` validation samples of the data a checkpoint was trained on (or `data_overrides`);
    the cache must exist (a synthetic split is made by `python train.py` / data_prep, not here)."""
    from unitraj_awta.module import datamodule_for, load_module

    module = load_module(ckpt_path, map_location=device).eval()
    dm = datamodule_for(module, data_overrides)
    dm.setup("validate")
    paths: list[Path] = []
    for batch in dm.val_dataloader():
        if len(paths) >= n:
            break
        batch = batch.to(device)
        sel = module.model.select_modes(module.model(batch), k=module.hparams["num_modes"])
        take = range(min(n - len(paths), batch.batch_size))
        paths += save_sample_plots(batch, sel.trajs, sel.probabilities(), out, "sample", take, start=len(paths))
    return paths


def main(argv: Sequence[str] | None = None) -> None:
    from omegaconf import OmegaConf

    args = OmegaConf.from_cli(list(sys.argv[1:] if argv is None else argv))
    if args.get("history"):
        print(plot_training_curves(args.history, args.get("out", "curves.png"), int(args.get("num_modes", 6))))
        return
    if not args.get("ckpt_path"):
        raise SystemExit("usage: python -m unitraj_awta.viz ckpt_path=CKPT [n=16] [out=DIR] [data.val_dir=...]\n"
                         "       python -m unitraj_awta.viz history=RUN/history.csv [out=curves.png]")
    data = cast("dict[str, Any]", OmegaConf.to_container(args.get("data", OmegaConf.create({}))))
    paths = render_checkpoint(args.ckpt_path, int(args.get("n", 16)), args.get("out", "plots"), data,
                              args.get("device", "cpu"))
    print(f"wrote {len(paths)} plots to {Path(args.get('out', 'plots')).resolve()}")


if __name__ == "__main__":
    main()
