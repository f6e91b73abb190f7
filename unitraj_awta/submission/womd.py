"""Waymo Open Motion Dataset submissions: a `MotionChallengeSubmission` proto (motion_submission_pb2).

WOMD scores 8 s futures sampled at 2 Hz: from the 80 predicted 10 Hz steps the submission keeps steps
4, 9, ..., 79 (16 points). A model trained for another horizon cannot be submitted (clear error).
Up to 6 scored trajectories per object; object ids are WOMD's integer track ids.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from waymo_open_dataset.protos import motion_submission_pb2 as pb

WOMD_FUTURE_STEPS = 80  # 8 s at 10 Hz after the current frame
STRIDE = 5  # 10 Hz -> 2 Hz
MAX_MODES = 6


def subsample(trajs: np.ndarray) -> np.ndarray:
    """[..., 80, 2] -> [..., 16, 2]: steps 4, 9, ..., 79 (the 2 Hz points WOMD scores)."""
    if trajs.shape[-2] != WOMD_FUTURE_STEPS:
        raise ValueError(
            f"WOMD submissions need a model trained on WOMD's native 8 s horizon ({WOMD_FUTURE_STEPS} future "
            f"steps at 10 Hz, data.sample.future_len=80 with the official current frame); these predictions "
            f"have {trajs.shape[-2]} steps ({trajs.shape[-2] / 10:.1f} s)")
    return trajs[..., STRIDE - 1::STRIDE, :]


def build_womd_submission(scenario_ids: Sequence[str] | np.ndarray, track_ids: Sequence[str | int] | np.ndarray,
                          trajs_world: np.ndarray, probs: np.ndarray, *, account_name: str, method_name: str,
                          authors: Sequence[str] = (), affiliation: str = "", description: str = "",
                          method_link: str = "", num_model_parameters: str = "",
                          uses_public_model_pretraining: bool = False) -> pb.MotionChallengeSubmission:
    """The submission proto for world-frame predictions [N, K<=6, 80, 2] with scores [N, K]."""
    trajs_world = np.asarray(trajs_world, np.float64)
    if trajs_world.ndim != 4 or trajs_world.shape[-1] != 2:
        raise ValueError(f"trajs_world must be [N, K, T, 2], got {trajs_world.shape}")
    if trajs_world.shape[1] > MAX_MODES:
        raise ValueError(f"WOMD takes at most {MAX_MODES} trajectories per object, got {trajs_world.shape[1]}")
    points = subsample(trajs_world)
    probs = np.asarray(probs, np.float64)
    sub = pb.MotionChallengeSubmission(
        account_name=account_name, unique_method_name=method_name, authors=list(authors),
        affiliation=affiliation, description=description, method_link=method_link,
        submission_type=pb.MotionChallengeSubmission.SubmissionType.MOTION_PREDICTION,
        num_model_parameters=num_model_parameters, uses_public_model_pretraining=uses_public_model_pretraining)
    by_scenario: dict[str, list[int]] = defaultdict(list)
    for i, sid in enumerate(scenario_ids):
        by_scenario[str(sid)].append(i)
    for sid, idx in by_scenario.items():
        scenario = sub.scenario_predictions.add(scenario_id=sid)
        for i in idx:
            obj = scenario.single_predictions.predictions.add(object_id=int(track_ids[i]))
            for k in np.argsort(-probs[i], kind="stable"):
                obj.trajectories.add(
                    confidence=float(probs[i, k]),
                    trajectory=pb.Trajectory(center_x=points[i, k, :, 0].tolist(), center_y=points[i, k, :, 1].tolist()))
    return sub


def write_womd_submission(preds: Mapping[str, np.ndarray], out: str | Path, **meta) -> Path:
    """`preds` as `load_predictions` returns them -> serialized proto at `out` (``.binproto``); WOMD's server
    takes a ``tar.gz`` of such files: ``tar czf submission.tar.gz out.binproto``."""
    sub = build_womd_submission(preds["scenario_id"], preds["track_id"], preds["trajs_world"], preds["probs"], **meta)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(sub.SerializeToString())
    return out


def read_womd_submission(path: str | Path) -> pb.MotionChallengeSubmission:
    sub = pb.MotionChallengeSubmission()
    sub.ParseFromString(Path(path).read_bytes())
    return sub
