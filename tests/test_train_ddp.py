"""Two CPU processes (ddp_spawn) give the same epoch metrics as one process on the same data and
weights: sums and counts are reduced, and the samples a DistributedSampler repeats are not counted."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[1]


def test_ddp_spawn_metrics_equal_single_process(tmp_path):
    import evaluate
    from unitraj_awta.data.cache import CacheReader

    run = tmp_path / "run"
    env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONPATH": str(REPO)}
    # 6 validation scenes give an odd number of samples: two ranks need a repeated (padding) sample
    proc = subprocess.run(
        [sys.executable, "train.py", f"paths.data_dir={tmp_path / 'data'}", f"hydra.run.dir={run}", "logger=none",
         "data.synthetic.train_scenes=12", "data.synthetic.val_scenes=6", "data.batch_size=8",
         "data.val_batch_size=4", "trainer.max_epochs=1", "trainer.accelerator=cpu", "trainer.devices=2",
         "trainer.strategy=ddp_spawn", "trainer.num_sanity_val_steps=0", "callbacks.plots=null",
         "trainer.enable_progress_bar=false", "trainer.enable_model_summary=false"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    ddp = json.loads((run / "metrics.json").read_text())
    val_dir = next((tmp_path / "data").glob("synthetic_s0_*")) / "val"
    n_val = len(CacheReader(val_dir))
    assert n_val % 2 == 1, "the check needs an odd number of validation samples"
    assert ddp["count"] == n_val

    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("evaluate", [f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "output=null",
                                   "trainer.devices=1", "trainer.accelerator=cpu", "data.val_batch_size=5",
                                   "trainer.enable_progress_bar=false"])
    single = evaluate.evaluate(cfg)
    for key in ("minADE6", "minFDE6", "miss_rate", "brier_minFDE6", "wADE6", "wFDE6", "count"):
        assert single[key] == pytest.approx(ddp[key], rel=1e-6), key
