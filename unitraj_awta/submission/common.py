"""Reading the predictions that ``evaluate.py save_predictions=true`` writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from unitraj_awta.geometry import to_world

REQUIRED = ("scenario_id", "track_id", "trajs_world", "probs")


def load_predictions(path: str | Path) -> dict[str, np.ndarray]:
    """The npz arrays (no pickle): scenario_id [N] str, track_id [N] str, trajs_world [N, K, T, 2] float64
    (world frame), probs [N, K], and more (agent-frame trajs, origin, labels, per-sample metrics)."""
    with np.load(Path(path), allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise ValueError(f"{path}: not a predictions file (missing {missing}); write one with "
                         "python evaluate.py ckpt_path=... save_predictions=true")
    return data


def agent_to_world(trajs: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """[N, K, T, 2] agent-frame positions and [N, 3] origins (world x, y, heading of each agent frame,
    `Batch.origin`) -> [N, K, T, 2] float64 world-frame positions."""
    origin = np.asarray(origin, np.float64)
    return to_world(np.asarray(trajs, np.float64), origin.T[:, :, None, None])


def sort_modes(trajs: np.ndarray, probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Modes of each row by decreasing probability (stable): trajs [N, K, T, 2], probs [N, K]."""
    order = np.argsort(-probs, axis=1, kind="stable")
    return np.take_along_axis(trajs, order[:, :, None, None], 1), np.take_along_axis(probs, order, 1)


def normalized(probs: np.ndarray) -> np.ndarray:
    """Rows scaled to sum to 1 (NMS scores need not); negative scores are an error."""
    probs = np.asarray(probs, np.float64)
    if (probs < 0).any() or not np.isfinite(probs).all():
        raise ValueError("mode probabilities must be finite and >= 0")
    total = probs.sum(-1, keepdims=True)
    if (total <= 0).any():
        raise ValueError("a row of mode probabilities sums to 0")
    return probs / total
