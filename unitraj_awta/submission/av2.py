"""Argoverse 2 motion-forecasting submissions through av2's own `ChallengeSubmission` (parquet).

AV2 scores *worlds*: one probability vector per scenario shared by its tracks, and six 60-step world-frame
trajectories per track. With one predicted track per scenario (the focal track of the single-agent
challenge) its own probabilities are used. With several, each track's modes are sorted by probability,
world k is the k-th most likely mode of every track, and its probability is the mean of the tracks'
k-th probabilities (an independent-agents model has no joint ranking; this is the usual marginal choice).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from av2.datasets.motion_forecasting.constants import AV2_SCENARIO_PRED_TIMESTEPS
from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

from unitraj_awta.submission.common import normalized, sort_modes

NUM_MODES = 6


def build_av2_submission(scenario_ids: Sequence[str] | np.ndarray, track_ids: Sequence[str] | np.ndarray,
                         trajs_world: np.ndarray, probs: np.ndarray,
                         focal_track_ids: Mapping[str, str] | None = None) -> ChallengeSubmission:
    """A validated `ChallengeSubmission`.

    Args:
        scenario_ids, track_ids: [N] per predicted track.
        trajs_world: [N, 6, 60, 2] world-frame positions (`unitraj_awta.data.samples.to_world`).
        probs: [N, 6] mode probabilities (renormalised to sum to 1).
        focal_track_ids: scenario -> focal track; when given only those tracks are submitted (single-agent
            challenge) and a scenario without its focal track is an error.
    """
    trajs_world = np.asarray(trajs_world, np.float64)
    N, K, T = trajs_world.shape[:3]
    if K != NUM_MODES:
        raise ValueError(f"AV2 takes {NUM_MODES} modes per track, got {K} (model.select_modes(k=6))")
    if T != AV2_SCENARIO_PRED_TIMESTEPS:
        raise ValueError(f"AV2 needs {AV2_SCENARIO_PRED_TIMESTEPS} future steps (6 s at 10 Hz), got {T}")
    trajs, p = sort_modes(trajs_world, normalized(probs))
    rows: dict[str, list[int]] = defaultdict(list)
    for i, (sid, tid) in enumerate(zip(scenario_ids, track_ids)):
        if focal_track_ids is None or focal_track_ids.get(str(sid)) == str(tid):
            rows[str(sid)].append(i)
    if focal_track_ids is not None:
        lacking = sorted(set(map(str, scenario_ids)) - set(rows))
        if lacking:
            raise ValueError(f"{len(lacking)} scenarios have no prediction for their focal track, e.g. {lacking[:3]}")
    predictions = {}
    for sid, idx in rows.items():
        tracks = [str(track_ids[i]) for i in idx]
        if len(set(tracks)) != len(tracks):
            raise ValueError(f"scenario {sid}: track predicted twice")
        world_probs = p[idx].mean(0)
        predictions[sid] = (world_probs / world_probs.sum(), {t: trajs[i] for t, i in zip(tracks, idx)})
    return ChallengeSubmission(predictions)


def write_av2_submission(preds: Mapping[str, np.ndarray], out: str | Path,
                         focal_track_ids: Mapping[str, str] | None = None) -> Path:
    """`preds` as `load_predictions` returns them -> parquet at `out` (read back by `from_parquet`)."""
    sub = build_av2_submission(preds["scenario_id"], preds["track_id"], preds["trajs_world"], preds["probs"],
                               focal_track_ids)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sub.to_parquet(out)
    return out


def focal_tracks_from_raw(raw_dir: str | Path) -> dict[str, str]:
    """scenario_id -> focal_track_id from AV2's ``*/scenario_*.parquet`` (two columns read per file)."""
    import pyarrow.parquet as pq

    out = {}
    for path in sorted(Path(raw_dir).glob("*/scenario_*.parquet")):
        table = pq.read_table(path, columns=["scenario_id", "focal_track_id"]).slice(0, 1).to_pylist()
        if table:
            out[str(table[0]["scenario_id"])] = str(table[0]["focal_track_id"])
    return out
