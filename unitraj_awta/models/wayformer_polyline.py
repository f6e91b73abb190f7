"""`WayformerPolyline`: this project's earlier, CPU-oriented Wayformer (`model=wayformer_polyline`).

Scene encoder: one token per (agent, past frame) and one per map polyline (PointNet over its points),
fused early into one set; a Perceiver-style stack (learned latents cross-attend to the tokens, then
self-attention among the latents) compresses it. Decoder: learned mode queries (64, init scale 0.1)
with self-attention, cross-attention to the latents and a feed-forward per layer; the first
`num_modes` queries are decoded into Gaussian trajectories and scores.

It is NOT the paper's network (that is `Wayformer`, `model=wayformer`; every comparison with UniTraj
uses that one). Differences from the official Wayformer (UniTraj / MF_aWTA):
- map tokens are polylines through a PointNet (LayerNorm MLPs, max-pool), not the 384 x 30 map points
  through one Linear + SELU: 384 instead of 11 520 map tokens, the main saving on CPU;
- agent frames through one Linear without SELU, plus a learned token-kind embedding; no learned per-slot
  agent embedding and no duplicated target-agent slot (a learned marker on agent 0 instead), so the
  output does not depend on the order of the context agents;
- 7 latent self-attention layers after the cross-attention (official: 2), a self-attention before the
  cross-attention in each decoder layer (official: after) and a final LayerNorm on latents and queries;
- ReLU feed-forwards of width ff_dim (official: GELU, 4 d), dropout on the residual branches instead of
  on the attention weights;
- PyTorch's default init instead of N(0, 0.02) on the Perceiver's Linears and xavier (gain sqrt 2) on
  the input / output Linears; latents N(0, 0.02), queries N(0, 0.1) as the official;
- trajectory head LayerNorm + 2-layer MLP instead of one Linear(d, 5 T).
At init its hypotheses spread about 8x less than the official network's (0.07 m against 0.6 m, real samples,
tests/test_models_wayformer.py).
Output channels: mu_x, mu_y, log sigma_x, log sigma_y, rho, all raw (the loss clips sigma and rho).
"""

from __future__ import annotations

import torch
from torch import nn

from unitraj_awta.data.batch import Batch
from unitraj_awta.models.layers import FeedForward, MultiHeadAttention, PolylineEncoder, mlp
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.models.selection import select_top

Tensor = torch.Tensor


class _PreNormBlock(nn.Module):
    """What both blocks end with: LayerNorm -> feed-forward, and the dropout on each residual branch."""

    def _add_feed_forward(self, dim: int, ff_dim: int, dropout: float, activation: str) -> None:
        # created after the attention, as the blocks always did: same parameter order, same init under a seed
        self.norm_ff = nn.LayerNorm(dim)
        self.ff = FeedForward(dim, ff_dim, activation)
        self.drop = nn.Dropout(dropout)


class CrossBlock(_PreNormBlock):
    """Pre-norm cross-attention block: x attends to a memory, then a feed-forward."""

    def __init__(self, dim: int, num_heads: int, ff_dim: int, dropout: float, activation: str = "relu"):
        super().__init__()
        self.norm_q = nn.LayerNorm(dim)
        self.norm_kv = nn.LayerNorm(dim)
        self.attn = MultiHeadAttention(dim, num_heads)
        self._add_feed_forward(dim, ff_dim, dropout, activation)

    def forward(self, x: Tensor, memory: Tensor, mask: Tensor | None = None) -> Tensor:
        """x [B, Q, d], memory [B, S, d], mask [B, 1, S] -> [B, Q, d]."""
        kv = self.norm_kv(memory)
        x = x + self.drop(self.attn(self.norm_q(x), kv, kv, mask))
        return x + self.drop(self.ff(self.norm_ff(x)))


class SelfBlock(_PreNormBlock):
    """Pre-norm self-attention block."""

    def __init__(self, dim: int, num_heads: int, ff_dim: int, dropout: float, activation: str = "relu"):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.attn = MultiHeadAttention(dim, num_heads)
        self._add_feed_forward(dim, ff_dim, dropout, activation)

    def forward(self, x: Tensor) -> Tensor:
        """x [B, L, d] -> [B, L, d]."""
        h = self.norm(x)
        x = x + self.drop(self.attn(h, h, h))
        return x + self.drop(self.ff(self.norm_ff(x)))


class DecoderBlock(nn.Module):
    """Mode queries: self-attention among queries, cross-attention to the latents, feed-forward."""

    def __init__(self, dim: int, num_heads: int, ff_dim: int, dropout: float, activation: str = "relu"):
        super().__init__()
        self.self_block_norm = nn.LayerNorm(dim)
        self.self_attn = MultiHeadAttention(dim, num_heads)
        self.cross = CrossBlock(dim, num_heads, ff_dim, dropout, activation)
        self.drop = nn.Dropout(dropout)

    def forward(self, q: Tensor, latents: Tensor) -> Tensor:
        """q [B, Q, d], latents [B, L, d] -> [B, Q, d]."""
        h = self.self_block_norm(q)
        q = q + self.drop(self.self_attn(h, h, h))
        return self.cross(q, latents)


class WayformerPolyline(nn.Module):
    """Wayformer-like network with polyline map tokens (see the module docstring for its differences).

    Args:
        agent_feat_dim: per-frame agent feature width (data.agent_feat_dim).
        map_feat_dim: per-point map feature width (data.map_feat_dim).
        past_len, future_len: frames of history (incl. current) and of prediction.
        d_model, num_heads, ff_dim: transformer width, heads, feed-forward width.
        num_latents: Perceiver latent queries.
        num_encoder_layers: self-attention layers over the latents (after one cross-attention).
        num_decoder_layers: decoder blocks.
        num_queries: learned mode queries; num_modes: how many of them are decoded (the first ones).
        map_hidden, map_layers: PointNet width / per-point layers of the polyline encoder.
        head_hidden: hidden width of the trajectory head.
        dropout: on every residual branch (not on the attention weights: that would force the unfused
            attention kernel, which stores every attention matrix).
        activation: feed-forward activation, "relu" (stores half the activations of "gelu") or "gelu".
        query_init_scale: std of the initial mode queries (0.1, as MF_aWTA).
    """

    def __init__(self, agent_feat_dim: int, map_feat_dim: int, past_len: int, future_len: int,
                 d_model: int = 256, num_heads: int = 4, ff_dim: int = 1024, num_latents: int = 192,
                 num_encoder_layers: int = 7, num_decoder_layers: int = 8, num_queries: int = 64,
                 num_modes: int = 6, map_hidden: int = 64, map_layers: int = 3, head_hidden: int = 512,
                 dropout: float = 0.1, activation: str = "relu", query_init_scale: float = 0.1):
        super().__init__()
        if num_modes > num_queries:
            raise ValueError(f"num_modes={num_modes} > num_queries={num_queries}")
        self.agent_feat_dim, self.map_feat_dim = agent_feat_dim, map_feat_dim
        self.past_len, self.future_len, self.num_modes = past_len, future_len, num_modes
        d = d_model
        self.agent_in = nn.Linear(agent_feat_dim, d)
        self.time_embed = nn.Parameter(torch.zeros(past_len, d))
        self.ego_embed = nn.Parameter(torch.zeros(d))
        self.map_encoder = PolylineEncoder(map_feat_dim, map_hidden, map_layers, 1, d)
        self.kind_embed = nn.Parameter(torch.zeros(2, d))  # 0 agent token, 1 map token
        self.latents = nn.Parameter(torch.randn(num_latents, d) * 0.02)
        self.encoder_in = CrossBlock(d, num_heads, ff_dim, dropout, activation)
        self.encoder = nn.ModuleList(SelfBlock(d, num_heads, ff_dim, dropout, activation)
                                     for _ in range(num_encoder_layers))
        self.encoder_norm = nn.LayerNorm(d)
        self.queries = nn.Parameter(torch.randn(num_queries, d) * query_init_scale)
        self.decoder = nn.ModuleList(DecoderBlock(d, num_heads, ff_dim, dropout, activation)
                                     for _ in range(num_decoder_layers))
        self.decoder_norm = nn.LayerNorm(d)
        self.traj_head = mlp([d, head_hidden, future_len * 5])
        self.score_head = nn.Linear(d, 1)
        for p in (self.time_embed, self.ego_embed, self.kind_embed):
            nn.init.normal_(p, std=0.02)

    def encode(self, batch: Batch) -> Tensor:
        """Scene -> latents [B, num_latents, d]."""
        feats, mask = batch.agent_feats, batch.agent_mask
        B, N, Tp, Fa = feats.shape
        if Fa != self.agent_feat_dim or Tp != self.past_len:
            raise ValueError(f"agent_feats [.., {Tp}, {Fa}] but the model was built for past_len="
                             f"{self.past_len}, agent_feat_dim={self.agent_feat_dim}")
        agent = self.agent_in(feats) + self.time_embed + self.kind_embed[0]
        ego = torch.zeros(N, 1, 1, device=feats.device, dtype=agent.dtype)
        ego[0] = 1
        agent = (agent + ego * self.ego_embed).reshape(B, N * Tp, -1)
        road = self.map_encoder(batch.map_feats, batch.map_mask) + self.kind_embed[1]
        tokens = torch.cat([agent, road.to(agent.dtype)], dim=1)
        valid = torch.cat([mask.reshape(B, N * Tp), batch.map_mask.any(-1)], dim=1)
        latents = self.latents.expand(B, -1, -1)
        latents = self.encoder_in(latents, tokens, valid[:, None, :])
        for block in self.encoder:
            latents = block(latents)
        return self.encoder_norm(latents)

    def forward(self, batch: Batch) -> Prediction:
        """Batch -> Prediction(trajs [B, num_modes, T, 5], logits [B, num_modes])."""
        latents = self.encode(batch)
        q = self.queries.expand(latents.shape[0], -1, -1)
        for block in self.decoder:
            q = block(q, latents)
        q = self.decoder_norm(q[:, :self.num_modes])
        return Prediction.from_queries(q, self.traj_head, self.score_head, self.future_len)

    def select_modes(self, pred: Prediction, k: int = 6) -> Prediction:
        """The k = num_modes decoded modes with softmax probabilities."""
        return select_top(pred, k)
