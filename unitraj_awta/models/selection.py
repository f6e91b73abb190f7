"""From a model's full `Prediction` to the K = 6 modes that metrics and submissions use."""

from __future__ import annotations

import torch

from unitraj_awta.models.nms import batch_nms
from unitraj_awta.models.prediction import Prediction

Tensor = torch.Tensor


def _gather_modes(x: Tensor, idx: Tensor) -> Tensor:
    """x [B, K, ...] at idx [B, k] -> [B, k, ...]."""
    return x.gather(1, idx.view(*idx.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:]))


def _anchors_at(anchors: Tensor | None, idx: Tensor) -> Tensor | None:
    if anchors is None:
        return None
    if anchors.dim() == 2:
        anchors = anchors.unsqueeze(0).expand(idx.shape[0], -1, -1)
    return _gather_modes(anchors, idx)


def select_top(pred: Prediction, k: int = 6) -> Prediction:
    """The k modes with the highest logits (all of them, unchanged, when the model has k).

    `probs` = softmax over the kept logits. Per-layer outputs are dropped (they are for the loss).
    """
    if pred.num_modes < k:
        raise ValueError(f"prediction has {pred.num_modes} modes, {k} requested")
    if pred.num_modes == k:
        return Prediction(trajs=pred.trajs, logits=pred.logits, dense_future=pred.dense_future,
                          anchors=pred.anchors, probs=torch.softmax(pred.logits.float(), dim=-1))
    idx = pred.logits.topk(k, dim=-1).indices
    logits = pred.logits.gather(1, idx)
    return Prediction(trajs=_gather_modes(pred.trajs, idx), logits=logits, dense_future=pred.dense_future,
                      anchors=_anchors_at(pred.anchors, idx), probs=torch.softmax(logits.float(), dim=-1))


def select_nms(pred: Prediction, k: int = 6, threshold: float = 2.5, renormalize: bool = True) -> Prediction:
    """NMS on endpoints (docs/method.md §3) from all modes to k; `probs` = kept scores (renormalised or raw)."""
    probs = torch.softmax(pred.logits.float(), dim=-1)
    trajs, kept_probs, idx = batch_nms(pred.trajs, probs, num_keep=k, threshold=threshold,
                                       renormalize=renormalize)
    return Prediction(trajs=trajs, logits=pred.logits.gather(1, idx), dense_future=pred.dense_future,
                      anchors=_anchors_at(pred.anchors, idx), probs=kept_probs)
