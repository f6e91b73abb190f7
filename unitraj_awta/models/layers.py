"""Building blocks shared by the models: MLPs, sine position embedding, attention, polyline PointNet.

Conventions: masks are bool with True = valid; attention masks are [B, Q, S] (or broadcastable
[B, 1, S]) with True = the query may attend to that key. Nothing here calls `.cuda()`: device and
dtype follow the inputs, and everything works under bf16 autocast.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

Tensor = torch.Tensor


class RowBatchNorm(nn.Module):
    """BatchNorm1d over every row of a [..., C] input (MTR applies its MLPs to [B * K, C] rows).

    Statistics are over all rows in training, so callers pass only valid rows (no padding). With fewer
    than 2 rows there are no batch statistics: those rows use the running ones and leave them as they are
    (BatchNorm1d would raise for 1 row and write NaN into the running statistics for 0). The BatchNorm1d
    is a child module, so Lightning's `sync_batchnorm` (DDP) can swap it for a SyncBatchNorm.
    """

    def __init__(self, num_features: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(num_features)

    def forward(self, x: Tensor) -> Tensor:
        rows = x.reshape(-1, x.shape[-1])
        bn = self.bn
        if self.training and rows.shape[0] < 2:
            out = F.batch_norm(rows, bn.running_mean, bn.running_var, bn.weight, bn.bias, training=False,
                               eps=bn.eps)
        else:
            out = bn(rows)
        return out.view(x.shape)


def mlp(dims: list[int], norm: bool | str = True, final_act: bool = False) -> nn.Sequential:
    """Linear stack dims[0] -> ... -> dims[-1]; hidden layers are Linear + norm + ReLU.

    The last Linear has no norm / activation unless `final_act` (then it gets them too).
    norm: True / "layer" = LayerNorm (a sample's output never depends on the rest of its batch),
    "batch" = BatchNorm1d over the rows of a [n, C] input (MTR's PointNet), False = none.
    The Linear keeps its bias before a LayerNorm: LN centres over the features, not over the samples,
    so the bias is not redundant there; without it Linear + LN is blind to the scale of its input
    (LN(W a x) = LN(W x)), and a PointNet on raw metres could not tell 10 m/s from 20 m/s.
    """
    kind = "layer" if norm is True else (norm or None)
    if kind not in (None, "layer", "batch"):
        raise ValueError(f"norm must be True, False, 'layer' or 'batch', got {norm!r}")
    layers: list[nn.Module] = []
    n = len(dims) - 1
    for i in range(n):
        last = i == n - 1
        act = (not last) or final_act
        layers.append(nn.Linear(dims[i], dims[i + 1], bias=not (act and kind == "batch")))
        if act:
            if kind == "layer":
                layers.append(nn.LayerNorm(dims[i + 1]))
            elif kind == "batch":
                layers.append(RowBatchNorm(dims[i + 1]))
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def sine_embedding(pos: Tensor, dim: int, temperature: float = 10000.0) -> Tensor:
    """Sine/cosine embedding of 2-D positions (metres), as DAB-DETR / MTR (`gen_sineembed_for_position`).

    Channel order as theirs: y first, then x; within a coordinate, sin and cos of each frequency
    interleaved (sin f0, cos f0, sin f1, ...), frequencies temperature^(-j / (dim / 4)), angle 2 pi pos f.

    Args:
        pos: [..., 2] x, y.
        dim: output width, a multiple of 4 (dim / 2 per coordinate, half sine half cosine).
    Returns:
        [..., dim] in at least float32 (positions up to hundreds of metres need it).
    """
    if dim % 4:
        raise ValueError(f"sine embedding width must be a multiple of 4, got {dim}")
    pos = pos.to(torch.promote_types(pos.dtype, torch.float32))
    quarter = dim // 4
    # the same operations in the same order as MTR's, so the float32 roundings agree too
    dim_t = temperature ** (torch.arange(quarter, device=pos.device, dtype=pos.dtype) / quarter)
    angles = (pos.flip(-1) * (2 * math.pi)).unsqueeze(-1) / dim_t  # [..., 2 (y, x), quarter]
    emb = torch.stack([angles.sin(), angles.cos()], dim=-1)  # [..., 2, quarter, 2]
    return emb.flatten(-3)


class AttentionMask(NamedTuple):
    """A boolean attention mask prepared once for `attend` (reuse it across layers).

    bias: [B, 1, Q|1, S] additive, 0 where allowed and -inf elsewhere; rows without any allowed key are
        all 0 (they would give NaN) and are zeroed afterwards through `has_key`.
    has_key: [B, 1, Q|1, 1], 1 where the query has at least one key, else 0.
    """

    bias: Tensor
    has_key: Tensor


def attention_mask(mask: Tensor, dtype: torch.dtype = torch.float32) -> AttentionMask:
    """mask [B, Q|1, S] bool (True = may attend) -> `AttentionMask` in `dtype`."""
    has_key = mask.any(-1, keepdim=True)
    allowed = mask | ~has_key
    bias = torch.zeros(allowed.shape, dtype=dtype, device=mask.device).masked_fill_(~allowed, float("-inf"))
    return AttentionMask(bias.unsqueeze(1), has_key.unsqueeze(1).to(dtype))


def attend(q: Tensor, k: Tensor, v: Tensor, mask: Tensor | AttentionMask | None = None,
           dropout_p: float = 0.0) -> Tensor:
    """Scaled dot-product attention with a boolean mask and no NaN for queries without any key.

    Args:
        q: [B, H, Q, E]; k: [B, H, S, E]; v: [B, H, S, Ev].
        mask: [B, Q, S] or [B, 1, S] bool (True = may attend), or an `AttentionMask`; None = all keys.
    Returns:
        [B, H, Q, Ev]; rows whose mask is all False are 0.
    """
    if mask is None:
        return F.scaled_dot_product_attention(q, k, v, dropout_p=dropout_p)
    if not isinstance(mask, AttentionMask):
        mask = attention_mask(mask, q.dtype)
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask.bias.to(q.dtype), dropout_p=dropout_p)
    return out * mask.has_key.to(out.dtype)


def split_heads(x: Tensor, num_heads: int) -> Tensor:
    """[B, S, H * D] -> [B, H, S, D]."""
    B, S, C = x.shape
    return x.view(B, S, num_heads, C // num_heads).transpose(1, 2)


def merge_heads(x: Tensor) -> Tensor:
    """[B, H, S, D] -> [B, S, H * D]."""
    B, H, S, D = x.shape
    return x.transpose(1, 2).reshape(B, S, H * D)


class MultiHeadAttention(nn.Module):
    """Multi-head attention with separate q/k/v projections, on top of `attend`.

    Args:
        dim: query / output width; kv_dim: key and value input width (default dim).
    """

    def __init__(self, dim: int, num_heads: int, kv_dim: int | None = None, dropout: float = 0.0):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"width {dim} is not divisible by {num_heads} heads")
        kv_dim = kv_dim or dim
        self.num_heads = num_heads
        self.dropout = dropout
        self.q_proj = nn.Linear(dim, dim)
        self.k_proj = nn.Linear(kv_dim, dim)
        self.v_proj = nn.Linear(kv_dim, dim)
        self.out_proj = nn.Linear(dim, dim)

    def heads(self, query: Tensor, key: Tensor, value: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """query [B, Q, dim], key / value [B, S, kv_dim] -> projected q [B, H, Q, D], k, v [B, H, S, D]."""
        h = self.num_heads
        return (split_heads(self.q_proj(query), h), split_heads(self.k_proj(key), h),
                split_heads(self.v_proj(value), h))

    def forward(self, query: Tensor, key: Tensor, value: Tensor,
                mask: Tensor | AttentionMask | None = None) -> Tensor:
        """query [B, Q, dim], key / value [B, S, kv_dim], mask [B, Q|1, S] bool or prepared -> [B, Q, dim]."""
        q, k, v = self.heads(query, key, value)
        out = attend(q, k, v, mask, self.dropout if self.training else 0.0)
        return self.out_proj(merge_heads(out))


class FeedForward(nn.Sequential):
    """Linear -> activation ("relu" | "gelu") [-> dropout] -> Linear.

    `dropout` > 0 adds a dropout between the two Linears (MTR's layers have one); dropout on the
    residual branch belongs to the caller."""

    def __init__(self, dim: int, hidden: int, activation: str = "relu", dropout: float = 0.0):
        if activation not in ("relu", "gelu"):
            raise ValueError(f"activation must be relu or gelu, got {activation!r}")
        act = nn.GELU() if activation == "gelu" else nn.ReLU(inplace=True)
        inner = [nn.Dropout(dropout)] if dropout > 0 else []
        super().__init__(nn.Linear(dim, hidden), act, *inner, nn.Linear(hidden, dim))


def segment_max(x: Tensor, segment: Tensor, num_segments: int) -> Tensor:
    """Max of the rows of x [n, C] per segment id [n] -> [num_segments, C]; 0 for empty segments."""
    out = x.new_zeros(num_segments, x.shape[1])
    return out.scatter_reduce(0, segment[:, None].expand_as(x), x, reduce="amax", include_self=False)


class PolylineEncoder(nn.Module):
    """PointNet over the points of each polyline (MTR's polyline encoder).

    Per-point MLP, max-pool, concatenate the pooled feature to every point, second per-point MLP,
    max-pool, output MLP. Only the valid points are computed (padding is often most of a batch), so
    padded content never matters and costs nothing.

    Args:
        in_dim: per-point input width; hidden: per-point width; num_layers: per-point layers in total,
        num_pre_layers of them before the first pooling; out_dim: output width.
        norm: per-point norm, "batch" (MTR: BatchNorm1d over the valid points of the batch; in eval mode
            its running statistics, so inference does not depend on the batch) or "layer".
    """

    def __init__(self, in_dim: int, hidden: int, num_layers: int, num_pre_layers: int, out_dim: int,
                 norm: str = "layer"):
        super().__init__()
        if not 1 <= num_pre_layers < num_layers:
            raise ValueError("need 1 <= num_pre_layers < num_layers")
        self.pre = mlp([in_dim] + [hidden] * num_pre_layers, norm=norm, final_act=True)
        self.post = mlp([2 * hidden] + [hidden] * (num_layers - num_pre_layers), norm=norm, final_act=True)
        self.out = mlp([hidden, hidden, out_dim], norm=False)

    def forward(self, x: Tensor, mask: Tensor) -> Tensor:
        """x [B, M, P, C], mask [B, M, P] -> [B, M, out_dim], zero for polylines without valid points."""
        B, M, P, C = x.shape
        flat = mask.reshape(-1)
        point_idx = flat.nonzero().squeeze(1)
        segment = torch.div(point_idx, P, rounding_mode="floor")  # polyline id of every valid point
        h = self.pre(x.reshape(-1, C).index_select(0, point_idx))  # [n_valid, hidden]
        pooled = segment_max(h, segment, B * M)
        h = self.post(torch.cat([h, pooled.index_select(0, segment)], dim=-1))
        feat = segment_max(h, segment, B * M)
        valid = mask.reshape(B * M, P).any(-1, keepdim=True)
        return (self.out(feat) * valid.to(feat.dtype)).view(B, M, -1)
