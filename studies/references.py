"""Reference forecasts of a synthetic validation cache: what any model of the study is measured against.

    python -m studies.references --cache data/study/<split>/val

- **oracle**: the generator enumerates each sample's possible futures (every branch x speed profile,
  `data_prep.synthetic.scene_futures`, regenerated from the scene's seed and index); the 6 of them
  nearest to the ground truth (by FDE) are the 6 hypotheses. The best a 6-mode forecast can do
  without predicting the draw's noise (acceleration spread, position noise).
- **best single**: the one possible future that minimises the expected FDE under the generator's own
  probabilities (``argmin_i sum_j p_j ||end_i - end_j||``); the best one hypothesis that does not look
  at the ground truth.
- **constant velocity**: the current velocity held for the whole horizon (one hypothesis).

Every row is scored by the project's own metrics (`forecasting_metrics`) on the cache's targets.
`attainable_gain` gives a model's fraction of the gain the oracle makes over constant velocity.
"""

from __future__ import annotations

import argparse
import re
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from data_prep.synthetic import DT, Futures, scene_futures
from unitraj_awta.atomic_io import write_json_atomic
from unitraj_awta.data.cache import CacheReader
from unitraj_awta.geometry import last_valid_index, to_agent_frame
from unitraj_awta.metrics import forecasting_metrics

NUM_MODES = 6
_SCENARIO = re.compile(r"^synthetic-(-?\d+)-(\d+)$")

#: reference rows of the study tables, in their order
REFERENCES = ("oracle", "best_single", "constant_velocity")


@lru_cache(maxsize=4096)
def _futures(scenario_id: str) -> dict[str, Futures]:
    m = _SCENARIO.match(scenario_id)
    if m is None:
        raise ValueError(f"scenario {scenario_id!r} is not a synthetic scene (synthetic-<seed>-<index>)")
    return scene_futures(int(m.group(1)), int(m.group(2)))


def sample_futures(scenario_id: str, track_id: str, origin: np.ndarray, future_len: int) -> tuple[np.ndarray, np.ndarray]:
    """The possible futures of one cached sample in its agent frame: ([J, T, 2], probabilities [J])."""
    try:
        fut = _futures(scenario_id)[track_id]
    except KeyError:
        raise ValueError(f"{scenario_id}: track {track_id!r} is not one of the generated movers") from None
    if fut.xy.shape[1] < future_len:
        raise ValueError(f"{scenario_id}: {fut.xy.shape[1]} generated future frames < future_len {future_len}")
    return to_agent_frame(fut.xy[:, :future_len], origin).astype(np.float32), fut.prob


def reference_forecasts(cache: str | Path, num_modes: int = NUM_MODES) -> dict[str, dict[str, np.ndarray]]:
    """Per-sample metrics of the reference forecasts on every sample of `cache`.

    Returns:
        ``{name: {"minADE", "minFDE", "miss", "brier_minFDE", ...: [S] float64}}`` for `REFERENCES`,
        plus ``"sample": {"index": [S]}`` (the cache order).
    """
    reader = CacheReader(cache)
    S = len(reader)
    T = reader.config.future_len
    gt = np.zeros((S, T, 2), np.float32)
    valid = np.zeros((S, T), bool)
    oracle = np.zeros((S, num_modes, T, 2), np.float32)
    oracle_p = np.zeros((S, num_modes), np.float32)
    single = np.zeros((S, 1, T, 2), np.float32)
    cv = np.zeros((S, 1, T, 2), np.float32)
    t = (np.arange(1, T + 1) * DT)[:, None]
    for i in range(S):
        s = reader[i]
        gt[i], valid[i] = s.target[:, 0:2], s.target_mask
        alts, prob = sample_futures(s.scenario_id, s.track_id, s.origin, T)
        last = int(last_valid_index(valid[i]))
        fde = np.linalg.norm(alts[:, last] - gt[i, last], axis=-1)
        best = np.argsort(fde, kind="stable")[:num_modes]
        best = np.resize(best, num_modes)  # a sample with fewer futures than modes repeats them
        oracle[i], oracle_p[i] = alts[best], prob[best] / prob[best].sum()
        ends = alts[:, -1]
        expected = (np.linalg.norm(ends[:, None] - ends[None], axis=-1) * prob[None]).sum(-1)
        single[i, 0] = alts[int(np.argmin(expected))]
        cv[i, 0] = s.agent_states[0, -1, 7:9] * t  # current velocity (agent frame), held
    gt_t, valid_t = torch.from_numpy(gt), torch.from_numpy(valid)
    one = torch.ones(S, 1)
    out = {
        "oracle": forecasting_metrics(torch.from_numpy(oracle), torch.from_numpy(oracle_p), gt_t, valid_t),
        "best_single": forecasting_metrics(torch.from_numpy(single), one, gt_t, valid_t),
        "constant_velocity": forecasting_metrics(torch.from_numpy(cv), one, gt_t, valid_t),
    }
    res = {name: {k: v.numpy() for k, v in m.items()} for name, m in out.items()}
    res["sample"] = {"index": np.arange(S)}
    return res


SUMMARY_KEYS = ("minADE6", "minFDE6", "MR", "brier_minFDE6", "FDE_missed")


def missed_fde(min_fde: np.ndarray, miss: np.ndarray) -> float:
    """Mean minFDE of the missed samples (nan if none): a mean minFDE can rise while the miss rate falls when
    each miss is a lost branch, far off, rather than a hypothesis a few metres along the right one."""
    missed = np.asarray(miss) > 0
    return float(np.asarray(min_fde)[missed].mean()) if missed.any() else float("nan")


def summary(refs: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, float]]:
    """``{name: {SUMMARY_KEYS}}``: means over the samples, and the mean minFDE of the missed ones."""
    keys = {"minADE": "minADE6", "minFDE": "minFDE6", "miss": "MR", "brier_minFDE": "brier_minFDE6"}
    return {name: {**{new: float(np.nanmean(refs[name][old])) for old, new in keys.items()},
                   "FDE_missed": missed_fde(refs[name]["minFDE"], refs[name]["miss"])} for name in REFERENCES}


def attainable_gain(model: float, cv: float, oracle: float) -> float:
    """``(cv - model) / (cv - oracle)``: 0 = no better than constant velocity, 1 = the oracle."""
    if not cv > oracle:
        raise ValueError(f"constant velocity ({cv}) must be worse than the oracle ({oracle})")
    return (cv - model) / (cv - oracle)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", required=True, help="a synthetic sample cache (e.g. the validation split)")
    ap.add_argument("--json", default=None, help="also write the summary here")
    args = ap.parse_args(argv)
    rows = summary(reference_forecasts(args.cache))
    for name, row in rows.items():
        print(f"{name:18s} " + "  ".join(f"{k} {v:.3f}" for k, v in row.items()))
    if args.json:
        write_json_atomic(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
