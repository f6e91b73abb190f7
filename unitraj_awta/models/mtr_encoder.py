"""MTR's context encoder: PointNet polyline encoders for agents and map, then k-NN local attention."""

from __future__ import annotations

import math

import torch
from torch import nn

from unitraj_awta.data.batch import Batch
from unitraj_awta.geometry import last_valid_index
from unitraj_awta.models.layers import (
    AttentionMask,
    FeedForward,
    MultiHeadAttention,
    PolylineEncoder,
    attention_mask,
    merge_heads,
    sine_embedding,
)
from unitraj_awta.models.local_attention import gathered_attention, knn_neighbors, neighbor_mask

Tensor = torch.Tensor


def last_valid_xy(feats: Tensor, mask: Tensor) -> Tensor:
    """feats [B, N, Tp, F] (x, y at 0:2), mask [B, N, Tp] -> [B, N, 2] x, y at each agent's last valid frame."""
    last = last_valid_index(mask)  # [B, N]
    xy = feats[..., 0:2].gather(2, last[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
    return xy * mask.any(-1, keepdim=True).to(xy.dtype)


def polyline_centers(feats: Tensor, mask: Tensor) -> Tensor:
    """feats [B, M, P, F] (x, y at 0:2), mask [B, M, P] -> [B, M, 2] mean x, y of the valid points."""
    m = mask.unsqueeze(-1).to(feats.dtype)
    return (feats[..., 0:2] * m).sum(2) / m.sum(2).clamp_min(1.0)


class LocalEncoderLayer(nn.Module):
    """Post-norm transformer layer (MTR): q = k = x + pos, v = x, attention restricted by a mask.

    Dropout as MTR: on the attention weights, inside the feed-forward and on both residual branches.
    Init as MTR's attention module: q / k / v weights xavier-uniform over their stacked [3d, d] matrix,
    zero biases (out projection included); everything else PyTorch's default.
    """

    def __init__(self, dim: int, num_heads: int, ff_dim: int, dropout: float):
        super().__init__()
        self.attn = MultiHeadAttention(dim, num_heads, dropout=dropout)
        bound = math.sqrt(6.0 / (dim + 3 * dim))
        for proj in (self.attn.q_proj, self.attn.k_proj, self.attn.v_proj):
            nn.init.uniform_(proj.weight, -bound, bound)
            nn.init.zeros_(proj.bias)
        nn.init.zeros_(self.attn.out_proj.bias)
        self.norm1 = nn.LayerNorm(dim)
        self.ff = FeedForward(dim, ff_dim, dropout=dropout)
        self.norm2 = nn.LayerNorm(dim)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor, pos: Tensor, mask: Tensor | AttentionMask,
                neighbors: tuple[Tensor, Tensor] | None = None) -> Tensor:
        """x [B, S, d], pos [B, S, d] (embedded), mask [B, S, S] bool or prepared -> [B, S, d].

        neighbors: the same graph as (idx, idx_valid) [B, S, k]; given, training with dropout attends
        over the gathered k neighbours (`gathered_attention`, memory linear in S) instead of the mask.
        """
        qk = x + pos
        if neighbors is not None and self.training and self.attn.dropout > 0:
            q, k, v = self.attn.heads(qk, qk, x)
            attn = self.attn.out_proj(merge_heads(gathered_attention(q, k, v, *neighbors, self.attn.dropout)))
        else:
            attn = self.attn(qk, qk, x, mask)
        x = self.norm1(x + self.drop(attn))
        return self.norm2(x + self.drop(self.ff(x)))


class MTREncoder(nn.Module):
    """Agents and map polylines -> context tokens.

    Args:
        agent_feat_dim, map_feat_dim: input widths (the agent encoder also gets the frame mask).
        dim, num_layers, num_heads: transformer width, layers, heads; ff width is 4 * dim.
        knn: neighbours of every token in the local attention (itself included).
        agent_hidden / agent_layers / agent_pre_layers, map_hidden / map_layers / map_pre_layers: the
            PointNet encoders (MTR: 256 / 3 / 1 and 64 / 5 / 3).
        polyline_norm: the PointNets' per-point norm, "batch" (MTR) or "layer" (see `PolylineEncoder`).
    """

    def __init__(self, agent_feat_dim: int, map_feat_dim: int, dim: int = 256, num_layers: int = 6,
                 num_heads: int = 8, knn: int = 16, agent_hidden: int = 256, agent_layers: int = 3,
                 agent_pre_layers: int = 1, map_hidden: int = 64, map_layers: int = 5, map_pre_layers: int = 3,
                 dropout: float = 0.1, polyline_norm: str = "batch"):
        super().__init__()
        self.dim, self.knn = dim, knn
        self.agent_encoder = PolylineEncoder(agent_feat_dim + 1, agent_hidden, agent_layers, agent_pre_layers, dim,
                                             polyline_norm)
        self.map_encoder = PolylineEncoder(map_feat_dim, map_hidden, map_layers, map_pre_layers, dim, polyline_norm)
        self.layers = nn.ModuleList(LocalEncoderLayer(dim, num_heads, 4 * dim, dropout) for _ in range(num_layers))

    def forward(self, batch: Batch) -> dict[str, Tensor]:
        """Returns agent [B, N, d], map [B, M, d] tokens (0 where invalid), their positions
        agent_pos [B, N, 2] (last valid frame), map_pos [B, M, 2] (centre) and agent_valid / map_valid."""
        a_feats, a_mask = batch.agent_feats, batch.agent_mask
        m_feats, m_mask = batch.map_feats, batch.map_mask
        agent_in = torch.cat([a_feats, a_mask.unsqueeze(-1).to(a_feats.dtype)], dim=-1)
        agent = self.agent_encoder(agent_in, a_mask)
        road = self.map_encoder(m_feats, m_mask).to(agent.dtype)
        agent_valid, map_valid = a_mask.any(-1), m_mask.any(-1)
        agent_pos, map_pos = last_valid_xy(a_feats, a_mask), polyline_centers(m_feats, m_mask)

        x = torch.cat([agent, road], dim=1)
        pos = torch.cat([agent_pos, map_pos], dim=1)
        valid = torch.cat([agent_valid, map_valid], dim=1)
        # one additive mask for all layers: the k-NN graph is fixed by the positions
        neighbors = knn_neighbors(pos, valid, self.knn)
        mask = attention_mask(neighbor_mask(*neighbors, pos.shape[1]), x.dtype)
        pos_embed = sine_embedding(pos, self.dim).to(x.dtype)
        for layer in self.layers:
            x = layer(x, pos_embed, mask, neighbors)
        x = x * valid.unsqueeze(-1).to(x.dtype)
        N = agent.shape[1]
        return {"agent": x[:, :N], "map": x[:, N:], "agent_pos": agent_pos, "map_pos": map_pos,
                "agent_valid": agent_valid, "map_valid": map_valid}
