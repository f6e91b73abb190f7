"""Underfitting or overfitting? minFDE6 / MissRate of finished study runs on their own training samples
beside their validation split, from each run's local ``checkpoints/last.ckpt``.

    python -m studies.train_fit mtr_tiny__awta_T2_rho0.834__s0 mtr_tiny__wta_late_lr__s0 [--samples 1024]

The first ``--samples`` training samples in the cache's order (no shuffling, so every run sees the same
ones); train close to val means the run underfits.
"""

from __future__ import annotations

import sys

from studies import wta


def split_metrics(module, loader) -> dict[str, float]:
    """minFDE6 and MR@2m of `module`'s 6 selected modes over `loader`'s batches, pooled over samples."""
    import torch

    fde, miss = [], []
    for _, _, _, m in wta.predict_batches(module, loader):
        fde.append(m["minFDE"])
        miss.append(m["miss"].float())
    return {"minFDE6": float(torch.cat(fde).mean()), "MR": float(torch.cat(miss).mean())}


def fit_rows(name: str, path, module, samples: int) -> list[str]:
    """The table line of one run: its first `samples` training samples beside its validation split."""
    dm = wta.val_datamodule(path, val_batch_size=64)
    fit = split_metrics(module, wta.in_order_loader(dm, "train", samples))
    val = wta.summarise(wta.evaluate_run(path))
    return [f"| {name} | {fit['minFDE6']:.2f} | {fit['MR']:.3f} | {val['minFDE6']:.2f} | {val['MR']:.3f} |"]


def main(argv: list[str] | None = None) -> int:
    return wta.probe_runs(__doc__ or "", "training samples, the first in cache order",
                          "| run | train minFDE6 | train MR | val minFDE6 | val MR |\n|---|---|---|---|---|", fit_rows, argv)


if __name__ == "__main__":
    sys.exit(main())
