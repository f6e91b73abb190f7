"""The length unit a network works in: inputs divided by `scale` metres, output positions multiplied back.

The paper's networks read raw metres and write raw metres (`scale = 1`). Their input Linears then see
coordinates of +-100 next to one-hot flags of 1, and their last Linear must grow to write ~100 m from
LayerNorm-ed O(1) features. With the paper's budget (150 epochs of AV2) that is learned; a CPU run of a
few thousand steps is not long enough (docs/method.md §7.10: Wayformer-tiny 11.7 m -> 8.1 m minFDE6 at 10
epochs of the synthetic split with a 10 m unit). A unit of `scale` metres is a reparameterisation: the
same network can express the same functions, it just starts where the data is.
"""

from __future__ import annotations

import torch
from torch import nn

from unitraj_awta.data.features import MAP_LENGTH_COLUMNS, agent_length_columns

Tensor = torch.Tensor


class LengthUnit(nn.Module):
    """Per-column divisors for agent / map features and the position multiplier of the outputs.

    Args:
        scale: metres per model unit (1.0 = raw metres, the paper's networks: every method is the identity).
        agent_feat_dim, map_feat_dim, past_len: the feature layouts (`unitraj_awta/data/features.py`).
    """

    agent_divisor: Tensor
    map_divisor: Tensor

    def __init__(self, scale: float, agent_feat_dim: int, map_feat_dim: int, past_len: int):
        super().__init__()
        if not scale > 0:
            raise ValueError(f"position_scale={scale}: must be > 0 (metres per model unit)")
        self.scale = float(scale)
        agent = torch.ones(agent_feat_dim)
        agent[agent_length_columns(past_len)] = self.scale
        mapf = torch.ones(map_feat_dim)
        mapf[MAP_LENGTH_COLUMNS] = self.scale
        self.register_buffer("agent_divisor", agent, persistent=False)
        self.register_buffer("map_divisor", mapf, persistent=False)

    @property
    def identity(self) -> bool:
        return self.scale == 1.0

    def agents(self, feats: Tensor) -> Tensor:
        """[..., Fa] agent features in metres -> model units (zero stays zero, so padding is unchanged)."""
        return feats if self.identity else feats / self.agent_divisor.to(feats.dtype)

    def map(self, feats: Tensor) -> Tensor:
        """[..., Fm] map features in metres -> model units."""
        return feats if self.identity else feats / self.map_divisor.to(feats.dtype)

    def positions_to_metres(self, trajs: Tensor) -> Tensor:
        """[..., C] outputs with channels 0, 1 = positions in model units -> metres (other channels as they are)."""
        if self.identity:
            return trajs
        return torch.cat([trajs[..., :2] * self.scale, trajs[..., 2:]], dim=-1)

    def extra_repr(self) -> str:
        return f"scale={self.scale} m"
