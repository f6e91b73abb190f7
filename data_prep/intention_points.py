"""MTR's intention points of a training cache: k-means (per object type) on the final valid future
position of each sample's predicted agent, in its own frame; deterministic under a seed.

    python -m data_prep intention-points --cache DIR --k 64 --output FILE

writes an npz with one [k, 2] array per type that has at least k samples. `ensure_intention_points`
does the same once per cache for train.py (a model config with `intention_points: null`) and stores the
file beside the cache, where later runs find it. Models read the points through
`model.intention_points` (the 6-query MTR derives its 6 centres from the 64 as docs/method.md §2 says).
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import sys
import time
import warnings
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

SEED = 0  # fixed KMeans random_state of the stored points: every run of a cache gets the same points


def endpoints_from_cache(cache_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(endpoints [S', 2], object_types [S']) of the samples with a valid final future step."""
    from unitraj_awta.data.cache import CacheReader

    reader = CacheReader(cache_dir)
    target = reader.column("target")  # [S, T, 4]
    if target.shape[0] == 0:
        raise ValueError(f"cache {str(cache_dir)!r} holds no samples")
    mask = reader.column("target_mask").astype(bool)  # [S, T]
    final = reader.column("target_final_idx").astype(np.int64)  # [S]
    types = reader.column("object_type")
    rows = np.arange(target.shape[0])
    keep = mask.any(-1) & mask[rows, final]
    return target[rows, final, 0:2][keep], types[keep]


def stored_path(cache_dir: str | Path, k: int, seed: int = SEED) -> Path:
    """Where `ensure_intention_points` keeps a cache's points: beside it, e.g. train.intention_points_k64_seed0.npz."""
    cache = Path(cache_dir)
    return cache.with_name(f"{cache.name}.intention_points_k{k}_seed{seed}.npz")


def cache_fingerprint(cache_dir: str | Path) -> str:
    """SHA-256 of the cache's manifest (its config, source, counts and shards): a rebuilt cache differs."""
    from unitraj_awta.data.cache import MANIFEST

    return hashlib.sha256((Path(cache_dir) / MANIFEST).read_bytes()).hexdigest()


def _stored(path: Path, meta: dict) -> dict[str, np.ndarray] | None:
    """The points at `path` if it exists and was computed with `meta` (same cache, k, seed), else None."""
    from unitraj_awta.models.intention_points import load_intention_meta, load_intention_points

    if not path.is_file():
        return None
    found = load_intention_meta(path)
    if any(found.get(key) != value for key, value in meta.items()):
        return None
    return load_intention_points(path)


def ensure_intention_points(cache_dir: str | Path, k: int = 64, seed: int = SEED, n_init: int = 10,
                            wait_s: float | None = None) -> tuple[Path, dict[str, np.ndarray]]:
    """The k-means intention points of a cache, computed once and stored beside it.

    Args:
        cache_dir: a complete training cache.
        k: clusters per object type; types with fewer than k samples are left out (the model uses the
            VEHICLE points for them); fewer than k VEHICLE samples is an error.
        seed, n_init: KMeans random_state and restarts.
        wait_s: do not compute; wait up to this many seconds for another process (the local rank 0 of a
            multi-process launch) to store them.
    Returns:
        (the stored file, {type name: [k, 2] float32}). A stored file is reused when it was computed
        from this very cache (its manifest's SHA-256), with this k and seed; otherwise it is recomputed.
    Raises:
        ValueError naming the cache and the per-type sample counts when there are too few samples.
    """
    from unitraj_awta.models.intention_points import (
        OBJECT_TYPE_NAMES,
        compute_intention_points,
        save_intention_points,
    )
    from unitraj_awta.scene import ObjectType

    path = stored_path(cache_dir, k, seed)
    if wait_s is not None:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            manifest_ready = (Path(cache_dir) / "manifest.json").is_file()
            points = _stored(path, {"cache_sha256": cache_fingerprint(cache_dir), "k": k, "seed": seed}) \
                if manifest_ready else None
            if points is not None:
                return path, points
            time.sleep(2.0)
        raise TimeoutError(f"waited {wait_s:.0f} s for {path} (written by local rank 0) in vain")

    import json

    manifest = json.loads((Path(cache_dir) / "manifest.json").read_text()) \
        if (Path(cache_dir) / "manifest.json").is_file() else {}
    if manifest.get("complete") is False:
        raise ValueError(f"cache {str(cache_dir)!r} is incomplete (manifest.json: complete=false); "
                         "finish building it before computing intention points from it")
    meta = {"cache_sha256": cache_fingerprint(cache_dir), "k": k, "seed": seed, "n_init": n_init}
    points = _stored(path, meta)
    if points is not None:
        log.info("intention points: reusing %s (k=%d, computed from %s)", path, k, cache_dir)
        return path, points
    ends, types = endpoints_from_cache(cache_dir)
    counts = {name: int((types == int(ObjectType[name])).sum()) for name in OBJECT_TYPE_NAMES}
    if counts["VEHICLE"] < k:
        raise ValueError(
            f"cache {str(cache_dir)!r}: {ends.shape[0]} samples with a valid final future step "
            f"({', '.join(f'{n} {c}' for n, c in counts.items())}); k-means with k={k} intention points needs "
            f"at least {k} VEHICLE samples. Use a larger training split, or give the points yourself: "
            f"model.intention_points=FILE (python -m data_prep intention-points)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        points = compute_intention_points(ends, types, k, seed=seed, n_init=n_init)
    for w in caught:
        log.warning("intention points: %s", w.message)
    save_intention_points(path, points, {**meta, "samples": counts})
    log.info("intention points: k-means (k=%d, seed %d) of %d endpoints of %s -> %s (%s)", k, seed,
             ends.shape[0], cache_dir, path, ", ".join(points))
    return path, points


def main(argv: list[str] | None = None) -> int:
    from unitraj_awta.models.intention_points import compute_intention_points, save_intention_points

    p = argparse.ArgumentParser(prog="python -m data_prep intention-points", description=__doc__)
    p.add_argument("--cache", required=True, help="cache directory (a training split)")
    p.add_argument("--k", type=int, default=64, help="clusters per object type (64 for MTR)")
    p.add_argument("--output", required=True, help="npz file to write")
    p.add_argument("--seed", type=int, default=0, help="KMeans random_state")
    p.add_argument("--n-init", type=int, default=10, help="KMeans restarts")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)

    try:
        ends, types = endpoints_from_cache(args.cache)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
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
