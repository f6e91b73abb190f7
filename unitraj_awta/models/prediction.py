"""`Prediction`: what every model returns. A loss or metric needs nothing else from a model."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

Tensor = torch.Tensor


@dataclass
class Prediction:
    """Model output for a batch.

    Attributes:
        trajs: [B, K, T, C] with C = 5 (mu_x, mu_y, log_sigma_x, log_sigma_y, rho) or 7 (MTR adds vx, vy),
            in the predicted agent's frame. The final (last decoder layer) prediction.
        logits: [B, K] unnormalised mode scores.
        layer_trajs: optional list over decoder layers of [B, K, T, C] (MTR: 6 layers, the last is `trajs`).
        layer_logits: optional list over decoder layers of [B, K].
        dense_future: optional [B, N, T, C] single-mode future of every agent (MTR's dense head).
        anchors: optional [K, 2] or [B, K, 2] intention-point endpoints of the K queries; used by the
            anchor-based assignment of vanilla MTR (WTA + NMS baseline).
        probs: optional [B, K] probabilities that override softmax(logits) (NMS output: kept scores).
    """

    trajs: Tensor
    logits: Tensor
    layer_trajs: list[Tensor] | None = None
    layer_logits: list[Tensor] | None = None
    dense_future: Tensor | None = None
    anchors: Tensor | None = None
    probs: Tensor | None = None

    @property
    def num_modes(self) -> int:
        return int(self.trajs.shape[1])

    @property
    def positions(self) -> Tensor:
        """[B, K, T, 2] predicted means."""
        return self.trajs[..., 0:2]

    def probabilities(self) -> Tensor:
        """[B, K] mode probabilities: `probs` if set (NMS), else softmax over the logits."""
        if self.probs is not None:
            return self.probs
        return torch.softmax(self.logits.float(), dim=-1)

    @classmethod
    def from_queries(cls, queries: Tensor, traj_head: nn.Module, score_head: nn.Module, future_len: int
                     ) -> Prediction:
        """The prediction of K decoded mode queries [B, K, d]: trajs = traj_head(q) as [B, K, future_len, 5],
        logits = score_head(q) [B, K, 1] squeezed to [B, K]."""
        B, K = queries.shape[:2]
        return cls(trajs=traj_head(queries).view(B, K, future_len, 5), logits=score_head(queries).squeeze(-1))
