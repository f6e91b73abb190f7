"""The full multi-hypothesis objective: assignment, WTA-family weights, weighted regression, scores (docs/method.md §1, §2).

    L = mean over decoder layers l of [ mean_b( reg_w * sum_k q_bk NLL_lbk + vel_w * sum_k q_bk VEL_lbk )
                                        + cls_w * reduce_b CE(logits_lb, k*_b) ]
        + dense_w * dense-future loss (MTR, when the model predicts it)

q and k* come from a detached assignment cost D[b, k] (ADE or FDE over valid steps, or the anchor distance
of vanilla MTR) through `hypothesis_weights`. Everything is batched over K and over b.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from unitraj_awta.data.batch import Batch
from unitraj_awta.losses import schedules
from unitraj_awta.losses.regression import (
    gaussian_nll,
    gaussian_terms,
    gaussian_terms_layers,
    l2,
    mean_l2_distance,
    velocity_l1,
)
from unitraj_awta.losses.schedules import Progress
from unitraj_awta.losses.weighting import METHODS, hypothesis_weights
from unitraj_awta.models.prediction import Prediction

Tensor = torch.Tensor

ASSIGNS = ("ade", "fde", "anchor")
REGRESSIONS = ("nll", "l2", "squared_l2")
CLS_REDUCTIONS = ("mean", "sum")


def _check(name: str, value: str, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r}; expected one of {tuple(allowed)}")


def assignment_distance(assign: str, trajs: Tensor, batch: Batch, anchors: Tensor | None = None) -> Tensor:
    """Detached assignment cost D of every hypothesis.

    Args:
        assign: ``ade`` (mean L2 over valid steps), ``fde`` (L2 at ``target_final_idx``, the last valid
            step) or ``anchor`` (vanilla MTR: ``||g - a_k||`` with g the GT at the last valid step).
        trajs: [B, K, T, C] predictions (channels 0, 1 = positions).
        batch: targets, ``target: [B, T, 4]``, ``target_mask: [B, T]``, ``target_final_idx: [B]``.
        anchors: [K, 2] or [B, K, 2] intention-point endpoints (``assign="anchor"`` only).

    Returns:
        D: [B, K] in metres; 0 for samples without a valid step (the caller gives them zero weight).
    """
    with torch.no_grad():
        target, mask = batch.target, batch.target_mask
        B, K, T = trajs.shape[:3]
        if assign == "ade":
            return mean_l2_distance(trajs[..., 0:2], target[:, None, :, 0:2], mask[:, None])
        rows = torch.arange(B, device=trajs.device)
        last = batch.target_final_idx.long().clamp(0, T - 1)
        goal = target[rows, last, 0:2]  # [B, 2]
        if assign == "fde":
            end = trajs[rows, :, last, 0:2].detach()  # [B, K, 2]
            dist = torch.linalg.vector_norm(end - goal[:, None], dim=-1)
        elif assign == "anchor":
            if anchors is None:
                raise ValueError("assign='anchor' needs Prediction.anchors ([K, 2] or [B, K, 2])")
            a = anchors.detach().to(goal.dtype)
            a = a.expand(B, K, 2) if a.dim() == 2 else a
            if a.shape != (B, K, 2):
                raise ValueError(f"anchors must be [K, 2] or [B, K, 2] with K={K}, got {tuple(anchors.shape)}")
            dist = torch.linalg.vector_norm(a - goal[:, None], dim=-1)
        else:
            raise ValueError(f"assign={assign!r}; expected one of {ASSIGNS}")
        return torch.where(mask.any(-1)[:, None], dist, dist.new_zeros(()))


class MultiHypothesisLoss(nn.Module):
    """WTA / RWTA / EWTA / DAC / aWTA objective over a `Prediction`. Has no parameters and no state.

    The loss uses what the Prediction holds, never which model made it: velocity L1 when ``trajs`` has 7
    channels (vx, vy at 5, 6) and ``vel_weight > 0``; per-layer terms averaged over ``layer_trajs`` /
    ``layer_logits`` when present (then ``trajs``/``logits`` are taken to be their last entries); MTR's
    dense-future term when ``dense_future`` is present and ``dense_weight != 0``.

    Args:
        method: ``wta``, ``rwta``, ``ewta``, ``dac`` or ``awta``.
        T0, rho, schedule, schedule_unit, T_min, linear_end: aWTA temperature ``max(T0 * rho**t, T_min)``
            (``exp``) or ``max(T0 * (1 - t / linear_end), T_min)`` (``linear``), t in ``schedule_unit``
            (``epoch`` = completed epochs as the official code, ``fractional_epoch``, ``step``).
            T0 is in the units of the assignment distance (metres of ADE / FDE).
        eps: RWTA's epsilon.
        stage_epochs: EWTA / DAC stage length in ``schedule_unit``; None splits ``Progress.max_epochs``
            evenly into the stages (EWTA: K, K//2, .., 1; DAC: depths 0 .. ceil(log2 K)).
        assign: ``ade``, ``fde`` or ``anchor`` (vanilla MTR; use with ``method="wta"``).
        use_last: q and k* from the last decoder layer, reused for all layers (MTR_wo_anchor); False:
            each layer its own.
        regression: per-hypothesis loss weighted by q: ``nll`` (GMM NLL, docs/method.md §2), ``l2``, ``squared_l2``
            (summed over valid steps).
        reg_weight, vel_weight, cls_weight, dense_weight: weights of the parts.
        cls_reduction: ``mean`` over the batch, or ``sum`` (the MTR/UniTraj quirk, docs/method.md §2).

    Samples without any valid future step get zero weight: they add nothing to the value or the gradient,
    and the batch means are over the samples with a valid future (the same as ``mean_b`` when all are).
    """

    def __init__(self, method: str = "awta", T0: float = 10.0, rho: float = 0.834, schedule: str = "exp",
                 schedule_unit: str = "epoch", T_min: float = 1e-8, linear_end: float = 100.0,
                 eps: float = 0.05, stage_epochs: float | None = None, assign: str = "ade",
                 use_last: bool = True, regression: str = "nll", reg_weight: float = 1.0,
                 vel_weight: float = 0.5, cls_weight: float = 1.0, cls_reduction: str = "mean",
                 dense_weight: float = 1.0) -> None:
        super().__init__()
        _check("method", method, METHODS)
        _check("schedule", schedule, schedules.SCHEDULES)
        _check("schedule_unit", schedule_unit, schedules.UNITS)
        _check("assign", assign, ASSIGNS)
        _check("regression", regression, REGRESSIONS)
        _check("cls_reduction", cls_reduction, CLS_REDUCTIONS)
        if method == "awta":  # fail at construction, not at the first step
            schedules.temperature(Progress(0, 0), T0=T0, rho=rho, schedule=schedule, T_min=T_min,
                                  linear_end=linear_end)
        self.method, self.T0, self.rho, self.schedule = method, float(T0), float(rho), schedule
        self.schedule_unit, self.T_min, self.linear_end = schedule_unit, float(T_min), float(linear_end)
        self.eps = float(eps)
        self.stage_epochs = None if stage_epochs is None else float(stage_epochs)
        self.assign, self.use_last, self.regression = assign, bool(use_last), regression
        self.reg_weight, self.vel_weight = float(reg_weight), float(vel_weight)
        self.cls_weight, self.cls_reduction, self.dense_weight = float(cls_weight), cls_reduction, float(dense_weight)

    def extra_repr(self) -> str:
        sched = {"awta": f", T0={self.T0}, rho={self.rho}, schedule={self.schedule}/{self.schedule_unit}",
                 "rwta": f", eps={self.eps}"}.get(self.method, "")
        if self.method in ("ewta", "dac"):
            sched = f", stage_epochs={self.stage_epochs}, unit={self.schedule_unit}"
        return f"method={self.method}{sched}, assign={self.assign}, regression={self.regression}"

    def schedule_values(self, progress: Progress | None, num_modes: int) -> dict[str, float | int]:
        """The schedule values of this method at `progress`: ``temperature``, ``top_n`` or ``depth``."""
        if self.method in ("wta", "rwta"):
            return {}
        if progress is None:
            raise ValueError(f"method {self.method!r} has a schedule and needs a Progress")
        unit = self.schedule_unit
        if self.method == "awta":
            return {"temperature": schedules.temperature(
                progress, T0=self.T0, rho=self.rho, schedule=self.schedule, unit=unit, T_min=self.T_min,
                linear_end=self.linear_end)}
        if self.method == "ewta":
            return {"top_n": schedules.ewta_top_n(progress, num_modes, stage_epochs=self.stage_epochs, unit=unit)}
        return {"depth": schedules.dac_depth(progress, num_modes, stage_epochs=self.stage_epochs, unit=unit)}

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

    def forward(self, pred: Prediction, batch: Batch,
                progress: Progress | None = None) -> tuple[Tensor, dict[str, Tensor | float]]:
        """Loss of `pred` against ``batch.target`` at training `progress` (needed by aWTA / EWTA / DAC).

        Returns:
            (scalar loss, parts) with parts ``loss``, ``reg``, ``cls``, ``vel`` / ``dense`` (when used),
            ``temperature`` / ``top_n`` / ``depth`` (per method), ``effective_hypotheses``
            (exp of the entropy of the winner histogram) and ``winner_hist`` ([K] winner counts).
            ``reg``, ``cls``, ``vel``, ``dense`` are unweighted and averaged over layers, so
            ``loss = reg_w*reg + vel_w*vel + cls_w*cls + dense_w*dense``.
        """
        layer_trajs = list(pred.layer_trajs) if pred.layer_trajs else [pred.trajs]
        layer_logits = list(pred.layer_logits) if pred.layer_logits else [pred.logits]
        if len(layer_trajs) != len(layer_logits):
            raise ValueError(f"{len(layer_trajs)} layers of trajs but {len(layer_logits)} of logits")
        B, K, T, C = layer_trajs[-1].shape
        sched = self.schedule_values(progress, K)

        target = batch.target.float()
        tgt, tmask = target[:, None], batch.target_mask.bool()[:, None]  # [B, 1, T, 4], [B, 1, T]
        steps = tmask.sum(dim=-1)  # [B, 1] valid steps
        valid = steps[:, 0] > 0  # [B]: samples without a valid step get zero weight
        n_valid = valid.sum().clamp_min(1).to(target.dtype)
        count = steps.clamp_min(1).to(target.dtype)
        use_vel = C >= 7 and self.vel_weight > 0 and target.shape[-1] >= 4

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
            dist = torch.stack([assignment_distance(self.assign, trajs_l[i], batch, pred.anchors) for i in q_layers])
        n_q = len(q_layers)
        q = hypothesis_weights(self.method, dist.reshape(n_q * B, K), temperature=sched.get("temperature"),
                               eps=self.eps, top_n=sched.get("top_n"), depth=sched.get("depth")).view(n_q, B, K)
        winner = dist.argmin(dim=-1)  # [n_q, B] k*: ties to the first index
        last_winner = winner[-1]
        reg = valid_sum((q * reg_k).sum(dim=-1)) / n_valid
        vel = valid_sum((q * vel_k).sum(dim=-1)) / n_valid if vel_k is not None else reg.new_zeros(())
        logits = torch.stack([lg.float() for lg in layer_logits])  # [L, B, K]
        ce = F.cross_entropy(logits.reshape(n_layers * B, K), winner.expand(n_layers, B).reshape(-1),
                             reduction="none").view(n_layers, B)
        cls = valid_sum(ce) / (n_valid if self.cls_reduction == "mean" else 1.0)
        reg, cls, vel = reg / n_layers, cls / n_layers, vel / n_layers
        loss = self.reg_weight * reg + self.cls_weight * cls
        parts: dict[str, Tensor | float] = {"reg": reg.detach(), "cls": cls.detach()}
        if use_vel:
            loss = loss + self.vel_weight * vel
            parts["vel"] = vel.detach()
        if pred.dense_future is not None and self.dense_weight != 0:
            dense = dense_future_loss(pred.dense_future, batch)
            loss = loss + self.dense_weight * dense
            parts["dense"] = dense.detach()

        # winners of the last layer over the valid samples (scatter, not boolean indexing: no device sync)
        hist = torch.zeros(K, dtype=torch.long, device=valid.device).scatter_add_(0, last_winner, valid.long())
        parts.update(sched)
        parts["effective_hypotheses"] = effective_hypotheses(hist)
        parts["winner_hist"] = hist
        parts["loss"] = loss.detach()
        return loss, parts


def dense_future_loss(dense_future: Tensor, batch: Batch) -> Tensor:
    """MTR's single-mode dense-future loss over all agents (docs/method.md §2), unchanged by aWTA.

    Per agent: GMM NLL (+ velocity L1 when C >= 7, weight 1) summed over its valid future steps; averaged
    over the agents with any valid future step (denominator >= 1); mean over the batch.

    Args:
        dense_future: [B, N, T, C] with C = 5 or 7.
        batch: ``agent_future: [B, N, T, 4]`` (x, y, vx, vy), ``agent_future_mask: [B, N, T]``.

    Returns:
        scalar.
    """
    df = dense_future.float()
    fut, fmask = batch.agent_future.float(), batch.agent_future_mask.bool()
    if df.shape[-1] >= 7 and fut.shape[-1] >= 4:
        nll, vel, _ = gaussian_terms(df, fut, fmask, velocity=True)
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
