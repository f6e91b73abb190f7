"""Evaluate a checkpoint: ``python evaluate.py ckpt_path=CKPT [data.val_dir=CACHE] [output=metrics.json]``.

Prints the metrics (minADE6, minFDE6, miss_rate, brier_minFDE6, wADE6, wFDE6) overall and by object type,
trajectory type and Kalman difficulty, and writes them as JSON. ``save_predictions=true`` also writes the
kept hypotheses with their scores, world-frame copies and labels to an npz (no pickle), the input of
``python -m unitraj_awta.submission``. Config: conf/evaluate.yaml.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from data_prep.splits import synthetic_split_maker
from unitraj_awta.atomic_io import write_npz_atomic
from unitraj_awta.checkpoints import CheckpointError
from unitraj_awta.config_resolvers import register_resolvers
from unitraj_awta.data.cache import CacheError, write_json_atomic
from unitraj_awta.machine import this_machine
from unitraj_awta.module import datamodule_for, load_module
from unitraj_awta.submission.common import agent_to_world

log = logging.getLogger("evaluate")

register_resolvers()  # conf/'s resolvers (unitraj_awta/config_resolvers.py)


class PredictionWriter(L.Callback):
    """Collects the validation outputs (kept hypotheses, scores, labels, per-sample metrics) and writes them
    to an npz at the end; one file per process under DDP (``name.rank{r}.npz``). Repeated padding samples
    of a DistributedSampler are left out."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.parts: list[dict[str, np.ndarray]] = []

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        keep = outputs["keep"].cpu().numpy()
        trajs = outputs["trajs"].double().cpu().numpy()[keep]
        origin = batch.origin.cpu().numpy()[keep]
        part = {
            "scenario_id": np.asarray(batch.scenario_id, dtype=str)[keep],
            "track_id": np.asarray(batch.track_id, dtype=str)[keep],
            "trajs": trajs.astype(np.float32),
            "probs": outputs["probs"].cpu().numpy()[keep],
            "origin": origin,
            "trajs_world": agent_to_world(trajs, origin),
            "target": batch.target[..., 0:2].cpu().numpy()[keep],
            "target_mask": batch.target_mask.cpu().numpy()[keep],
        }
        for key in ("sample_index", "object_type", "trajectory_type", "kalman_difficulty"):
            part[key] = getattr(batch, key).cpu().numpy()[keep]
        part.update({k: v.cpu().numpy()[keep] for k, v in outputs["values"].items()})
        self.parts.append(part)

    def on_validation_end(self, trainer, pl_module) -> None:
        if not self.parts:
            return
        out = {k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]}
        path = self.path if trainer.world_size == 1 else self.path.with_suffix(f".rank{trainer.global_rank}.npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        write_npz_atomic(path, **out)  # a killed write leaves no half file under the name
        log.info("wrote %d predictions to %s", len(out["probs"]), path)


def format_table(metrics: dict[str, float]) -> str:
    """Overall metrics first, then one line per breakdown group."""
    lines, groups = [], {}
    overall = {k: v for k, v in metrics.items() if "/" not in k}
    lines.append("overall: " + "  ".join(f"{k}={v:.4f}" for k, v in overall.items()))
    for key, value in metrics.items():
        if "/" in key:
            prefix, group, name = key.split("/", 2)
            groups.setdefault((prefix, group), {})[name] = value
    for (prefix, group), vals in groups.items():
        lines.append(f"{prefix}/{group}: " + "  ".join(f"{k}={v:.4f}" for k, v in vals.items()))
    return "\n".join(lines)


def evaluate(cfg: DictConfig) -> dict[str, float]:
    """Validation metrics of ``cfg.ckpt_path`` on ``cfg.data`` (merged into the checkpoint's data config)."""
    module = load_module(cfg.ckpt_path, breakdowns=bool(cfg.breakdowns))
    datamodule = datamodule_for(module, OmegaConf.to_container(cfg.data, resolve=True),
                                prepare_for=synthetic_split_maker)
    callbacks = [PredictionWriter(cfg.predictions)] if cfg.save_predictions else []
    trainer = L.Trainer(**OmegaConf.to_container(cfg.trainer, resolve=True), logger=False, callbacks=callbacks,
                        enable_checkpointing=False, enable_model_summary=False)
    trainer.validate(module, datamodule=datamodule, verbose=False)
    metrics = dict(module.last_val_metrics)
    if trainer.is_global_zero:
        print(format_table(metrics))
        if cfg.output:
            out = Path(cfg.output)
            out.parent.mkdir(parents=True, exist_ok=True)
            # the machine too: the same checkpoint scores slightly differently on another kernel set (§7.9)
            record = {**metrics, "ckpt_path": str(cfg.ckpt_path),
                      "val_dir": str(datamodule.dirs["val"]) if hasattr(datamodule, "dirs") else None,
                      "machine": this_machine(trainer.strategy.root_device)}
            write_json_atomic(out, record)
            log.info("wrote %s", out)
    return metrics


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    torch.set_float32_matmul_precision("high")
    try:
        evaluate(cfg)
    except (CacheError, CheckpointError) as exc:  # the message names the file and what to do
        log.error("%s", exc)
        raise SystemExit(f"error: {exc}") from None


if __name__ == "__main__":
    main()
