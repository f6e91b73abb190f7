"""Underfitting or overfitting? minFDE6 / MissRate of finished study runs on their own training samples
beside their validation split, from each run's local ``checkpoints/last.ckpt``.

    python -m studies.train_fit mtr_tiny__awta_T2_rho0.834__s0 mtr_tiny__wta_late_lr__s0 [--samples 1024]

The first ``--samples`` training samples in the cache's order (no shuffling, so every run sees the same
ones); train close to val means the run underfits.
"""

from __future__ import annotations

import argparse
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run folder names under studies/results/wta")
    ap.add_argument("--samples", type=int, default=1024, help="training samples, the first in cache order")
    args = ap.parse_args(argv)
    import torch
    from torch.utils.data import DataLoader, Subset

    from unitraj_awta.module import load_module

    torch.set_num_threads(1)
    print("| run | train minFDE6 | train MR | val minFDE6 | val MR |\n|---|---|---|---|---|")
    for name in args.runs:
        path = wta.RESULTS / name
        ckpt = path / "checkpoints" / "last.ckpt"
        if not ckpt.is_file():
            print(f"{path}: no checkpoints/last.ckpt on this machine (checkpoints are not committed)", file=sys.stderr)
            return 1
        module = load_module(ckpt).eval()
        dm = wta.val_datamodule(path, val_batch_size=64)
        train = dm.dataset("train")
        n = min(args.samples, len(train))
        fit = split_metrics(module, DataLoader(Subset(train, range(n)), batch_size=64, shuffle=False, **dm.loader_kw))
        val = wta.summarise(wta.evaluate_run(path))
        print(f"| {name} | {fit['minFDE6']:.2f} | {fit['MR']:.3f} | {val['minFDE6']:.2f} | {val['MR']:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
