"""`NonFiniteGuard`: stop training at the first non-finite loss or gradient, naming the step and the
batch's samples, before the optimizer turns every weight NaN (docs/failures.md).

Without it one absurd value in a batch makes all weights NaN after one step, the run goes on to the
end, writes NaN metrics and saves a "best" checkpoint of NaN weights. The checks cost one reduction
and one host sync per step: the loss before backward, then one norm over all gradients (before
clipping, which would hide nothing: a NaN norm clips to NaN); under DDP the loss decision is reduced
over the ranks (one more collective per step) so that all ranks stop together. Gradients are already
identical on all ranks after backward's all-reduce.
"""

from __future__ import annotations

import math

import lightning as L
import torch


class NonFiniteError(RuntimeError):
    """Training met a non-finite loss or gradient; the message names the step and the samples."""


def describe_batch(batch, limit: int = 8) -> str:
    """'scenario/track' of the first `limit` samples of a batch (and their dataset indices)."""
    sids = list(getattr(batch, "scenario_id", []) or [])
    tids = list(getattr(batch, "track_id", []) or [])
    index = getattr(batch, "sample_index", None)
    idx = index.tolist() if isinstance(index, torch.Tensor) else [None] * len(sids)
    parts = [f"{s}/{t}" + (f" (#{i})" if i is not None else "") for s, t, i in zip(sids, tids, idx)]
    more = f" and {len(parts) - limit} more" if len(parts) > limit else ""
    return ", ".join(parts[:limit]) + more if parts else "(no sample ids)"


class NonFiniteGuard(L.Callback):
    """Raise `NonFiniteError` on a non-finite training loss (before backward) or gradient (before the
    optimizer step), so no optimizer step and no checkpoint ever sees NaN / inf."""

    def __init__(self, check_gradients: bool = True) -> None:
        self.check_gradients = check_gradients
        self._batch = None
        self._where = ""

    def on_train_batch_start(self, trainer: L.Trainer, pl_module: L.LightningModule, batch, batch_idx: int) -> None:
        self._batch = batch
        self._where = f"step {trainer.global_step} (epoch {trainer.current_epoch}, batch {batch_idx})"

    def _fail(self, what: str) -> None:
        raise NonFiniteError(f"non-finite {what} at {self._where}; training stopped before the optimizer "
                             f"step, no checkpoint of this state is saved. Batch samples: "
                             f"{describe_batch(self._batch)}. Check those samples' values (an absurd "
                             "coordinate?), the learning rate and loss settings")

    def on_before_backward(self, trainer: L.Trainer, pl_module: L.LightningModule, loss: torch.Tensor) -> None:
        value = loss.detach()
        finite = bool(torch.isfinite(value).all())
        strategy = getattr(trainer, "strategy", None)
        if strategy is not None and getattr(trainer, "world_size", 1) > 1:
            # every rank stops together (a rank left alone in backward's all-reduce would hang)
            finite = bool(strategy.reduce_boolean_decision(finite, all=True))
        if not finite:
            local = value.float().mean().item()
            self._fail(f"loss ({local})" if not math.isfinite(local) else "loss (on another rank)")

    def on_before_optimizer_step(self, trainer: L.Trainer, pl_module: L.LightningModule, optimizer) -> None:
        if not self.check_gradients:
            return
        grads = [p.grad for p in pl_module.parameters() if p.grad is not None]
        if not grads:
            return
        total = torch.stack(torch._foreach_norm(grads)).float().sum()
        if not math.isfinite(float(total)):
            names = [n for n, p in pl_module.named_parameters()
                     if p.grad is not None and not bool(torch.isfinite(p.grad).all())]
            self._fail(f"gradient (in {len(names)} parameter(s), first {names[:3]})")
