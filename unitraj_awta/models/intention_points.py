"""MTR's intention points: k-means centres of future endpoints, one set per object type.

File format: an `.npz` (no pickle) holding one float32 [k, 2] array per object type name
(VEHICLE, PEDESTRIAN, CYCLIST), endpoints in the predicted agent's frame (metres), and optionally a
"__meta__" JSON string (what the points were computed from).
This module knows no dataset: `data_prep.intention_points` reads a cache and calls it.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from unitraj_awta.atomic_io import write_npz_atomic
from unitraj_awta.scene import ObjectType

OBJECT_TYPE_NAMES = ("VEHICLE", "PEDESTRIAN", "CYCLIST")

# docs/method.md §2: KMeans(6, random_state=42, n_init="auto") over MTR's 64 VEHICLE points (sklearn 1.9.1),
# frozen because the clustering is version-dependent.
FROZEN_SIX_VEHICLE = np.array([[139.33, 0.24], [33.74, -17.87], [39.37, 28.96], [10.73, 10.22],
                               [81.27, 1.06], [194.08, 1.16]], dtype=np.float32)

HOW_TO_MAKE = ("train.py computes them from the training cache when model.intention_points is null; or "
               "create a file with `python -m data_prep intention-points --cache DIR --k 64 --output FILE` "
               "(k-means on the training cache's future endpoints) and set model.intention_points=FILE")
META_KEY = "__meta__"


def _cluster_means(points: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """[k, 2] mean of the points in each cluster (exact means, not the last k-means update)."""
    return np.stack([points[labels == j].mean(0) for j in range(k)]).astype(np.float32)


def compute_intention_points(endpoints: np.ndarray, object_types: np.ndarray, k: int, seed: int = 0,
                             n_init: int = 10) -> dict[str, np.ndarray]:
    """k-means centres of the endpoints of each object type.

    Args:
        endpoints: [S, 2] final valid future position of each sample's predicted agent.
        object_types: [S] `ObjectType` values.
        k: clusters per type; types with fewer than k samples are left out (with a warning).
        seed: KMeans random_state (deterministic result for a given sklearn version).
    Returns:
        {type name: [k, 2] float32}.
    """
    from sklearn.cluster import KMeans

    endpoints = np.asarray(endpoints, dtype=np.float64).reshape(-1, 2)
    object_types = np.asarray(object_types).reshape(-1)
    if endpoints.shape[0] != object_types.shape[0]:
        raise ValueError(f"{endpoints.shape[0]} endpoints but {object_types.shape[0]} object types")
    out = {}
    for name in OBJECT_TYPE_NAMES:
        pts = endpoints[object_types == int(ObjectType[name])]
        if pts.shape[0] < k:
            if pts.shape[0]:
                warnings.warn(f"{name}: only {pts.shape[0]} samples for k={k} clusters; type left out",
                              stacklevel=2)
            continue
        km = KMeans(n_clusters=k, random_state=seed, n_init=n_init).fit(pts)
        out[name] = _cluster_means(pts, km.labels_, k)
    if not out:
        raise ValueError(f"no object type has at least k={k} samples")
    return out


def derive_six(points64: np.ndarray) -> np.ndarray:
    """The 6 query centres of MTR_wo_anchor: KMeans(6, random_state=42, n_init="auto") means of the 64."""
    from sklearn.cluster import KMeans

    pts = np.asarray(points64, dtype=np.float64).reshape(-1, 2)
    km = KMeans(n_clusters=6, random_state=42, n_init="auto").fit(pts)
    return _cluster_means(pts, km.labels_, 6)


def save_intention_points(path: str | os.PathLike, points: dict[str, np.ndarray], meta: dict | None = None) -> None:
    """Write {type name: [k, 2]} (and `meta`, JSON-able) as an npz at exactly `path`, atomically
    (`write_npz_atomic`)."""
    path = Path(path)
    arrays: dict[str, Any] = {name: np.asarray(p, dtype=np.float32) for name, p in points.items()}
    if meta is not None:
        arrays[META_KEY] = np.array(json.dumps(meta, sort_keys=True))  # a unicode array: no pickle
    write_npz_atomic(path, **arrays)


def _check_file(path: str | os.PathLike) -> None:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"intention points file {str(path)!r} does not exist: {HOW_TO_MAKE}")


def load_intention_points(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read the points of an npz written by `save_intention_points` (never unpickles)."""
    _check_file(path)
    with np.load(path, allow_pickle=False) as f:
        return {name: np.asarray(f[name], dtype=np.float32).reshape(-1, 2) for name in f.files if name != META_KEY}


def load_intention_meta(path: str | os.PathLike) -> dict:
    """The metadata saved with the points ({} if none)."""
    _check_file(path)
    with np.load(path, allow_pickle=False) as f:
        return json.loads(str(f[META_KEY])) if META_KEY in f.files else {}


def resolve_intention_points(spec: str | os.PathLike | Mapping | Sequence | np.ndarray | None,
                             num_queries: int) -> dict[str, np.ndarray]:
    """The config value `intention_points` -> {type name: [num_queries, 2]}.

    Args:
        spec: a path to an npz; or inline points [[x, y], ...] (used for every type); or inline points
            per type {VEHICLE: [[x, y], ...], ...} (what train.py passes); or None (error).
        num_queries: queries of the model. A file with more points per type than that is reduced with
            `derive_six` when num_queries == 6; any other mismatch is an error.
    Returns:
        at least VEHICLE; types the file lacks are absent (callers fall back to VEHICLE).
    """
    if spec is None:
        raise ValueError(f"model.intention_points is not set: this model needs {num_queries} intention "
                         f"points per object type; {HOW_TO_MAKE}")
    if isinstance(spec, (str, os.PathLike)):
        sets = load_intention_points(spec)
        where = f"file {str(spec)!r}"
    elif isinstance(spec, Mapping):
        sets = {str(name): np.asarray([[float(v) for v in p] for p in pts], dtype=np.float32).reshape(-1, 2)
                for name, pts in spec.items()}
        where = "inline model.intention_points"
    else:
        sets = {"VEHICLE": np.asarray([[float(v) for v in p] for p in spec], dtype=np.float32)}
        where = "inline model.intention_points"
    if "VEHICLE" not in sets:
        raise ValueError(f"{where} has no VEHICLE points (types: {sorted(sets)})")
    out = {}
    for name, pts in sets.items():
        if name not in OBJECT_TYPE_NAMES:
            continue
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"{where}: {name} points must be [k, 2], got {pts.shape}")
        if pts.shape[0] == num_queries:
            out[name] = pts
        elif num_queries == 6 and pts.shape[0] > 6:
            out[name] = derive_six(pts)
        else:
            raise ValueError(f"{where}: {name} has {pts.shape[0]} points but the model has {num_queries} "
                             f"queries; {HOW_TO_MAKE} with --k {num_queries}")
    return out


def intention_table(points: dict[str, np.ndarray]) -> torch.Tensor:
    """[len(ObjectType), K, 2] float32 lookup indexed by `ObjectType`; UNSET / OTHER (and missing
    types) use the VEHICLE points."""
    vehicle = points["VEHICLE"]
    rows = [points.get(t.name, vehicle) for t in ObjectType]
    return torch.from_numpy(np.stack(rows).astype(np.float32))
