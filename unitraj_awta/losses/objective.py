"""The full multi-hypothesis objective: assignment, WTA-family weights, weighted regression, scores (docs/method.md §1, §2).

    L = mean over decoder layers l of [ mean_b( reg_w * sum_k q_bk NLL_lbk + vel_w * sum_k q_bk VEL_lbk )
                                        + cls_w * reduce_b CE(logits_lb, k*_b) ]
        + dense_w * dense-future loss (MTR, when the model predicts it)

q and k* come from a detached assignment cost D[b, k] (ADE or FDE over valid steps, or the anchor distance
of vanilla MTR) through the `Weighting` method (`unitraj_awta.losses.methods`). Everything is batched over
K and over b. The objective sees plain tensors (predictions, targets, masks), never the model's or the
data's containers: the training module adapts those (`unitraj_awta.module.loss_inputs`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from unitraj_awta.losses.methods import Weighting, check_choice
from unitraj_awta.losses.regression import (
    gaussian_nll,
    gaussian_terms,
    gaussian_terms_layers,
    l2,
    mean_l2_distance,
    velocity_l1,
)
from unitraj_awta.losses.schedules import Progress

Tensor = torch.Tensor

ASSIGNS = ("ade", "fde", "anchor")
REGRESSIONS = ("nll", "l2", "squared_l2")
CLS_REDUCTIONS = ("mean", "sum")


def assignment_distance(assign: str, trajs: Tensor, target: Tensor, target_mask: Tensor,
                        target_final_idx: Tensor | None = None, anchors: Tensor | None = None) -> Tensor:
    """Detached assignment cost D of every hypothesis.

    Args:
        assign: ``ade`` (mean L2 over valid steps), ``fde`` (L2 at `target_final_idx`, the last valid
            step) or ``anchor`` (vanilla MTR: ``||g - a_k||`` with g the GT at the last valid step).
        trajs: [B, K, T, C] predictions (channels 0, 1 = positions).
        target: [B, T, >=2] ground truth (x, y, ...); target_mask: [B, T] valid steps.
        target_final_idx: [B] the last valid step (``fde`` / ``anchor`` only).
        anchors: [K, 2] or [B, K, 2] intention-point endpoints (``assign="anchor"`` only).

    Returns:
        D: [B, K] in metres; 0 for samples without a valid step (the caller gives them zero weight).
    """
    with torch.no_grad():
        mask = target_mask
        B, K, T = trajs.shape[:3]
        if assign == "ade":
            return mean_l2_distance(trajs[..., 0:2], target[:, None, :, 0:2], mask[:, None])
        if target_final_idx is None:
            raise ValueError(f"assign={assign!r} needs target_final_idx ([B], the last valid step)")
        rows = torch.arange(B, device=trajs.device)
        last = target_final_idx.long().clamp(0, T - 1)
        goal = target[rows, last, 0:2]  # [B, 2]
        if assign == "fde":
            end = trajs[rows, :, last, 0:2].detach()  # [B, K, 2]
            dist = torch.linalg.vector_norm(end - goal[:, None], dim=-1)
        elif assign == "anchor":
            if anchors is None:
                raise ValueError("assign='anchor' needs anchors ([K, 2] or [B, K, 2], the model's intention points)")
            a = anchors.detach().to(goal.dtype)
            a = a.expand(B, K, 2) if a.dim() == 2 else a
            if a.shape != (B, K, 2):
                raise ValueError(f"anchors must be [K, 2] or [B, K, 2] with K={K}, got {tuple(anchors.shape)}")
            dist = torch.linalg.vector_norm(a - goal[:, None], dim=-1)
        else:
            raise ValueError(f"assign={assign!r}; expected one of {ASSIGNS}")
        return torch.where(mask.any(-1)[:, None], dist, dist.new_zeros(()))


class MultiHypothesisLoss(nn.Module):
    """WTA / RWTA / EWTA / DAC / aWTA objective over K hypotheses. Has no parameters and no tensor state.

    The loss uses what it is given, never which model made it: velocity L1 when the trajectories have 7
    channels (vx, vy at 5, 6) and ``vel_weight > 0``; per-layer terms averaged over the decoder layers when
    several are given (the last is the final prediction); MTR's dense-future term when ``dense_future`` is
    given and ``dense_weight != 0``.

    Args:
        weighting: the WTA-family method (`unitraj_awta.losses.methods`): its schedule and its weights q.
        assign: ``ade``, ``fde`` or ``anchor`` (vanilla MTR; use with `WTA`).
        use_last: q and k* from the last decoder layer, reused for all layers (MTR_wo_anchor); False:
            each layer its own.
        regression: per-hypothesis loss weighted by q: ``nll`` (GMM NLL, docs/method.md §2), ``l2``, ``squared_l2``
            (summed over valid steps).
        reg_weight, vel_weight, cls_weight, dense_weight: weights of the parts.
        cls_reduction: ``mean`` over the batch, or ``sum`` (the MTR/UniTraj quirk, docs/method.md §2).

    Samples without any valid future step get zero weight: they add nothing to the value or the gradient,
    and the batch means are over the samples with a valid future (the same as ``mean_b`` when all are).
    """

    def __init__(self, weighting: Weighting, assign: str = "ade", use_last: bool = True, regression: str = "nll",
                 reg_weight: float = 1.0, vel_weight: float = 0.5, cls_weight: float = 1.0,
                 cls_reduction: str = "mean", dense_weight: float = 1.0) -> None:
        super().__init__()
        if not isinstance(weighting, Weighting):
            raise TypeError(f"weighting must be a unitraj_awta.losses.methods.Weighting, got {type(weighting).__name__}")
        check_choice("assign", assign, ASSIGNS)
        check_choice("regression", regression, REGRESSIONS)
        check_choice("cls_reduction", cls_reduction, CLS_REDUCTIONS)
        self.weighting = weighting
        self.assign, self.use_last, self.regression = assign, bool(use_last), regression
        self.reg_weight, self.vel_weight = float(reg_weight), float(vel_weight)
        self.cls_weight, self.cls_reduction, self.dense_weight = float(cls_weight), cls_reduction, float(dense_weight)

    def extra_repr(self) -> str:
        return f"weighting={self.weighting!r}, assign={self.assign}, regression={self.regression}"

    def _terms(self, layers: list[Tensor], target: Tensor, mask: Tensor, velocity: bool,
               distance: bool) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """Per-hypothesis regression [L, B, K], velocity L1 [L, B, K] (or None) and, when `distance` and the
        fused NLL runs, the detached ADE numerator [L, B, K]; layers: L x [B, K, T, C], target [B, 1, T, 4].
        All layers in one call of the fused kernel (they share target and mask)."""
        if self.regression == "nll":
            return gaussian_terms_layers(layers, target, mask, velocity=velocity, distance=distance)
        squared = self.regression == "squared_l2"
        reg = torch.stack([l2(t, target, mask, squared=squared) for t in layers])
        vel = torch.stack([velocity_l1(t[..., 5:7], target[..., 2:4], mask) for t in layers]) if velocity else None
        return reg, vel, None

    def forward(self, trajs: Tensor | Sequence[Tensor], logits: Tensor | Sequence[Tensor], target: Tensor,
                target_mask: Tensor, target_final_idx: Tensor | None = None, progress: Progress | None = None, *,
                anchors: Tensor | None = None, dense_future: Tensor | None = None,
                agent_future: Tensor | None = None, agent_future_mask: Tensor | None = None,
                ) -> tuple[Tensor, dict]:
        """Loss of the hypotheses against the ground truth at training `progress` (needed by a method with
        a schedule: aWTA, EWTA, DAC).

        Args:
            trajs: [B, K, T, C] hypotheses (C >= 5: mu_x, mu_y, log_sigma_x, log_sigma_y, rho[, vx, vy]),
                or one such tensor per decoder layer, the last being the final prediction.
            logits: [B, K] scores, or one per decoder layer (as many as `trajs`).
            target: [B, T, >=2] ground truth (x, y[, vx, vy]); target_mask: [B, T] valid steps.
            target_final_idx: [B] last valid step (``assign=fde`` / ``anchor``).
            anchors: [K, 2] or [B, K, 2] intention-point endpoints (``assign=anchor``).
            dense_future: [B, N, T, C] MTR's dense-future prediction of all agents, with agent_future
                [B, N, T, >=4] (x, y, vx, vy) and agent_future_mask [B, N, T].

        Returns:
            (scalar loss, parts) with parts ``loss``, ``reg``, ``cls``, ``vel`` / ``dense`` (when used),
            ``schedule`` (the method's schedule values, e.g. ``{"temperature": 8.3}``),
            ``effective_hypotheses`` (exp of the entropy of the winner histogram) and ``winner_hist``
            ([K] winner counts). ``reg``, ``cls``, ``vel``, ``dense`` are unweighted and averaged over
            layers, so ``loss = reg_w*reg + vel_w*vel + cls_w*cls + dense_w*dense``.
        """
        layer_trajs = [trajs] if isinstance(trajs, Tensor) else list(trajs)
        layer_logits = [logits] if isinstance(logits, Tensor) else list(logits)
        if len(layer_trajs) != len(layer_logits):
            raise ValueError(f"{len(layer_trajs)} layers of trajs but {len(layer_logits)} of logits")
        B, K, T, C = layer_trajs[-1].shape
        sched = self.weighting.schedule_values(progress, K)

        target_f = target.float()
        tgt, tmask = target_f[:, None], target_mask.bool()[:, None]  # [B, 1, T, 4], [B, 1, T]
        steps = tmask.sum(dim=-1)  # [B, 1] valid steps
        valid = steps[:, 0] > 0  # [B]: samples without a valid step get zero weight
        n_valid = valid.sum().clamp_min(1).to(target_f.dtype)
        count = steps.clamp_min(1).to(target_f.dtype)
        use_vel = C >= 7 and self.vel_weight > 0 and target_f.shape[-1] >= 4

        def valid_sum(x: Tensor) -> Tensor:  # [L, B] -> scalar sum over the layers and the valid samples
            return torch.where(valid, x, x.new_zeros(())).sum()

        # all layers in one batched computation; q and k* from the last layer (use_last) or each its own
        n_layers = len(layer_trajs)
        trajs_l = [t.float() for t in layer_trajs]
        fused_ade = self.assign == "ade" and self.regression == "nll"
        reg_k, vel_k, l2_sum = self._terms(trajs_l, tgt, tmask, use_vel, fused_ade)  # [L, B, K]
        q_layers = [n_layers - 1] if self.use_last else list(range(n_layers))
        if l2_sum is not None:  # ADE from the fused pass (same value as assignment_distance("ade"))
            dist = l2_sum[q_layers] / count
        else:
            dist = torch.stack([assignment_distance(self.assign, trajs_l[i], target, target_mask, target_final_idx,
                                                    anchors) for i in q_layers])
        n_q = len(q_layers)
        q = self.weighting.weights(dist.reshape(n_q * B, K), sched).view(n_q, B, K)
        winner = dist.argmin(dim=-1)  # [n_q, B] k*: ties to the first index
        last_winner = winner[-1]
        reg = valid_sum((q * reg_k).sum(dim=-1)) / n_valid
        vel = valid_sum((q * vel_k).sum(dim=-1)) / n_valid if vel_k is not None else reg.new_zeros(())
        stacked_logits = torch.stack([lg.float() for lg in layer_logits])  # [L, B, K]
        ce = F.cross_entropy(stacked_logits.reshape(n_layers * B, K), winner.expand(n_layers, B).reshape(-1),
                             reduction="none").view(n_layers, B)
        cls = valid_sum(ce) / (n_valid if self.cls_reduction == "mean" else 1.0)
        reg, cls, vel = reg / n_layers, cls / n_layers, vel / n_layers
        loss = self.reg_weight * reg + self.cls_weight * cls
        parts: dict = {"reg": reg.detach(), "cls": cls.detach()}
        if use_vel:
            loss = loss + self.vel_weight * vel
            parts["vel"] = vel.detach()
        if dense_future is not None and self.dense_weight != 0:
            if agent_future is None or agent_future_mask is None:
                raise ValueError("dense_future needs agent_future and agent_future_mask (or dense_weight=0)")
            dense = dense_future_loss(dense_future, agent_future, agent_future_mask)
            loss = loss + self.dense_weight * dense
            parts["dense"] = dense.detach()

        # winners of the last layer over the valid samples (scatter, not boolean indexing: no device sync)
        hist = torch.zeros(K, dtype=torch.long, device=valid.device).scatter_add_(0, last_winner, valid.long())
        parts["schedule"] = sched
        parts["effective_hypotheses"] = effective_hypotheses(hist)
        parts["winner_hist"] = hist
        parts["loss"] = loss.detach()
        return loss, parts


def dense_future_loss(dense_future: Tensor, agent_future: Tensor, agent_future_mask: Tensor) -> Tensor:
    """MTR's single-mode dense-future loss over all agents (docs/method.md §2), unchanged by aWTA.

    Per agent: GMM NLL (+ velocity L1 when C >= 7, weight 1) summed over its valid future steps; averaged
    over the agents with any valid future step (denominator >= 1); mean over the batch.

    Args:
        dense_future: [B, N, T, C] with C = 5 or 7.
        agent_future: [B, N, T, 4] (x, y, vx, vy); agent_future_mask: [B, N, T].

    Returns:
        scalar.
    """
    df = dense_future.float()
    fut, fmask = agent_future.float(), agent_future_mask.bool()
    if df.shape[-1] >= 7 and fut.shape[-1] >= 4:
        nll, vel, _ = gaussian_terms(df, fut, fmask, velocity=True)
        assert vel is not None  # velocity=True
        per_agent = nll + vel  # [B, N]
    else:
        per_agent = gaussian_nll(df, fut, fmask)
    has_future = fmask.any(dim=-1)  # [B, N]
    per_sample = torch.where(has_future, per_agent, per_agent.new_zeros(())).sum(dim=-1)
    return (per_sample / has_future.sum(dim=-1).clamp_min(1)).mean()


def effective_hypotheses(winner_hist: Tensor) -> Tensor:
    """exp(entropy) of a [K] histogram of winners: 1 when one hypothesis wins all, K when all win equally
    often; 0 for an empty histogram. A 0-dim float tensor (no host sync)."""
    total = winner_hist.sum()
    p = winner_hist.double() / total.clamp_min(1)
    entropy = -(p * torch.log(p.clamp_min(1e-300))).sum()  # 0 * log(tiny) = 0 for empty bins
    return torch.where(total > 0, torch.exp(entropy), entropy.new_zeros(())).float()
