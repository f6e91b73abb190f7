"""Hypothesis weights q[b, k] of the WTA family (docs/method.md §1, Table I of the paper).

`hypothesis_weights` is the only place that computes WTA-family weights. It is pure: the schedule values
(temperature, top_n, depth) are passed in, see `schedules`.
"""

from __future__ import annotations

from functools import lru_cache

import torch

Tensor = torch.Tensor

METHODS = ("wta", "rwta", "ewta", "dac", "awta")


@lru_cache(maxsize=256)
def dac_partition(num_modes: int, depth: int) -> tuple[tuple[int, ...], ...]:
    """DAC's partition P(depth) of ``range(num_modes)``: every set is halved `depth` times, recursively.

    The first half of a set of n indices gets ceil(n / 2); a singleton stays as it is. At K = 6:
    d0 {0..5}; d1 {0,1,2}{3,4,5}; d2 {0,1}{2}{3,4}{5}; d3 singletons.
    """
    if num_modes < 1 or depth < 0:
        raise ValueError(f"need num_modes >= 1 and depth >= 0, got {num_modes}, {depth}")
    sets: list[tuple[int, ...]] = [tuple(range(num_modes))]
    for _ in range(depth):
        nxt: list[tuple[int, ...]] = []
        for s in sets:
            if len(s) == 1:
                nxt.append(s)
            else:
                h = (len(s) + 1) // 2
                nxt += [s[:h], s[h:]]
        if len(nxt) == len(sets):  # all singletons: deeper levels change nothing
            break
        sets = nxt
    return tuple(sets)


def _dac_groups(num_modes: int, depth: int, device: torch.device) -> Tensor:
    """[K] long: the index of the set of `dac_partition` that holds each hypothesis."""
    groups = [0] * num_modes
    for g, s in enumerate(dac_partition(num_modes, depth)):
        for k in s:
            groups[k] = g
    return torch.tensor(groups, dtype=torch.long, device=device)


def hypothesis_weights(method: str, dist: Tensor, *, temperature: float | None = None, eps: float = 0.05,
                       top_n: int | None = None, depth: int | None = None) -> Tensor:
    """Weights of the K hypotheses of each sample, from their assignment costs.

    Args:
        method: one of ``wta``, ``rwta``, ``ewta``, ``dac``, ``awta``.
        dist: [B, K] finite per-hypothesis assignment cost (e.g. ADE in metres); it is detached here.
        temperature: aWTA's T > 0, in the units of `dist` (``inf`` gives uniform weights).
        eps: RWTA's relaxation: 1 - eps on the winner, eps / (K - 1) on every other hypothesis.
        top_n: EWTA's n: 1/n on the n smallest costs (clamped to [1, K]).
        depth: DAC's depth d of the recursive-halving partition (see `dac_partition`).

    Returns:
        q: [B, K], rows summing to 1, no gradient. dtype of `dist` (float32 at least). Ties go to the
        lowest index for WTA / RWTA / DAC (the winner) and EWTA (stable order); aWTA splits ties equally.
        aWTA at T = 1e-8 is exactly WTA unless two costs are within ~1e-6 (exp underflows to 0 exactly).
    """
    if dist.dim() != 2:
        raise ValueError(f"dist must be [B, K], got shape {tuple(dist.shape)}")
    d = dist.detach()
    if not d.is_floating_point() or d.dtype in (torch.float16, torch.bfloat16):
        d = d.float()  # weights are computed in full precision even under autocast
    B, K = d.shape

    if method == "awta":
        if temperature is None or not temperature > 0:
            raise ValueError(f"awta needs a temperature > 0, got {temperature}")
        # Shift by the row minimum first: the winner's logit is exactly 0 and the others are <= 0, so no
        # overflow at T = 1e-8 (others underflow to exactly 0 = WTA) and no NaN at any T; T = inf -> uniform.
        z = (d - d.min(dim=-1, keepdim=True).values) / temperature
        return torch.softmax(-z, dim=-1)

    if method == "ewta":
        if top_n is None:
            raise ValueError("ewta needs top_n")
        n = min(max(int(top_n), 1), K)
        order = torch.sort(d, dim=-1, stable=True).indices[:, :n]  # stable: ties to the lowest index
        return torch.zeros_like(d).scatter_(-1, order, 1.0 / n)

    winner = d.argmin(dim=-1)  # ties: first index (torch.argmin)
    if method == "wta":
        return torch.zeros_like(d).scatter_(-1, winner[:, None], 1.0)

    if method == "rwta":
        if not 0 <= eps <= 1:
            raise ValueError(f"rwta needs eps in [0, 1], got {eps}")
        if K == 1:
            return torch.ones_like(d)
        q = torch.full_like(d, eps / (K - 1))
        return q.scatter_(-1, winner[:, None], 1.0 - eps)

    if method == "dac":
        if depth is None or depth < 0:
            raise ValueError(f"dac needs depth >= 0, got {depth}")
        groups = _dac_groups(K, int(depth), d.device)  # [K]
        member = (groups[None, :] == groups[winner][:, None]).to(d.dtype)  # [B, K]: in the winner's set
        return member / member.sum(dim=-1, keepdim=True)

    raise ValueError(f"unknown method {method!r}; expected one of {METHODS}")
