"""A plain MLP forecaster: the floor any scene encoder should beat on the synthetic benchmark.

Input: the predicted agent's history (every feature of every past frame, flattened) and the x, y of
every `point_stride`-th point of the first `num_polylines` map polylines (zero where padded),
standardised by running batch statistics (BatchNorm without affine parameters: at evaluation the
mean / std over all training batches). Three Linear layers (ReLU between) give K hypotheses of
T steps x 5 channels (mu_x, mu_y, log_sigma_x, log_sigma_y, rho) and K logits; positions are the
output x `position_scale` metres, so a unit-scale output spans the tens of metres a 6 s future covers.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from unitraj_awta.data.batch import Batch
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.models.selection import select_top

Tensor = torch.Tensor


class MLPReference(nn.Module):
    """Ego history + sparse map points -> K trajectories, one MLP.

    Args:
        agent_feat_dim, past_len, future_len: as the data config.
        num_modes: K hypotheses.
        hidden: width of the two hidden layers.
        num_polylines: map polylines read (the first ones; the cache orders them by distance ahead).
        num_points: points per polyline the cache holds (data.sample.max_points).
        point_stride: every how many points one is read.
        position_scale: metres per unit of the position outputs.
    """

    def __init__(self, agent_feat_dim: int, past_len: int, future_len: int, num_modes: int = 6,
                 hidden: int = 512, num_polylines: int = 64, num_points: int = 30, point_stride: int = 5,
                 position_scale: float = 10.0):
        super().__init__()
        if min(num_polylines, num_points, point_stride, hidden, num_modes) < 1:
            raise ValueError("num_polylines, num_points, point_stride, hidden and num_modes must be >= 1")
        self.agent_feat_dim, self.past_len, self.future_len = agent_feat_dim, past_len, future_len
        self.num_modes, self.num_polylines, self.num_points = num_modes, num_polylines, num_points
        self.point_stride, self.position_scale = point_stride, float(position_scale)
        in_dim = past_len * agent_feat_dim + num_polylines * len(range(0, num_points, point_stride)) * 2
        self.standardise = nn.BatchNorm1d(in_dim, affine=False, momentum=None)  # cumulative statistics
        self.net = nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, num_modes * (future_len * 5 + 1)))

    def inputs(self, batch: Batch) -> Tensor:
        """[B, in_dim]: flattened ego history, then the map points' x, y (polyline-major)."""
        feats = batch.agent_feats[:, 0]  # [B, Tp, Fa], zero where invalid
        B, Tp, Fa = feats.shape
        if Tp != self.past_len or Fa != self.agent_feat_dim:
            raise ValueError(f"agent_feats [.., {Tp}, {Fa}] but the model was built for past_len="
                             f"{self.past_len}, agent_feat_dim={self.agent_feat_dim}")
        mp = batch.map_feats[:, :self.num_polylines, :self.num_points, 0:2]
        mp = mp * batch.map_mask[:, :self.num_polylines, :self.num_points, None]
        M, P = mp.shape[1:3]  # a batch may hold fewer polylines / points than the model reads: pad
        mp = F.pad(mp, (0, 0, 0, self.num_points - P, 0, self.num_polylines - M))
        mp = mp[:, :, ::self.point_stride]
        return torch.cat([feats.reshape(B, -1), mp.reshape(B, -1)], dim=1).float()

    def forward(self, batch: Batch) -> Prediction:
        """Batch -> Prediction(trajs [B, K, T, 5], logits [B, K])."""
        out = self.net(self.standardise(self.inputs(batch)))
        B, K, T = out.shape[0], self.num_modes, self.future_len
        trajs = out[:, :K * T * 5].view(B, K, T, 5)
        scale = trajs.new_tensor([self.position_scale] * 2 + [1.0] * 3)
        return Prediction(trajs=trajs * scale, logits=out[:, K * T * 5:])

    def select_modes(self, pred: Prediction, k: int = 6) -> Prediction:
        return select_top(pred, k)
