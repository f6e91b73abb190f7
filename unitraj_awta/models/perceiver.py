"""Perceiver IO encoder / decoder blocks as the paper's Wayformer code (UniTraj / MF_aWTA) builds them.

Every layer is pre-LayerNorm with residuals around the attention and around the feed-forward:
    x = x + Attn(LN(x), LN_kv(memory))        (self-attention: memory = x, one LayerNorm)
    x = x + Linear(GELU(Linear(LN(x))))      (hidden width = widening * d)
Attention has biased q / k / v / out projections, scale 1/sqrt(d / heads) and dropout on the attention
weights (the official `dropout` of 0.1; there is no residual dropout). Init as the official code: every
Linear of the encoder and the decoder N(0, 0.02) with zero bias, the encoder latents N(0, 0.02), the
decoder queries N(0, 0.1); LayerNorms (1, 0).

Modules are created in the official order (projections q, k, v, out; the decoder's self-attention layers
before its cross-attention layers), so under one seed the weights are those of the official module.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

Tensor = torch.Tensor


def normal_init_linears(module: nn.Module, std: float = 0.02) -> None:
    """N(0, std) weights and zero biases for every nn.Linear inside `module` (the Perceiver's init)."""
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, nn.Linear):
                m.weight.normal_(0.0, std)
                if m.bias is not None:
                    m.bias.zero_()


class Attention(nn.Module):
    """Multi-head attention: queries [B|1, Q, d] attend to keys / values [B, S, d].

    Args:
        dim: width of queries, keys, values and output; num_heads: heads (dim % num_heads == 0).
        dropout: on the attention weights, in training only.
    """

    def __init__(self, dim: int, num_heads: int, dropout: float = 0.0):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"width {dim} is not divisible by {num_heads} heads")
        self.num_heads, self.dropout = num_heads, dropout
        self.q_proj = nn.Linear(dim, dim)
        self.k_proj = nn.Linear(dim, dim)
        self.v_proj = nn.Linear(dim, dim)
        self.o_proj = nn.Linear(dim, dim)

    def forward(self, x_q: Tensor, x_kv: Tensor, key_valid: Tensor | None = None) -> Tensor:
        """x_q [B|1, Q, d], x_kv [B, S, d], key_valid [B, S] bool (True = attend; every row needs one)
        -> [B, Q, d]."""
        B, S, _ = x_kv.shape
        h = self.num_heads
        q = self.q_proj(x_q)
        q = q.view(q.shape[0], q.shape[1], h, -1).transpose(1, 2).expand(B, -1, -1, -1)
        k = self.k_proj(x_kv).view(B, S, h, -1).transpose(1, 2)
        v = self.v_proj(x_kv).view(B, S, h, -1).transpose(1, 2)
        mask = None if key_valid is None else key_valid[:, None, None, :]
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask,
                                             dropout_p=self.dropout if self.training else 0.0)
        return self.o_proj(out.transpose(1, 2).reshape(B, -1, h * out.shape[-1]))


class FeedForward(nn.Sequential):
    """LayerNorm -> Linear(d, widening * d) -> GELU -> Linear(widening * d, d) (the residual is outside)."""

    def __init__(self, dim: int, widening: int):
        super().__init__(nn.LayerNorm(dim), nn.Linear(dim, widening * dim), nn.GELU(),
                         nn.Linear(widening * dim, dim))


class CrossAttentionLayer(nn.Module):
    """x + Attn(LN_q(x), LN_kv(memory)), then x + FF(x)."""

    def __init__(self, dim: int, num_heads: int, widening: int, dropout: float):
        super().__init__()
        self.q_norm = nn.LayerNorm(dim)
        self.kv_norm = nn.LayerNorm(dim)
        self.attention = Attention(dim, num_heads, dropout)
        self.mlp = FeedForward(dim, widening)

    def forward(self, x: Tensor, memory: Tensor, key_valid: Tensor | None = None) -> Tensor:
        """x [B|1, Q, d], memory [B, S, d], key_valid [B, S] -> [B, Q, d]."""
        x = x + self.attention(self.q_norm(x), self.kv_norm(memory), key_valid)
        return x + self.mlp(x)


class SelfAttentionLayer(nn.Module):
    """x + Attn(LN(x), LN(x)), then x + FF(x)."""

    def __init__(self, dim: int, num_heads: int, widening: int, dropout: float):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.attention = Attention(dim, num_heads, dropout)
        self.mlp = FeedForward(dim, widening)

    def forward(self, x: Tensor) -> Tensor:
        """x [B, L, d] -> [B, L, d]."""
        h = self.norm(x)
        x = x + self.attention(h, h)
        return x + self.mlp(x)


class PerceiverEncoder(nn.Module):
    """Learned latents cross-attend once to the input tokens, then self-attention among the latents.

    The official encoder: 1 cross-attention layer and 2 self-attention blocks of 1 layer each, weights not
    shared (= `num_self_layers` 2), widening 4, 4 heads, attention dropout 0.1.

    Args:
        num_latents: latent queries L; dim: width d; num_self_layers: latent self-attention layers.
    """

    def __init__(self, num_latents: int, dim: int, num_heads: int = 4, num_self_layers: int = 2,
                 widening: int = 4, dropout: float = 0.1, init_scale: float = 0.02):
        super().__init__()
        if num_self_layers < 1:
            raise ValueError(f"num_self_layers must be >= 1, got {num_self_layers}")
        self.latents = nn.Parameter(torch.empty(num_latents, dim).normal_(0.0, 0.02))
        self.cross = CrossAttentionLayer(dim, num_heads, widening, dropout)
        self.layers = nn.ModuleList(SelfAttentionLayer(dim, num_heads, widening, dropout)
                                    for _ in range(num_self_layers))
        normal_init_linears(self, init_scale)

    def forward(self, tokens: Tensor, valid: Tensor) -> Tensor:
        """tokens [B, S, d], valid [B, S] bool (at least one True per row) -> latents [B, L, d]."""
        x = self.cross(self.latents[None], tokens, valid)
        for layer in self.layers:
            x = layer(x)
        return x


class PerceiverDecoder(nn.Module):
    """Learned output queries: per layer, cross-attention to the latents (no mask), then self-attention.

    The official decoder: 8 layers, widening 4, 4 heads, attention dropout 0.1, queries N(0, 0.1).

    Args:
        num_queries: output queries Q; dim: width d; num_layers: (cross, self) pairs.
    """

    def __init__(self, num_queries: int, dim: int, num_heads: int = 4, num_layers: int = 8, widening: int = 4,
                 dropout: float = 0.1, init_scale: float = 0.02, query_init_scale: float = 0.1):
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"num_layers must be >= 1, got {num_layers}")
        self.queries = nn.Parameter(torch.empty(num_queries, dim).normal_(0.0, query_init_scale))
        self.self_layers = nn.ModuleList(SelfAttentionLayer(dim, num_heads, widening, dropout)
                                         for _ in range(num_layers))
        self.cross_layers = nn.ModuleList(CrossAttentionLayer(dim, num_heads, widening, dropout)
                                          for _ in range(num_layers))
        normal_init_linears(self, init_scale)

    def forward(self, latents: Tensor) -> Tensor:
        """latents [B, L, d] -> queries [B, Q, d]."""
        x = self.queries[None]
        for cross, self_attn in zip(self.cross_layers, self.self_layers):
            x = self_attn(cross(x, latents))
        return x
