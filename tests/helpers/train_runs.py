"""Training runs of seconds for the tests: `train.py` as a subprocess, in-process fits and tiny configs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[2]
#: tiny synthetic split sizes for `python train.py`
TINY = ["data.synthetic.train_scenes=16", "data.synthetic.val_scenes=8", "data.batch_size=16",
        "data.val_batch_size=16", "trainer.enable_progress_bar=false", "trainer.enable_model_summary=false"]


def run_script(args, timeout=900) -> subprocess.CompletedProcess:
    """``python *args`` from the repo root; fails the test (with the output's tail) on a non-zero exit."""
    env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, *args], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    return proc


def fit(tmp: Path, name: str, *overrides: str) -> Path:
    """Two epochs of 16 samples in-process, CSV logger, dropout on; returns the run folder ``tmp/name``."""
    import train

    run_dir = tmp / name
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("train", [
            f"paths.data_dir={tmp / 'data'}", f"run_dir={run_dir}", f"run_name={name}", "logger=csv",
            "data.synthetic.train_scenes=16", "data.synthetic.val_scenes=8", "data.batch_size=16",
            "data.val_batch_size=32", "trainer.max_epochs=2", "trainer.num_sanity_val_steps=0",
            "trainer.log_every_n_steps=1", "trainer.enable_progress_bar=false",
            "trainer.enable_model_summary=false", "callbacks.plots=null",
            # dropout on, so that a resume that replayed other random numbers would show
            "model.dropout=0.2", *overrides])
    train.train(cfg)
    return run_dir


#: a run of seconds: tiny synthetic split, one epoch of one batch, no logger, no plots
TINY_TRAIN = [*TINY, "trainer.max_epochs=1", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1",
              "trainer.num_sanity_val_steps=0", "logger=none", "callbacks.plots=null"]


def compose_train(tmp: Path, *overrides: str, run: str = "run"):
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        return compose("train", [f"paths.data_dir={tmp / 'data'}", f"paths.output_dir={tmp / 'out'}",
                                 f"run_dir={tmp / run}", "run_name=reliability", *TINY_TRAIN, *overrides])


def train_tiny(tmp: Path, *overrides: str, run: str = "run") -> Path:
    """Train the tiny run in-process; return its run folder."""
    import train

    train.train(compose_train(tmp, *overrides, run=run))
    return tmp / run
