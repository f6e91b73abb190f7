"""Endpoint NMS of vanilla MTR (docs/method.md §3), as a pure function over tensors."""

from __future__ import annotations

import torch

Tensor = torch.Tensor


@torch.no_grad()
def batch_nms(trajs: Tensor, probs: Tensor, num_keep: int = 6, threshold: float = 2.5,
              renormalize: bool = True) -> tuple[Tensor, Tensor, Tensor]:
    """Greedy non-maximum suppression on trajectory endpoints.

    Algorithm (docs/method.md §3, MTR's `batch_nms`): sort the modes by probability; a mode covers every mode
    whose endpoint (step T-1, valid or not) lies closer than `threshold` (itself included); `num_keep`
    times take the argmax of the working scores, zero all modes it covers and mark it -1 so it is never
    picked again. When every remaining score is 0 the argmax falls back to the highest-scored
    suppressed mode. Output is in selection order.

    Args:
        trajs: [B, K, T, C] with x, y in channels 0:2.
        probs: [B, K] mode probabilities (softmax over the K logits).
        num_keep: modes returned (K >= num_keep).
        renormalize: divide the kept scores by their sum (True, our default) or keep the raw
            K-way probabilities (False: the paper's numbers, which sum to less than 1).
    Returns:
        kept_trajs [B, num_keep, T, C], kept_probs [B, num_keep], kept_idx [B, num_keep] (long, indices
        into the K input modes).
    """
    B, K = probs.shape
    if K < num_keep:
        raise ValueError(f"cannot keep {num_keep} of {K} modes")
    order = probs.argsort(dim=-1, descending=True, stable=True)  # [B, K]
    sorted_probs = probs.gather(1, order)
    ends = trajs[:, :, -1, 0:2].float().gather(1, order[..., None].expand(-1, -1, 2))
    covers = torch.cdist(ends, ends) < threshold  # [B, K, K], row i = modes covered by mode i
    rows = torch.arange(B, device=probs.device)

    work = sorted_probs.float().clone()
    selected = torch.zeros_like(work)
    picks = []
    for _ in range(num_keep):
        cur = work.argmax(dim=-1)  # first index on ties
        picks.append(cur)
        work = work * (~covers[rows, cur]).to(work.dtype)
        selected[rows, cur] = -1.0
        work = work + selected
    pick = torch.stack(picks, dim=1)  # [B, num_keep], positions in the sorted order
    kept_idx = order.gather(1, pick)
    kept_probs = sorted_probs.gather(1, pick)
    kept_trajs = trajs.gather(1, kept_idx[:, :, None, None].expand(-1, -1, *trajs.shape[2:]))
    if renormalize:
        kept_probs = kept_probs / kept_probs.sum(-1, keepdim=True).clamp_min(torch.finfo(kept_probs.dtype).tiny)
    return kept_trajs, kept_probs, kept_idx
