"""`python -m data_prep intention-points --cache DIR --k 64 --output FILE`: MTR intention points for a cache.

k-means (per object type) on the final valid future position of each sample's predicted agent, in its
own frame; deterministic under --seed. Writes an npz with one [k, 2] array per type that has at least
k samples. Models read it through `model.intention_points=FILE` (the 6-query MTR derives its 6 centres
from the 64 as SPEC §2 says).
"""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np


def endpoints_from_cache(cache_dir: str) -> tuple[np.ndarray, np.ndarray]:
    """(endpoints [S', 2], object_types [S']) of the samples with a valid future step."""
    from unitraj_awta.data.cache import CacheReader

    reader = CacheReader(cache_dir)
    target = reader.column("target")  # [S, T, 4]
    mask = reader.column("target_mask").astype(bool)  # [S, T]
    final = reader.column("target_final_idx").astype(np.int64)  # [S]
    types = reader.column("object_type")
    if target.shape[0] == 0:
        raise SystemExit(f"cache {cache_dir!r} holds no samples")
    rows = np.arange(target.shape[0])
    keep = mask.any(-1) & mask[rows, final]
    return target[rows, final, 0:2][keep], types[keep]


def main(argv: list[str] | None = None) -> int:
    from unitraj_awta.models.intention_points import compute_intention_points, save_intention_points

    p = argparse.ArgumentParser(prog="python -m data_prep intention-points", description=__doc__)
    p.add_argument("--cache", required=True, help="cache directory (a training split)")
    p.add_argument("--k", type=int, default=64, help="clusters per object type (64 for MTR)")
    p.add_argument("--output", required=True, help="npz file to write")
    p.add_argument("--seed", type=int, default=0, help="KMeans random_state")
    p.add_argument("--n-init", type=int, default=10, help="KMeans restarts")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)

    ends, types = endpoints_from_cache(args.cache)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        points = compute_intention_points(ends, types, args.k, seed=args.seed, n_init=args.n_init)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    save_intention_points(args.output, points)
    counts = ", ".join(f"{name} {pts.shape[0]}" for name, pts in points.items())
    print(f"wrote {args.output}: {counts} points from {ends.shape[0]} samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
