"""Forecasting metrics (docs/method.md §4): per-sample values and their DDP-correct epoch aggregation.

`forecasting_metrics` gives per-sample tensors; `ForecastingMetrics` (a torchmetrics `Metric`) keeps sums
and counts per group, reduced with ``sum`` across processes, so the epoch value is the mean over all
samples however they were split (never a mean of per-process means); `ForecastEvaluator` bundles the
overall value with the breakdowns by object type, trajectory type and Kalman difficulty.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchmetrics import Metric

from unitraj_awta.data.labels import KALMAN_BUCKETS, TrajectoryType
from unitraj_awta.geometry import last_valid_index
from unitraj_awta.scene import ObjectType

Tensor = torch.Tensor

#: per-sample keys of `forecasting_metrics`, in the order the aggregation stores them
SAMPLE_KEYS = ("minADE", "minFDE", "miss", "brier_minFDE", "wADE", "wFDE")


def forecasting_metrics(pred_trajs: Tensor, pred_probs: Tensor, gt_trajs: Tensor, gt_valid: Tensor,
                        miss_threshold: float = 2.0) -> dict[str, Tensor]:
    """Per-sample minADE / minFDE / miss / Brier-minFDE (and probability-weighted wADE / wFDE).

    Definitions (docs/method.md §4, as `av2.datasets.motion_forecasting.eval.metrics` on the valid steps):
    ADE_k is the mean L2 error over the valid steps, FDE_k the L2 error at the last valid step;
    minADE / minFDE are the minima over k; miss = minFDE > `miss_threshold` (strict); Brier-minFDE =
    minFDE + (1 - p_j)^2 with j = argmin_k FDE_k (first index on ties); wADE = sum_k p_k ADE_k, wFDE likewise.
    Computed in float64. A sample without a valid step gets NaN everywhere.

    Args:
        pred_trajs: [B, K, T, 2] predicted positions.
        pred_probs: [B, K] mode probabilities.
        gt_trajs: [B, T, 2] ground-truth positions.
        gt_valid: [B, T] bool.
        miss_threshold: metres.

    Returns:
        dict of [B] float64 tensors with keys `SAMPLE_KEYS`, plus ``winner``: the index j of the mode of
        least FDE (as a float, NaN without a valid step), for `WinnerHistogram`.
    """
    if pred_trajs.dim() != 4 or pred_trajs.shape[-1] != 2:
        raise ValueError(f"pred_trajs must be [B, K, T, 2], got {tuple(pred_trajs.shape)}")
    B, K, T, _ = pred_trajs.shape
    if pred_probs.shape != (B, K) or gt_trajs.shape != (B, T, 2) or gt_valid.shape != (B, T):
        raise ValueError(f"shapes disagree: pred_trajs {tuple(pred_trajs.shape)}, pred_probs "
                         f"{tuple(pred_probs.shape)}, gt_trajs {tuple(gt_trajs.shape)}, gt_valid {tuple(gt_valid.shape)}")
    pred, gt = pred_trajs.double(), gt_trajs.double()
    probs, valid = pred_probs.double(), gt_valid.bool()
    err = torch.linalg.vector_norm(pred - gt[:, None], dim=-1)  # [B, K, T]
    n_valid = valid.sum(-1)  # [B]
    err_valid = torch.where(valid[:, None], err, err.new_zeros(()))
    ade = err_valid.sum(-1) / n_valid[:, None]  # [B, K]; 0/0 = NaN without a valid step
    last = last_valid_index(valid)
    fde = err.gather(2, last[:, None, None].expand(B, K, 1)).squeeze(2)  # [B, K]
    min_ade = ade.min(dim=-1).values
    min_fde, best = fde.min(dim=-1)  # torch returns the first index of the minimum
    p_best = probs.gather(1, best[:, None]).squeeze(1)
    out = {
        "minADE": min_ade,
        "minFDE": min_fde,
        "miss": (min_fde > miss_threshold).double(),
        "brier_minFDE": min_fde + (1.0 - p_best) ** 2,
        "wADE": (probs * ade).sum(-1),
        "wFDE": (probs * fde).sum(-1),
        "winner": best.double(),
    }
    has_gt = n_valid > 0
    nan = torch.full((), float("nan"), dtype=torch.float64, device=pred.device)
    return {k: torch.where(has_gt, v, nan) for k, v in out.items()}


def metric_names(num_modes: int = 6) -> dict[str, str]:
    """Per-sample key -> reported name (docs/method.md §4.3: minADE6, minFDE6, miss_rate, brier_minFDE6, ...)."""
    k = num_modes
    return {"minADE": f"minADE{k}", "minFDE": f"minFDE{k}", "miss": "miss_rate",
            "brier_minFDE": f"brier_minFDE{k}", "wADE": f"wADE{k}", "wFDE": f"wFDE{k}"}


class ForecastingMetrics(Metric):
    """Epoch means of the `forecasting_metrics` values, overall or per group.

    States are per-group sums and counts with ``dist_reduce_fx="sum"``: the result is exactly the mean
    over every sample seen by every process. Samples without ground truth (NaN) or with ``keep=False``
    (e.g. the padding a DistributedSampler repeats) are not counted.

    Args:
        group_names: names of the groups (indices 0..G-1 in `update`); None = one overall group.
        num_modes: K used in the reported names (``minADE6`` ...).
    """

    full_state_update = False
    higher_is_better = False
    sums: Tensor  # [G, M] per-group sums of the SAMPLE_KEYS values (a metric state)
    counts: Tensor  # [G] samples counted per group (a metric state)

    def __init__(self, group_names: Sequence[str] | None = None, num_modes: int = 6, **kwargs) -> None:
        super().__init__(**kwargs)
        self.group_names = list(group_names) if group_names is not None else None
        self.names = metric_names(num_modes)
        G = len(self.group_names) if self.group_names is not None else 1
        self.add_state("sums", default=torch.zeros(G, len(SAMPLE_KEYS), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("counts", default=torch.zeros(G, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, values: dict[str, Tensor], groups: Tensor | None = None, keep: Tensor | None = None) -> None:
        """values: dict of [B] tensors (`forecasting_metrics`); groups: [B] long in [0, G); keep: [B] bool."""
        stacked = torch.stack([values[k].double() for k in SAMPLE_KEYS], dim=-1)  # [B, M]
        use = torch.isfinite(stacked).all(-1)
        if keep is not None:
            use = use & keep.bool()
        if groups is None:
            groups = torch.zeros(stacked.shape[0], dtype=torch.long, device=stacked.device)
        groups = groups.long().clamp(0, self.sums.shape[0] - 1)
        stacked = torch.where(use[:, None], stacked, stacked.new_zeros(()))
        self.sums.index_add_(0, groups, stacked)
        self.counts.index_add_(0, groups, use.double())

    def compute(self) -> dict[str, float]:
        """Flat dict: ``{name: mean}`` overall, or ``{"<group>/<name>": mean, "<group>/count": n}`` for the
        groups that saw samples. An overall metric with no sample gives NaN values and count 0."""
        means = self.sums / self.counts.clamp_min(1)[:, None]
        out: dict[str, float] = {}
        if self.group_names is None:
            n = float(self.counts[0])
            for j, key in enumerate(SAMPLE_KEYS):
                out[self.names[key]] = float(means[0, j]) if n > 0 else float("nan")
            out["count"] = n
            return out
        for g, group in enumerate(self.group_names):
            n = float(self.counts[g])
            if n == 0:
                continue
            for j, key in enumerate(SAMPLE_KEYS):
                out[f"{group}/{self.names[key]}"] = float(means[g, j])
            out[f"{group}/count"] = n
        return out


def effective_hypotheses(counts: Tensor) -> float:
    """exp(entropy) of a winner histogram [K]: K when every hypothesis is the closest equally often, 1 when
    one hypothesis is closest for every sample (the others are dead or duplicates); NaN with no sample."""
    total = counts.sum()
    if total <= 0:
        return float("nan")
    p = counts[counts > 0].double() / total
    return float(torch.exp(-(p * p.log()).sum()))


class WinnerHistogram(Metric):
    """How often each of the K hypotheses a model outputs is the closest to the ground truth (the argmin of
    FDE, as minFDE), summed over processes. ``eff_hyp`` (`effective_hypotheses`) follows mode collapse
    epoch by epoch. The index is the model's own mode order: for models that output their K modes as
    they are (`select_top` with K = k), a hypothesis' identity; after NMS or a top-k, a rank."""

    full_state_update = False
    higher_is_better = True
    counts: Tensor  # [K] (a metric state)

    def __init__(self, num_modes: int = 6, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("counts", default=torch.zeros(num_modes, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, winner: Tensor, keep: Tensor | None = None) -> None:
        """winner: [B] float mode indices (`forecasting_metrics`'s ``winner``, NaN = no ground truth)."""
        use = torch.isfinite(winner)
        if keep is not None:
            use = use & keep.bool()
        idx = winner[use].long()
        if idx.numel() and int(idx.max()) >= self.counts.numel():
            raise ValueError(f"winner index {int(idx.max())} but the histogram has {self.counts.numel()} modes")
        self.counts.index_add_(0, idx, torch.ones_like(idx, dtype=self.counts.dtype))

    def compute(self) -> dict[str, float]:
        return {"eff_hyp": effective_hypotheses(self.counts)}


def kalman_bucket_index(difficulty: Tensor) -> Tensor:
    """[B] Kalman errors (m) -> [B] long bucket index into `labels.KALMAN_BUCKETS` (easy/medium/hard)."""
    edges = torch.tensor([hi for _, _, hi in KALMAN_BUCKETS[:-1]], dtype=difficulty.dtype, device=difficulty.device)
    return torch.bucketize(difficulty, edges, right=True)  # lo <= x < hi, as `labels.kalman_bucket`


class ForecastEvaluator(nn.Module):
    """Overall metrics and, optionally, breakdowns by object type, trajectory type and Kalman difficulty.

    Reported keys: ``minADE6`` ..., ``count`` and ``eff_hyp`` (`WinnerHistogram`) overall; with breakdowns also
    ``object_type/VEHICLE/minFDE6``, ``trajectory_type/LEFT_TURN/miss_rate``, ``kalman/hard/count`` ...
    """

    overall: ForecastingMetrics
    by_object: ForecastingMetrics  # the three breakdowns exist with breakdowns=True only
    by_trajectory: ForecastingMetrics
    by_kalman: ForecastingMetrics

    def __init__(self, num_modes: int = 6, miss_threshold: float = 2.0, breakdowns: bool = False) -> None:
        super().__init__()
        self.num_modes, self.miss_threshold, self.breakdowns = num_modes, float(miss_threshold), breakdowns
        self.overall = ForecastingMetrics(num_modes=num_modes)
        self.winners = WinnerHistogram(num_modes)
        if breakdowns:
            self.by_object = ForecastingMetrics([t.name for t in ObjectType], num_modes=num_modes)
            self.by_trajectory = ForecastingMetrics([t.name for t in TrajectoryType], num_modes=num_modes)
            self.by_kalman = ForecastingMetrics([name for name, _, _ in KALMAN_BUCKETS], num_modes=num_modes)

    def update(self, pred_trajs: Tensor, pred_probs: Tensor, batch, keep: Tensor | None = None) -> dict[str, Tensor]:
        """Add a batch: pred_trajs [B, K, T, 2], pred_probs [B, K], `batch` a `Batch`; returns the per-sample values."""
        values = forecasting_metrics(pred_trajs, pred_probs, batch.target[..., 0:2], batch.target_mask,
                                     self.miss_threshold)
        self.overall.update(values, keep=keep)
        self.winners.update(values["winner"], keep)
        if self.breakdowns:
            self.by_object.update(values, batch.object_type, keep)
            self.by_trajectory.update(values, batch.trajectory_type, keep)
            self.by_kalman.update(values, kalman_bucket_index(batch.kalman_difficulty.double()), keep)
        return values

    def compute(self) -> dict[str, float]:
        out = {**self.overall.compute(), **self.winners.compute()}
        if self.breakdowns:
            for prefix, metric in (("object_type", self.by_object), ("trajectory_type", self.by_trajectory),
                                   ("kalman", self.by_kalman)):
                out.update({f"{prefix}/{k}": v for k, v in metric.compute().items()})
        return out

    def reset(self) -> None:
        for m in self.children():
            if isinstance(m, Metric):  # every child is one
                m.reset()
