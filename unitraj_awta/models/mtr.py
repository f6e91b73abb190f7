"""MTR (Shi et al. 2022) in plain PyTorch: no `knn_cuda` / `attention_cuda`, runs on CPU.

Two settings (docs/method.md §2, §3):
- `model=mtr`: 6 queries from the k-means intention points (frozen centres), NMS off; inference returns
  the 6 modes with a softmax over their logits (MTR_wo_anchor, the aWTA setting);
- `model=mtr_nms`: 64 queries (one per intention point), NMS to 6 modes at 2.5 m at inference.

forward() always returns every query: `trajs` [B, K, T, 7] = mu_x, mu_y, log sigma_x, log sigma_y, rho
(raw: the loss clips), vx, vy; `logits` [B, K]; `layer_trajs` / `layer_logits` of all decoder layers
(the last is trajs / logits); `dense_future` [B, N, T, 7] for every agent; `anchors` [B, K, 2], the
intention points of each sample's queries (per its object type).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import cast

import torch
from torch import nn

from unitraj_awta.data.batch import Batch
from unitraj_awta.models.intention_points import intention_table, resolve_intention_points
from unitraj_awta.models.mtr_decoder import MTRDecoder
from unitraj_awta.models.mtr_encoder import MTREncoder
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.models.selection import select_nms, select_top

Tensor = torch.Tensor


class MTR(nn.Module):
    """MTR encoder + motion decoder.

    Args:
        agent_feat_dim, map_feat_dim, past_len, future_len: from the data config.
        intention_points: npz path, inline [[x, y], ...] points, inline {type: points}, or None (an
            error that says how to
            make them). See `intention_points.resolve_intention_points`.
        num_queries: queries = intention points per object type (6 for mtr, 64 for mtr_nms).
        d_encoder, encoder_layers, encoder_heads, encoder_knn: context encoder.
        agent_hidden, agent_layers, agent_pre_layers, map_hidden, map_layers, map_pre_layers: PointNets.
        d_decoder, d_map_decoder, decoder_layers, decoder_heads: motion decoder.
        num_base_polylines, num_waypoint_polylines, map_center_offset: dynamic map collection.
        dropout: on residual branches.
        nms: select_modes uses NMS (threshold nms_threshold, metres on endpoints) instead of top-k;
        renormalize: NMS scores divided by their sum (False: the raw probabilities, as the paper).
        traj_scale: metres (and m/s) per unit of the regression heads' output; 1 = the paper's MTR, ~10
            lets a short CPU run reach the scale of the futures (the tiny config).
        query_init: 'zeros' (MTR) or 'random' (learned initial query content; see `MTRDecoder`).
        polyline_norm: per-point norm of the PointNets, "batch" (MTR) or "layer".
        mlp_norm: norm of the decoder's MLPs, "batch" (MTR) or "layer" (see `MTRDecoder`).
        detach_query_center: stop the gradient through each layer's predicted endpoint into the next
            layer's query centre (False = MTR; see `MTRDecoder`).
    """

    intention_points: Tensor  # [len(ObjectType), K, 2] buffer

    def __init__(self, agent_feat_dim: int, map_feat_dim: int, past_len: int, future_len: int,
                 intention_points: str | os.PathLike | Mapping | Sequence | None = None, num_queries: int = 6,
                 d_encoder: int = 256, encoder_layers: int = 6, encoder_heads: int = 8, encoder_knn: int = 16,
                 agent_hidden: int = 256, agent_layers: int = 3, agent_pre_layers: int = 1,
                 map_hidden: int = 64, map_layers: int = 5, map_pre_layers: int = 3,
                 d_decoder: int = 512, d_map_decoder: int = 256, decoder_layers: int = 6, decoder_heads: int = 8,
                 num_base_polylines: int = 256, num_waypoint_polylines: int = 128,
                 map_center_offset: Sequence[float] = (30.0, 0.0), dropout: float = 0.1,
                 nms: bool = False, nms_threshold: float = 2.5, renormalize: bool = True,
                 traj_scale: float = 1.0, query_init: str = "zeros", polyline_norm: str = "batch",
                 mlp_norm: str = "batch", detach_query_center: bool = False):
        super().__init__()
        self.agent_feat_dim, self.past_len, self.future_len = agent_feat_dim, past_len, future_len
        self.nms, self.nms_threshold, self.renormalize = nms, nms_threshold, renormalize
        points = resolve_intention_points(intention_points, num_queries)
        # [len(ObjectType), K, 2]; a buffer so the (frozen) centres travel with checkpoints
        self.register_buffer("intention_points", intention_table(points))
        self.encoder = MTREncoder(agent_feat_dim, map_feat_dim, d_encoder, encoder_layers, encoder_heads,
                                  encoder_knn, agent_hidden, agent_layers, agent_pre_layers,
                                  map_hidden, map_layers, map_pre_layers, dropout, polyline_norm)
        self.decoder = MTRDecoder(d_encoder, future_len, d_decoder, d_map_decoder, decoder_layers,
                                  decoder_heads, dropout, num_base_polylines, num_waypoint_polylines,
                                  cast("tuple[float, float]", tuple(float(v) for v in map_center_offset)), traj_scale,
                                  int(self.intention_points.shape[1]), query_init, mlp_norm,
                                  detach_query_center)

    @property
    def num_queries(self) -> int:
        return int(self.intention_points.shape[1])

    def anchors(self, object_type: Tensor) -> Tensor:
        """object_type [B] `ObjectType` -> [B, K, 2] intention points of each sample's queries."""
        idx = object_type.long().clamp(0, self.intention_points.shape[0] - 1)
        return self.intention_points[idx]

    def forward(self, batch: Batch) -> Prediction:
        """Batch -> Prediction with all K queries (see the module docstring)."""
        B, N, Tp, Fa = batch.agent_feats.shape
        if Fa != self.agent_feat_dim or Tp != self.past_len:
            raise ValueError(f"agent_feats [.., {Tp}, {Fa}] but the model was built for past_len="
                             f"{self.past_len}, agent_feat_dim={self.agent_feat_dim}")
        enc = self.encoder(batch)
        anchors = self.anchors(batch.object_type).to(enc["agent_pos"].dtype)
        out = self.decoder(enc, anchors)
        return Prediction(trajs=out["layer_trajs"][-1], logits=out["layer_logits"][-1],
                          layer_trajs=out["layer_trajs"], layer_logits=out["layer_logits"],
                          dense_future=out["dense_future"], anchors=anchors)

    def select_modes(self, pred: Prediction, k: int = 6) -> Prediction:
        """k modes for metrics: NMS (mtr_nms) or the k best-scored (all of them when K == k)."""
        if self.nms:
            return select_nms(pred, k, self.nms_threshold, self.renormalize)
        return select_top(pred, k)
