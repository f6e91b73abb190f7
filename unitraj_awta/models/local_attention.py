"""Local (k-nearest-neighbour) attention in plain tensor ops, replacing MTR's `knn_cuda` / `attention_cuda`.

Each token attends to its k nearest valid tokens (itself included) by 2-D distance. The neighbour
sets are found with `topk` and turned into a boolean attention mask for
`scaled_dot_product_attention`: on CPU and GPU its fused kernels keep memory linear in the number
of tokens, which a gather of k keys per token ([B, N, k, C], saved for backward) does not, and on
this CPU the masked fused kernel was also faster than gather + scatter-add backward.

With dropout on the attention weights (training), the fused kernels do not apply and the math path
would keep [B, H, N, N] weights, their dropout mask and the dropped weights for backward in every
layer. `gathered_attention` then works as MTR's `attention_cuda`: scores over the k gathered keys
only, dropout on those k weights, and recomputation in backward instead of saving the gathered
keys and values (memory linear in N).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.utils.checkpoint import checkpoint

from unitraj_awta.models.layers import attend

Tensor = torch.Tensor


@torch.no_grad()
def knn_neighbors(pos: Tensor, valid: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The k nearest valid tokens of every token.

    Args:
        pos: [B, N, 2] token positions.
        valid: [B, N] bool.
        k: neighbours per token (fewer exist when a sample has fewer than k valid tokens).
    Returns:
        idx [B, N, min(k, N)] long, nearest first; idx_valid [B, N, min(k, N)] bool, False for
        neighbours that are invalid tokens and for every neighbour of an invalid token.
    """
    pos = pos.float()
    dist = torch.cdist(pos, pos)  # [B, N, N]
    dist = dist.masked_fill(~valid[:, None, :], float("inf"))
    k = min(k, pos.shape[1])
    top, idx = dist.topk(k, dim=-1, largest=False)
    idx_valid = torch.isfinite(top) & valid[:, :, None]
    return idx, idx_valid


def neighbor_mask(idx: Tensor, idx_valid: Tensor, num_keys: int) -> Tensor:
    """Neighbour lists -> dense attention mask.

    Args:
        idx: [B, Q, k] key indices; idx_valid: [B, Q, k] bool.
    Returns:
        [B, Q, num_keys] bool, True where the key is a valid neighbour of the query.
    """
    B, Q, _ = idx.shape
    # invalid entries write into a spare column, so duplicates never race between True and False
    target = torch.where(idx_valid, idx, torch.full_like(idx, num_keys))
    mask = torch.zeros(B, Q, num_keys + 1, dtype=torch.bool, device=idx.device)
    return mask.scatter_(-1, target, True)[..., :num_keys]


def knn_mask(pos: Tensor, valid: Tensor, k: int) -> Tensor:
    """[B, N, N] bool mask of each token's k nearest valid tokens (`knn_neighbors` + `neighbor_mask`)."""
    idx, idx_valid = knn_neighbors(pos, valid, k)
    return neighbor_mask(idx, idx_valid, pos.shape[1])


def local_attention(q: Tensor, k: Tensor, v: Tensor, idx: Tensor, idx_valid: Tensor,
                    dropout_p: float = 0.0) -> Tensor:
    """Attention of every query over its own neighbour list only.

    Args:
        q: [B, H, Q, E]; k: [B, H, S, E]; v: [B, H, S, Ev].
        idx: [B, Q, n] key indices per query (duplicates count once); idx_valid: [B, Q, n] bool.
    Returns:
        [B, H, Q, Ev]; queries without a valid neighbour get 0.
    """
    return attend(q, k, v, neighbor_mask(idx, idx_valid, k.shape[2]), dropout_p)


def unique_neighbors(idx: Tensor, idx_valid: Tensor) -> Tensor:
    """idx / idx_valid [B, Q, n] -> [B, Q, n] bool: valid and not a repeat of an earlier valid entry."""
    n = idx.shape[-1]
    same = (idx[..., :, None] == idx[..., None, :]) & idx_valid[..., None, :]  # [B, Q, n, n]
    earlier = torch.ones(n, n, dtype=torch.bool, device=idx.device).tril(-1)
    return idx_valid & ~(same & earlier).any(-1)


def _gathered(q: Tensor, k: Tensor, v: Tensor, idx: Tensor, ok: Tensor, dropout_p: float) -> Tensor:
    B, H, Q, E = q.shape
    rows = torch.arange(B, device=idx.device)[:, None, None]
    kg = k.transpose(1, 2)[rows, idx]  # [B, Q, n, H, E]
    vg = v.transpose(1, 2)[rows, idx]  # [B, Q, n, H, Ev]
    scores = torch.einsum("bqhe,bqnhe->bqhn", q.transpose(1, 2), kg) / E ** 0.5  # [B, Q, H, n]
    has_key = ok.any(-1)  # [B, Q]
    allowed = (ok | ~has_key[..., None])[:, :, None, :]  # rows without a key: softmax over 0s, zeroed below
    weights = scores.masked_fill(~allowed, float("-inf")).softmax(-1)
    if dropout_p > 0:
        weights = F.dropout(weights, dropout_p, training=True)
    out = torch.einsum("bqhn,bqnhv->bqhv", weights, vg) * has_key[:, :, None, None].to(q.dtype)
    return out.transpose(1, 2)  # [B, H, Q, Ev]


def gathered_attention(q: Tensor, k: Tensor, v: Tensor, idx: Tensor, idx_valid: Tensor,
                       dropout_p: float = 0.0) -> Tensor:
    """`local_attention` computed on the gathered neighbours: [B, Q, H, n] weights instead of [B, H, Q, S].

    Same args and result as `local_attention`; dropout falls on the n neighbour weights. Under autograd
    the gathered keys / values ([B, Q, n, H, E]) are recomputed in backward rather than saved
    (activation checkpointing, with the dropout RNG state replayed), so memory stays linear in Q.
    """
    ok = unique_neighbors(idx, idx_valid)
    if torch.is_grad_enabled() and (q.requires_grad or k.requires_grad or v.requires_grad):
        return checkpoint(_gathered, q, k, v, idx, ok, dropout_p, use_reentrant=False)
    return _gathered(q, k, v, idx, ok, dropout_p)
