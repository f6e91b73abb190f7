"""`Batch`: the collated tensors a model and a loss see. Nothing here knows a dataset.

Shapes: B samples, N agents (index 0 is the agent to predict), Tp past frames (incl. the current one),
M map polylines (segments), P points per polyline, T future frames. Everything is in the frame of the
predicted agent at the current time (origin at its position, x along its heading).
Padding (agents / polylines / points beyond what a sample has) is zero with mask False.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import torch

Tensor = torch.Tensor


@dataclass
class Batch:
    """Collated agent-centric samples.

    Attributes:
        agent_feats: [B, N, Tp, Fa] float, per-frame agent features (Fa = 18 + Tp; SPEC §8 layout).
        agent_mask: [B, N, Tp] bool, frame valid.
        agent_type: [B, N] long, `ObjectType` (0 for padding).
        map_feats: [B, M, P, Fm] float, per-point map features (Fm = 29; SPEC §8 layout).
        map_mask: [B, M, P] bool, point valid.
        target: [B, T, 4] float, future x, y, vx, vy of the predicted agent (zero where invalid).
        target_mask: [B, T] bool.
        target_final_idx: [B] long, last valid future step.
        agent_future: [B, N, T, 4] float, future x, y, vx, vy of every agent (MTR's dense-future loss).
        agent_future_mask: [B, N, T] bool.
        object_type: [B] long, type of the predicted agent.
        trajectory_type: [B] long, WOMD trajectory class (0 stationary .. 7 right-U-turn).
        kalman_difficulty: [B] float, constant-velocity Kalman error at the horizon (m).
        mode_label: [B] long, the generating branch for synthetic data, -1 when unknown.
        origin: [B, 3] float64, world x, y, heading of the agent frame (to map predictions back).
        sample_index: [B] long, index of each sample in its dataset.
        scenario_id, track_id: lists of B str.
    """

    agent_feats: Tensor
    agent_mask: Tensor
    agent_type: Tensor
    map_feats: Tensor
    map_mask: Tensor
    target: Tensor
    target_mask: Tensor
    target_final_idx: Tensor
    agent_future: Tensor
    agent_future_mask: Tensor
    object_type: Tensor
    trajectory_type: Tensor
    kalman_difficulty: Tensor
    mode_label: Tensor
    origin: Tensor
    sample_index: Tensor
    scenario_id: list[str] = field(default_factory=list)
    track_id: list[str] = field(default_factory=list)

    @property
    def batch_size(self) -> int:
        return int(self.target.shape[0])

    @property
    def agent_pos(self) -> Tensor:
        """[B, N, 2] agents' x, y at the current (last past) frame."""
        return self.agent_feats[:, :, -1, 0:2]

    @property
    def agent_valid(self) -> Tensor:
        """[B, N] bool, agent has any valid past frame."""
        return self.agent_mask.any(-1)

    @property
    def map_valid(self) -> Tensor:
        """[B, M] bool, polyline has any valid point."""
        return self.map_mask.any(-1)

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        """Move every tensor (floating ones keep their dtype) to `device`."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.to(device, non_blocking=non_blocking) if isinstance(v, Tensor) else v
        return Batch(**out)

    def pin_memory(self) -> Batch:
        """Called by DataLoader(pin_memory=True) on custom batch types."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.pin_memory() if isinstance(v, Tensor) else v
        return Batch(**out)
