"""`ForecastModule`: the LightningModule that trains a forecasting model with a WTA-family objective.

It owns no data and no loop: Lightning runs the loop, DDP, precision and checkpointing; the model
(`cfg.model`, with its optimizer / schedule nested in it) and the objective (`cfg.loss`, with its
WTA-family method under ``loss.weighting``) are `_target_`-instantiated from the composed config. The objective
takes plain tensors; `loss_inputs` adapts a `Batch` and a `Prediction` to them. The method's schedule values
(temperature, EWTA's n, DAC's depth, ...) are computed from the trainer's progress at every step, so a
resumed run is exact; the method reports them and this module logs whatever it reports.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time
from collections.abc import Callable, Mapping, Sized
from pathlib import Path
from typing import Any, cast

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from lightning.pytorch.trainer.states import TrainerFn
from lightning.pytorch.utilities.types import OptimizerLRScheduler
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DistributedSampler, RandomSampler
from torchmetrics import MeanMetric, Metric

from unitraj_awta.atomic_io import write_json_atomic
from unitraj_awta.checkpoints import verify_checkpoint
from unitraj_awta.config_checks import check_module_config
from unitraj_awta.data.batch import Batch
from unitraj_awta.history import HistoryLogger
from unitraj_awta.losses.hydra_config import build_objective
from unitraj_awta.losses.objective import assignment_distance, effective_hypotheses
from unitraj_awta.losses.schedules import Progress
from unitraj_awta.metrics import ForecastEvaluator
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.optim import configure_optimization, split_model_config

Tensor = torch.Tensor

LOSS_PART_KEYS = ("reg", "cls", "vel", "dense")
#: checkpoint key of the loss method's measured state (aWTA's T0=auto); older checkpoints: "auto_temperature"
WEIGHTING_STATE_KEY = "loss_weighting"


def loss_inputs(pred: Prediction, batch: Batch) -> dict[str, Any]:
    """The `MultiHypothesisLoss` arguments of a prediction on a batch, as plain tensors.

    ``trajs`` / ``logits``: one [B, K, T, C] / [B, K] per decoder layer (the last = the final prediction);
    ``target`` [B, T, 4], ``target_mask`` [B, T], ``target_final_idx`` [B]; ``anchors`` [K, 2] or
    [B, K, 2] or None; ``dense_future`` [B, N, T, C] or None with ``agent_future`` [B, N, T, 4] and
    ``agent_future_mask`` [B, N, T].
    """
    return {"trajs": list(pred.layer_trajs) if pred.layer_trajs else [pred.trajs],
            "logits": list(pred.layer_logits) if pred.layer_logits else [pred.logits],
            "target": batch.target, "target_mask": batch.target_mask, "target_final_idx": batch.target_final_idx,
            "anchors": pred.anchors, "dense_future": pred.dense_future, "agent_future": batch.agent_future,
            "agent_future_mask": batch.agent_future_mask}


def _plain(cfg: Any) -> Any:
    """DictConfig -> plain resolved containers (what a weights_only checkpoint can hold)."""
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def derived_seed(*parts: int) -> int:
    """A 32-bit seed from integers (base seed, rank, epoch, batch...)."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


def seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class WinnerHistogram(Metric):
    """[K] counts of the winning hypothesis over an epoch, summed across processes."""

    full_state_update = False
    counts: Tensor  # [K] long (a metric state; empty until the first update)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        # K is known at the first update; every process sees the same model, hence the same K
        self.add_state("counts", default=torch.zeros(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, hist: Tensor) -> None:
        hist = hist.detach().long()
        if self.counts.numel() == 0:
            self.counts = torch.zeros_like(hist)
        self.counts += hist

    def compute(self) -> Tensor:
        return self.counts


class ForecastModule(L.LightningModule):
    """Model + multi-hypothesis objective + optimizer from config.

    Args:
        model: config of the model (``_target_`` ...); forward(Batch) -> Prediction, select_modes(pred, k).
            Its optimisation keys (``optimizer``, ``scheduler``, ``scheduler_interval``, ``gradient_clip_val``:
            conf/model/optim/) are split off into `optim` (`unitraj_awta.optim.split_model_config`).
        loss: config of a `MultiHypothesisLoss` (conf/loss: its settings, ``method`` and ``weighting``).
        optim: optimisation settings given apart from the model's (they win over the model's):
            ``{optimizer: {_target_...}, scheduler: {_target_...} | None, scheduler_interval: epoch|step,
            gradient_clip_val}``; the optimizer is called with the parameters, the scheduler with it.
        num_modes: hypotheses kept by ``model.select_modes`` for the metrics (6).
        miss_threshold: metres.
        breakdowns: validation metrics also per object type / trajectory type / Kalman bucket.
        seed: base seed of the per-epoch shuffling and per-step reseeding.
        data: the data config of the run, kept in the checkpoint for evaluate.py and plots (unused here).
    """

    def __init__(self, model: Mapping, loss: Mapping, optim: Mapping | None = None, num_modes: int = 6,
                 miss_threshold: float = 2.0, breakdowns: bool = False, seed: int = 0,
                 data: Mapping | None = None) -> None:
        super().__init__()
        model, nested_optim = split_model_config(model)
        loss, optim, data = _plain(loss), {**nested_optim, **(_plain(optim) or {})}, _plain(data)
        check_module_config(model, loss, optim, num_modes)  # names the key of a value that cannot train
        # plain containers only, so checkpoints load with weights_only=True
        self.save_hyperparameters({"model": model, "loss": loss, "optim": optim, "num_modes": num_modes,
                                   "miss_threshold": miss_threshold, "breakdowns": breakdowns, "seed": seed,
                                   "data": data})
        self.model = instantiate(model)
        # the method's measured state (aWTA's loss.T0=auto / cool_by) goes into this module's checkpoints
        self.loss_fn = build_objective(loss)
        self.evaluator = ForecastEvaluator(num_modes, miss_threshold, breakdowns)
        self.val_loss = MeanMetric()
        self.train_loss = MeanMetric()
        self.winners = WinnerHistogram()
        #: overall (and breakdown) metrics of the last validation epoch, float64 values, synced across ranks
        self.last_val_metrics: dict[str, float] = {}
        #: the history.csv row of the epoch just validated: val metrics, epoch, global_step, train_loss, lr,
        #: train_epoch_s and the method's schedule values (handed to the `HistoryLogger`s of the trainer)
        self.epoch_record: dict[str, float] = {}
        self._schedule: dict[str, float] = {}
        self._lr = float("nan")
        self._epoch_start = float("nan")  # perf_counter() when this training epoch began
        self._train_epoch_s = float("nan")  # wall time of the training batches of the epoch just validated

    @classmethod
    def from_config(cls, cfg: DictConfig) -> ForecastModule:
        """Build from a composed ``train.yaml`` config."""
        return cls(model=cfg.model, loss=cfg.loss, data=cfg.data, seed=int(cfg.seed), **_plain(cfg.module))

    # ---------------------------------------------------------------- progress handed to the schedules
    def progress(self, batch_idx: int = 0) -> Progress:
        """Where training is: completed epochs, optimizer steps, fraction of this epoch, planned epochs."""
        trainer = self._trainer
        if trainer is None:
            return Progress(epoch=0, step=0)
        n = trainer.num_training_batches
        fraction = batch_idx / n if isinstance(n, (int, float)) and math.isfinite(n) and n > 0 else 0.0
        max_epochs = trainer.max_epochs if trainer.max_epochs is not None and trainer.max_epochs > 0 else None
        return Progress(epoch=self.current_epoch, step=self.global_step, epoch_fraction=fraction,
                        max_epochs=max_epochs)

    def setup(self, stage: str) -> None:
        # ddp_spawn on CPU hands the module to its processes in shared memory; Lightning un-shares the
        # parameters and buffers but not metric states, which every process would then add into at once.
        # reset() gives each process fresh state tensors of its own.
        for m in self.modules():
            if isinstance(m, Metric):
                m.reset()

    # ---------------------------------------------------------------- training
    def forward(self, batch: Batch):
        return self.model(batch)

    # Randomness is re-derived from (seed, rank, epoch, batch) instead of flowing on from earlier draws,
    # so a run resumed from a checkpoint shuffles and drops out exactly as the uninterrupted run.
    def on_train_epoch_start(self) -> None:
        self._epoch_start = time.perf_counter()
        sampler = getattr(self.trainer.train_dataloader, "sampler", None)
        if isinstance(sampler, RandomSampler):  # DistributedSampler shuffles by (seed, epoch) itself
            sampler.generator = torch.Generator().manual_seed(derived_seed(self.hparams["seed"], self.current_epoch))

    def on_train_batch_start(self, batch: Batch, batch_idx: int) -> None:
        seed_all(derived_seed(self.hparams["seed"], self.global_rank, self.current_epoch, batch_idx))

    # ---------------------------------------------------------------- the objective on Batch / Prediction
    def objective(self, pred: Prediction, batch: Batch, progress: Progress | None) -> tuple[Tensor, dict[str, Any]]:
        """``loss_fn`` on `pred` against `batch` at `progress`: (scalar loss, parts)."""
        return self.loss_fn(**loss_inputs(pred, batch), progress=progress)

    # ---------------------------------------------------------------- values the method measures (T0=auto)
    def on_train_start(self) -> None:
        steps = self.trainer.estimated_stepping_batches
        max_steps = int(steps) if isinstance(steps, (int, float)) and math.isfinite(steps) else None
        self.loss_fn.weighting.start(dataclasses.replace(self.progress(), max_steps=max_steps))

    def _observe(self, pred: Prediction, batch: Batch) -> None:
        """Hands the batch's hypothesis ADE to a method that measures it (aWTA's T0=auto), before the loss."""
        weighting = self.loss_fn.weighting
        if not weighting.observing:
            return
        ade = assignment_distance("ade", pred.trajs.detach().float(), batch.target, batch.target_mask)  # [B, K]
        logged = weighting.observe(ade, batch.target_mask.bool().any(-1),
                                   lambda t: self.trainer.strategy.reduce(t, reduce_op="sum"))
        for key, value in logged.items():
            self.log(f"train/{key}", value, on_step=True, on_epoch=False, batch_size=batch.batch_size)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        state = self.loss_fn.weighting.state_dict()
        if state:
            checkpoint[WEIGHTING_STATE_KEY] = state

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        state = checkpoint.get(WEIGHTING_STATE_KEY, checkpoint.get("auto_temperature"))
        if state is not None:
            self.loss_fn.weighting.load_state_dict(state)

    def training_step(self, batch: Batch, batch_idx: int) -> Tensor:
        pred = self.model(batch)
        self._observe(pred, batch)
        loss, parts = self.objective(pred, batch, self.progress(batch_idx))
        B = batch.batch_size
        self.log("train/loss", loss.detach(), on_step=True, on_epoch=True, prog_bar=True, batch_size=B)
        for key in LOSS_PART_KEYS:
            if key in parts:
                self.log(f"train/{key}", parts[key], on_step=True, on_epoch=True, batch_size=B)
        for key, value in parts["schedule"].items():  # whatever the method reports (temperature, top_n, ...)
            self._schedule[key] = float(value)
            self.log(f"train/{key}", float(value), on_step=True, on_epoch=False, batch_size=B)
        self.log("train/effective_hypotheses", parts["effective_hypotheses"], on_step=True, on_epoch=False,
                 batch_size=B)
        self._lr = self.current_lr()  # the lr of this step (epoch schedulers step before validation)
        self.log("train/lr", self._lr, on_step=True, on_epoch=False, batch_size=B)
        self.winners.update(parts["winner_hist"])
        self.train_loss.update(loss.detach())
        return loss

    def current_lr(self) -> float:
        return float(self.trainer.optimizers[0].param_groups[0]["lr"])

    def on_train_epoch_end(self) -> None:
        hist = self.winners.compute()  # collective under DDP: every rank calls it
        self.winners.reset()
        self.train_loss.reset()
        if hist.numel() == 0 or int(hist.sum()) == 0:
            return
        # values already reduced over all processes: log them from rank 0 only
        self.log("train/effective_hypotheses_epoch", effective_hypotheses(hist), rank_zero_only=True)
        shares = hist.double() / hist.sum()
        for k, share in enumerate(shares.tolist()):
            self.log(f"train/winner_share/{k:02d}", share, rank_zero_only=True)

    # ---------------------------------------------------------------- validation
    def kept_rows(self, batch_idx: int, batch_size: int, dataloader_idx: int = 0) -> Tensor:
        """[B] bool: False for the samples a DistributedSampler repeats to even out the ranks.

        DistributedSampler (and Lightning's wrappers) give rank r the global positions r, r + W, r + 2W, ...
        of a list padded with repeats beyond len(dataset); those positions are the repeats.
        """
        keep = torch.ones(batch_size, dtype=torch.bool, device=self.device)
        loaders = self.trainer.val_dataloaders
        loader = loaders[dataloader_idx] if isinstance(loaders, (list, tuple)) else loaders
        sampler = getattr(loader, "sampler", None)
        loader_batch_size = getattr(loader, "batch_size", None)
        if not isinstance(sampler, DistributedSampler) or loader_batch_size is None:
            return keep
        local = batch_idx * loader_batch_size + torch.arange(batch_size, device=self.device)
        return sampler.rank + sampler.num_replicas * local < len(cast(Sized, sampler.dataset))

    def on_validation_epoch_start(self) -> None:
        if self.trainer.state.fn == TrainerFn.FITTING and not self.trainer.sanity_checking:
            self._train_epoch_s = time.perf_counter() - self._epoch_start

    def validation_step(self, batch: Batch, batch_idx: int) -> dict[str, Any]:
        pred = self.model(batch)
        keep = self.kept_rows(batch_idx, batch.batch_size)
        if self.trainer.state.fn == TrainerFn.FITTING:
            loss, _ = self.objective(pred, batch, self.progress())
            self.val_loss.update(loss.detach(), weight=keep.sum().to(loss.dtype))
        sel = self.model.select_modes(pred, k=self.hparams["num_modes"])
        trajs = sel.trajs[..., 0:2].float()
        probs = sel.probabilities().float()
        values = self.evaluator.update(trajs, probs, batch, keep)
        return {"trajs": trajs.detach(), "probs": probs.detach(), "keep": keep, "values": values}

    def on_validation_epoch_end(self) -> None:
        results = self.evaluator.compute()  # reduced over processes (sums and counts)
        self.evaluator.reset()
        if self.trainer.state.fn == TrainerFn.FITTING:
            results["loss"] = float(self.val_loss.compute()) if self.val_loss.update_count else float("nan")
            self.val_loss.reset()
        self.last_val_metrics = results
        for key, value in results.items():
            # identical on every rank already; every rank logs so that ModelCheckpoint sees the monitor
            self.log(f"val/{key}", value, sync_dist=False)
        if self.trainer.state.fn == TrainerFn.FITTING and not self.trainer.sanity_checking:
            self._log_epoch_record(results)

    def _log_epoch_record(self, results: Mapping[str, float]) -> None:
        """One history row for the epoch just validated, to the trainer's `HistoryLogger`s (rank zero)."""
        train_loss = float(self.train_loss.compute()) if self.train_loss.update_count else float("nan")
        self.epoch_record = {**{k: v for k, v in results.items() if "/" not in k},
                             "epoch": int(self.current_epoch), "global_step": int(self.global_step),
                             "train_loss": train_loss, "lr": self._lr, "train_epoch_s": self._train_epoch_s,
                             **self._schedule}
        for logger in self.loggers:
            if isinstance(logger, HistoryLogger):
                logger.log_epoch(self.epoch_record)

    # ---------------------------------------------------------------- optimisation
    def configure_optimizers(self) -> OptimizerLRScheduler:
        return cast(OptimizerLRScheduler, configure_optimization(self.hparams["optim"], self.parameters()))


def load_module(ckpt_path: str | Path, map_location: str | torch.device = "cpu", **overrides) -> ForecastModule:
    """A `ForecastModule` rebuilt from a checkpoint's hyper-parameters and weights (weights_only load),
    after `verify_checkpoint` (empty, corrupt, checksum-mismatched or non-finite files are refused)."""
    verify_checkpoint(ckpt_path)
    return ForecastModule.load_from_checkpoint(str(ckpt_path), map_location=map_location, weights_only=True,
                                               **overrides)


def datamodule_for(module: ForecastModule, overrides: Mapping[str, Any] | None = None,
                   prepare_for: Callable[[Mapping[str, Any]], Callable[[], None] | None] | None = None,
                   ) -> L.LightningDataModule:
    """The datamodule of the run a checkpoint came from, with `overrides` (non-None values) merged into
    its data config, e.g. ``{"val_dir": "data/av2/val", "val_batch_size": 64}``. `prepare_for(data_cfg)`
    gives the datamodule's ``prepare`` hook (the entry point's, e.g. data_prep's synthetic split maker);
    with an explicit ``val_dir`` the config's synthetic block is dropped, so no split is generated."""
    cfg = dict(module.hparams["data"] or {})
    if not cfg:
        raise ValueError("the checkpoint holds no data config; pass a full data config instead")
    overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
    if overrides.get("val_dir"):
        overrides.setdefault("synthetic", None)  # an explicit cache: never generate one
    cfg.update(overrides)
    prepare = prepare_for(cfg) if prepare_for is not None else None
    return instantiate(cfg, prepare=prepare)


class MetricsFileWriter(L.Callback):
    """Writes ``metrics.json`` in the run directory: the last validation's metrics (docs/method.md §4.3 keys).
    Rank zero only; skips the sanity check. (``history.csv``, one row per epoch, is the `HistoryLogger`'s.)

    metrics.json: ``minADE6``, ``minFDE6``, ``miss_rate``, ``brier_minFDE6`` (+ wADE6, wFDE6, loss, count),
    ``epoch`` (0-based index of the validated epoch) and ``global_step``.
    """

    def __init__(self, run_dir: str | Path, filename: str = "metrics.json") -> None:
        self.run_dir = Path(run_dir)
        self.filename = filename

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero or trainer.state.fn != TrainerFn.FITTING:
            return
        last = cast(ForecastModule, pl_module).last_val_metrics
        metrics = {k: v for k, v in last.items() if "/" not in k}
        record = {**metrics, "epoch": int(trainer.current_epoch), "global_step": int(trainer.global_step)}
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.run_dir / self.filename, record, sort_keys=True)
