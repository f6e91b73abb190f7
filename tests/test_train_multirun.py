"""`python train.py -m loss.T0=5,10`: two jobs, each with its own folder, logger run name and metrics.json."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import open_dict

# end-to-end runs of train.py: among the longest of the suite (--durations); CI runs them
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]


def test_sweep_makes_one_run_per_job(tmp_path):
    env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "train.py", "-m", "loss.T0=5,10", f"paths.data_dir={tmp_path / 'data'}",
         f"paths.output_dir={tmp_path / 'out'}", "data.synthetic.train_scenes=8", "data.synthetic.val_scenes=4",
         "data.batch_size=16", "trainer.max_epochs=1", "trainer.num_sanity_val_steps=0", "callbacks.plots=null",
         "trainer.enable_progress_bar=false", "trainer.enable_model_summary=false"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    (sweep,) = (tmp_path / "out" / "multirun").iterdir()
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and (p / ".hydra").is_dir())
    assert [j.name.split("_")[0] for j in jobs] == ["0", "1"]
    names, temps = [], []
    for job, t0 in zip(jobs, (5.0, 10.0)):
        assert f"loss.T0={t0:g}" in job.name
        metrics = json.loads((job / "metrics.json").read_text())
        assert metrics["epoch"] == 0 and "minFDE6" in metrics
        assert (job / "checkpoints" / "last.ckpt").is_file()
        cfg = yaml.safe_load((job / "resolved_config.yaml").read_text())
        assert cfg["run_dir"] == str(job) and cfg["loss"]["T0"] == t0
        assert cfg["logger"]["_target_"].endswith("WandbLogger") and cfg["logger"]["save_dir"] == str(job)
        names.append(cfg["logger"]["name"])
        with (job / "history.csv").open() as f:
            temps.append(float(next(csv.DictReader(f))["T0"]))  # awta_auto (the default) cools every step: T0 is its start
    # one logger run per job, named from the job's own overrides
    assert names[0] != names[1] and "loss.T0=5" in names[0] and "loss.T0=10" in names[1]
    assert temps == [5.0, 10.0]  # each job trained with its own T0


def test_local_sweep_refuses_plain_ddp(monkeypatch):
    """Plain ddp re-executes the command line for its other ranks: under -m that would rerun the sweep."""
    import train

    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("train", ["trainer=ddp", "run_dir=/tmp/unused", "run_name=x"], return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.mode = RunMode.MULTIRUN
    monkeypatch.delenv("SLURM_NTASKS", raising=False)
    monkeypatch.delenv("LOCAL_RANK", raising=False)
    HydraConfig.instance().set_config(cfg)
    try:
        with pytest.raises(SystemExit, match="hydra/launcher=slurm"):
            train.check_launch(cfg)
        monkeypatch.setenv("SLURM_NTASKS", "8")  # SLURM started the ranks: fine
        train.check_launch(cfg)
        monkeypatch.delenv("SLURM_NTASKS")
        cfg.trainer.strategy = "ddp_spawn"
        train.check_launch(cfg)
    finally:
        HydraConfig.instance().cfg = None
