"""`Batch`: the collated tensors a model and a loss see. Nothing here knows a dataset.

Shapes: B samples, N agents (index 0 is the agent to predict), Tp past frames (incl. the current one),
M map polylines (segments), P points per polyline, T future frames. Everything is in the frame of the
predicted agent at the current time (origin at its position, x along its heading).
Padding (agents / polylines / points beyond what a sample has) is zero with mask False.

Each field says how `collate_samples` (dataset.py) makes it from the samples' items (`COLLATE`
metadata): "pad" (arrays zero-padded to the batch's largest shape, then stacked), "stack" (one value
per sample), "list" (B Python values); the target fields are derived from `agent_future` (`targets`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import torch

from unitraj_awta.geometry import last_valid_index

Tensor = torch.Tensor

#: the metadata key of a field's collation: ("pad" | "stack", numpy dtype) or ("list", None)
COLLATE = "collate"


def _padded(dtype: type) -> dict:
    return {COLLATE: ("pad", dtype)}


def _stacked(dtype: type) -> dict:
    return {COLLATE: ("stack", dtype)}


@dataclass
class Batch:
    """Collated agent-centric samples.

    Attributes:
        agent_feats: [B, N, Tp, Fa] float, per-frame agent features (Fa = 18 + Tp; docs/method.md §8 layout).
        agent_mask: [B, N, Tp] bool, frame valid.
        agent_type: [B, N] long, `ObjectType` (0 for padding).
        map_feats: [B, M, P, Fm] float, per-point map features (Fm = 29; docs/method.md §8 layout).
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

    agent_feats: Tensor = field(metadata=_padded(np.float32))
    agent_mask: Tensor = field(metadata=_padded(np.bool_))
    agent_type: Tensor = field(metadata=_padded(np.int64))
    map_feats: Tensor = field(metadata=_padded(np.float32))
    map_mask: Tensor = field(metadata=_padded(np.bool_))
    target: Tensor  # derived (`targets`)
    target_mask: Tensor
    target_final_idx: Tensor
    agent_future: Tensor = field(metadata=_padded(np.float32))
    agent_future_mask: Tensor = field(metadata=_padded(np.bool_))
    object_type: Tensor = field(metadata=_stacked(np.int64))
    trajectory_type: Tensor = field(metadata=_stacked(np.int64))
    kalman_difficulty: Tensor = field(metadata=_stacked(np.float32))
    mode_label: Tensor = field(metadata=_stacked(np.int64))
    origin: Tensor = field(metadata=_stacked(np.float64))
    sample_index: Tensor = field(metadata=_stacked(np.int64))
    scenario_id: list[str] = field(default_factory=list, metadata={COLLATE: ("list", None)})
    track_id: list[str] = field(default_factory=list, metadata={COLLATE: ("list", None)})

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

    def map_tensors(self, fn: Callable[[Tensor], Tensor]) -> Batch:
        """A batch with `fn` applied to every tensor field (the lists as they are)."""
        changes: dict[str, Any] = {f.name: fn(v) for f in fields(self) if isinstance(v := getattr(self, f.name), Tensor)}
        return replace(self, **changes)

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        """Move every tensor (floating ones keep their dtype) to `device`."""
        return self.map_tensors(lambda v: v.to(device, non_blocking=non_blocking))

    def pin_memory(self) -> Batch:
        """Called by DataLoader(pin_memory=True) on custom batch types."""
        return self.map_tensors(lambda v: v.pin_memory())


def targets(agent_future: Tensor, agent_future_mask: Tensor) -> dict[str, Tensor]:
    """The derived fields of a `Batch`: target [B, T, 4], target_mask [B, T] (agent 0's future, copies)
    and target_final_idx [B] from agent_future [B, N, T, 4] and agent_future_mask [B, N, T]."""
    target_mask = agent_future_mask[:, 0].clone()
    return {"target": agent_future[:, 0].clone(), "target_mask": target_mask,
            "target_final_idx": last_valid_index(target_mask)}


def random_batch(batch_size: int = 4, num_agents: int = 8, num_polylines: int = 16, num_points: int = 20,
                 past_len: int = 21, future_len: int = 60, map_feat_dim: int = 29,
                 seed: int = 0, device: str | torch.device = "cpu") -> Batch:
    """A `Batch` of random values with realistic masks, for tests and benchmarks of models and losses.

    Some agents / polylines / points / future steps are masked out; agent 0 is always valid at the
    current frame; padded entries are zero.
    """
    g = torch.Generator().manual_seed(seed)
    B, N, M, P, Tp, T = batch_size, num_agents, num_polylines, num_points, past_len, future_len
    agent_mask = torch.rand(B, N, Tp, generator=g) > 0.15
    agent_mask[:, 0, -1] = True
    n_valid = torch.randint(1, N + 1, (B,), generator=g)
    agent_mask &= (torch.arange(N)[None, :] < n_valid[:, None])[:, :, None]
    agent_mask[:, 0] = True
    agent_feats = torch.randn(B, N, Tp, 18 + Tp, generator=g) * agent_mask[..., None]
    agent_type = torch.randint(1, 4, (B, N), generator=g) * agent_mask.any(-1)
    map_mask = torch.rand(B, M, P, generator=g) > 0.2
    m_valid = torch.randint(1, M + 1, (B,), generator=g)
    map_mask &= (torch.arange(M)[None, :] < m_valid[:, None])[:, :, None]
    map_mask[:, 0, 0] = True
    map_feats = torch.randn(B, M, P, map_feat_dim, generator=g) * 10 * map_mask[..., None]
    target_mask = torch.rand(B, T, generator=g) > 0.1
    target_mask[:, 0] = True
    target = torch.cumsum(torch.randn(B, T, 4, generator=g), dim=1) * target_mask[..., None]
    final_idx = last_valid_index(target_mask)
    agent_future_mask = (torch.rand(B, N, T, generator=g) > 0.2) & agent_mask.any(-1)[..., None]
    agent_future = torch.cumsum(torch.randn(B, N, T, 4, generator=g), dim=2) * agent_future_mask[..., None]
    batch = Batch(
        agent_feats=agent_feats, agent_mask=agent_mask, agent_type=agent_type.long(),
        map_feats=map_feats, map_mask=map_mask, target=target, target_mask=target_mask,
        target_final_idx=final_idx.long(), agent_future=agent_future, agent_future_mask=agent_future_mask,
        object_type=torch.ones(B, dtype=torch.long), trajectory_type=torch.zeros(B, dtype=torch.long),
        kalman_difficulty=torch.zeros(B), mode_label=torch.full((B,), -1, dtype=torch.long),
        origin=torch.zeros(B, 3, dtype=torch.float64), sample_index=torch.arange(B),
        scenario_id=[f"s{i}" for i in range(B)], track_id=["0"] * B,
    )
    return batch.to(device)
