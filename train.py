"""Train a forecasting model: ``python train.py [group=option ...] [key=value ...]`` (conf/train.yaml).

    python train.py                                   # synthetic split (created if missing), CPU, minutes
    python train.py -m loss=awta loss.T0=5,10,20      # a sweep: one run folder per job
    python train.py experiment=mtr_av2_awta           # a paper configuration
    python train.py ckpt_path=RUN/checkpoints/last.ckpt   # resume exactly where RUN stopped

Each run writes into its Hydra folder (``run_dir``): ``checkpoints/last.ckpt`` and the best by val minFDE6,
``metrics.json`` (last validation), ``history.csv`` (one row per epoch), ``resolved_config.yaml``,
``machine.json`` (the CPU, kernel set, torch and GPU of each launch), ``plots/`` and the logger's files.
See docs/usage.md.
"""

from __future__ import annotations

import json
import logging
import os
import warnings
from pathlib import Path

import hydra
import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import instantiate
from lightning.pytorch.loggers import Logger
from omegaconf import DictConfig, OmegaConf

from data_prep.splits import synthetic_split_maker
from unitraj_awta.checkpoints import CheckpointError, verify_checkpoint
from unitraj_awta.config_checks import ConfigError, check_train_config
from unitraj_awta.config_resolvers import register_resolvers
from unitraj_awta.data.cache import CacheError
from unitraj_awta.guards import NonFiniteError
from unitraj_awta.history import HistoryLogger
from unitraj_awta.machine import machine_change, note_launch, read_launches
from unitraj_awta.module import ForecastModule

log = logging.getLogger("train")

# OneCycleLR stepped once per epoch is the paper's schedule (docs/method.md §2), not a mistake
warnings.filterwarnings("ignore", message=r".*OneCycleLR. scheduler is using 'interval': 'epoch'.*")

# conf/'s resolvers: the run name, the feature sizes derived from the sample config
register_resolvers()


def build_loggers(cfg: DictConfig) -> list[Logger]:
    """The configured Lightning logger (none with ``logger=none``), then the run's `HistoryLogger`
    (``<run_dir>/history.csv``, one row per epoch), which every run has."""
    user = [instantiate(cfg.logger)] if cfg.get("logger") is not None else []
    return [*user, HistoryLogger(cfg.run_dir)]


def build_callbacks(cfg: DictConfig) -> list[L.Callback]:
    return [instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c is not None]


def check_launch(cfg: DictConfig) -> None:
    """Refuse a sweep whose jobs would use plain ``ddp`` without a cluster launcher.

    Plain ddp starts ranks > 0 by re-executing the command line, which under ``-m`` would start the whole
    sweep again in every process. SLURM (hydra/launcher=slurm) or torchrun start the ranks themselves.
    """
    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return
    strategy = str(cfg.trainer.get("strategy", "auto"))
    devices = cfg.trainer.get("devices", 1)
    many = (isinstance(devices, int) and devices > 1) or devices in ("auto", -1) or cfg.trainer.get("num_nodes", 1) > 1
    external = "SLURM_NTASKS" in os.environ or "LOCAL_RANK" in os.environ
    if strategy.startswith("ddp") and "spawn" not in strategy and "fork" not in strategy and many and not external:
        raise SystemExit(
            f"trainer.strategy={strategy} with several devices cannot run inside a local sweep (-m): its ranks "
            "would re-run the whole sweep. Use hydra/launcher=slurm (one SLURM job per run), "
            "trainer.strategy=ddp_spawn, or launch each run on its own.")


def fill_intention_points(cfg: DictConfig, datamodule) -> None:
    """``model.intention_points: null`` (MTR with NMS): the training cache's k-means points (64 per object
    type; computed once and stored beside the cache by `ensure_intention_points`), handed to the model
    inline so its checkpoints carry them. An explicit file or inline points are left as they are."""
    if cfg.model.get("intention_points", "absent") is not None:
        return
    from data_prep.intention_points import ensure_intention_points

    num_queries = int(cfg.model.get("num_queries", 64))
    local_zero = int(os.environ.get("LOCAL_RANK", os.environ.get("SLURM_LOCALID", "0"))) == 0
    if local_zero:
        datamodule.prepare_data()  # creates a missing synthetic split (a no-op when it is there)
    _, points = ensure_intention_points(cfg.data.train_dir, k=64 if num_queries == 6 else num_queries,
                                        wait_s=None if local_zero else 3600.0)
    cfg.model.intention_points = {name: pts.tolist() for name, pts in points.items()}


def set_float_mode(cfg: DictConfig) -> None:
    """``flush_denormal``: subnormal floats become zero on the CPU (conf/train.yaml says why). Called first:
    torch's worker threads copy the mode of the thread that starts them, so it must be set before the
    first parallel op; set later, only the main thread would flush."""
    torch.set_flush_denormal(bool(cfg.get("flush_denormal", True)))


def note_machine(run_dir: Path, ckpt_path: str | None, device: torch.device | None = None) -> None:
    """Record this launch's machine (training on `device`) in ``<run_dir>/machine.json``
    (unitraj_awta/machine.py). A resumed run that goes on on another CPU, kernel set, torch or GPU than its
    earlier launches (those of this folder, or of the checkpoint's run folder when it resumes elsewhere) gets
    a warning: float results differ between machines, so from there on it will not repeat a run made on one
    machine bit for bit."""
    launches = note_launch(run_dir, resumed=bool(ckpt_path), device=device)
    if not ckpt_path:
        return
    earlier = launches[:-1] or read_launches(Path(ckpt_path).parent.parent)
    change = machine_change([*earlier, launches[-1]])
    if change:
        log.warning("resumed on another machine (%s): from here on this run's numbers differ from those of a "
                    "run trained on one machine", change)


def check_resume(ckpt_path: str | None, trainer_cfg) -> None:
    """A resume checkpoint must be sound (`verify_checkpoint`) and leave something to train."""
    if not ckpt_path:
        return
    ckpt = verify_checkpoint(ckpt_path)
    epochs, steps = trainer_cfg.get("max_epochs"), trainer_cfg.get("max_steps", -1)
    done_epochs = int(ckpt.get("epoch", -1)) + 1
    done = (epochs is not None and epochs > 0 and done_epochs >= epochs) or (
        steps is not None and steps > 0 and int(ckpt.get("global_step", 0)) >= steps)
    if done:
        raise ConfigError(
            f"ckpt_path={ckpt_path}: that run already finished ({done_epochs} epoch(s), step "
            f"{ckpt.get('global_step')}; trainer.max_epochs={epochs}, trainer.max_steps={steps}): nothing to "
            f"train and no new metrics.json. For its metrics run `python evaluate.py ckpt_path={ckpt_path}`; to "
            "train longer, raise trainer.max_epochs (a schedule sized by the old value, e.g. OneCycleLR, "
            "cannot be stretched: start a new run then)")


def train(cfg: DictConfig) -> dict:
    """Fit with `cfg` (a composed train.yaml); returns the final validation metrics (metrics.json)."""
    os.environ.setdefault("WANDB_MODE", "offline")
    set_float_mode(cfg)
    check_train_config(cfg)
    check_resume(cfg.get("ckpt_path"), cfg.trainer)
    check_launch(cfg)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)

    # the synthetic split is created by data_prep (the library never imports it), on first use
    datamodule = instantiate(cfg.data, prepare=synthetic_split_maker(OmegaConf.to_container(cfg.data, resolve=True)))
    fill_intention_points(cfg, datamodule)
    module = ForecastModule.from_config(cfg)
    loggers = build_loggers(cfg)
    trainer = instantiate(cfg.trainer, logger=loggers, callbacks=build_callbacks(cfg), default_root_dir=str(run_dir))
    resolved = OmegaConf.to_container(cfg, resolve=True)
    if trainer.is_global_zero:  # what this run really used (.hydra/config.yaml keeps the interpolations)
        OmegaConf.save(resolved, run_dir / "resolved_config.yaml")
        note_machine(run_dir, cfg.get("ckpt_path"), trainer.strategy.root_device)
    for logger in loggers:
        logger.log_hyperparams(resolved)
    try:
        # weights_only: a resume checkpoint holds tensors and plain containers only
        trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.ckpt_path, weights_only=True)
    finally:
        for logger in loggers:
            _finish_logger(logger)
    metrics_file = run_dir / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else {}
    if trainer.is_global_zero:
        log.info("run folder %s; final validation: %s", run_dir, metrics)
    return metrics


def _finish_logger(logger: Logger) -> None:
    """Close the wandb run, so the next job of a sweep (same process) starts its own."""
    if type(logger).__name__ == "WandbLogger":
        import wandb

        if wandb.run is not None:
            wandb.finish()


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    try:
        metrics = train(cfg)
    except (ConfigError, CacheError, CheckpointError, NonFiniteError) as exc:
        # a fault of the input or the config: its message says what to do, a traceback would bury it
        log.error("%s", exc)
        raise SystemExit(f"error: {exc}") from None
    # the return value is what sweepers optimise
    return metrics.get("minFDE6")


if __name__ == "__main__":
    main()
