"""`python train.py` end to end on a tiny synthetic split: run folder, metrics.json, checkpoints,
history, plots; then evaluate.py and the plotting CLI on its checkpoint."""

import json

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from tests.helpers.train_runs import REPO, TINY, run_script
from unitraj_awta.geometry import to_world
from unitraj_awta.machine import cpu_kernels

# end-to-end runs of train.py: among the longest of the suite (--durations); CI runs them
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """`python train.py` with only tiny-size overrides (default groups: synthetic, wayformer_tiny, awta,
    cpu, wandb) for 2 epochs; returns (run folder, data dir)."""
    tmp = tmp_path_factory.mktemp("train")
    run_script(["train.py", f"paths.data_dir={tmp / 'data'}", f"paths.output_dir={tmp / 'outputs'}",
                "trainer.max_epochs=2", "callbacks.plots.every_n_epochs=1", "callbacks.plots.num_plots=2", *TINY])
    runs = list((tmp / "outputs" / "runs").iterdir())
    assert len(runs) == 1
    return runs[0], tmp / "data"


def test_run_folder_metrics_and_checkpoints(trained):
    run, _ = trained
    metrics = json.loads((run / "metrics.json").read_text())
    for key in ("minADE6", "minFDE6", "miss_rate", "brier_minFDE6", "epoch", "global_step"):
        assert key in metrics
    assert metrics["epoch"] == 1
    assert metrics["minFDE6"] >= metrics["minADE6"] > 0 and 0 <= metrics["miss_rate"] <= 1
    ckpts = run / "checkpoints"
    assert all(p.is_file() for p in ckpts.iterdir())  # flat: no folder made from a "/" in a name
    best = [p.name for p in ckpts.glob("best-*.ckpt")]
    assert len(best) == 1 and "minFDE6_" in best[0]
    last = torch.load(ckpts / "last.ckpt", weights_only=True, map_location="cpu")
    assert last["epoch"] == 1 and last["global_step"] == metrics["global_step"]
    assert (run / ".hydra" / "config.yaml").is_file()
    launches = json.loads((run / "machine.json").read_text())  # which machine: results differ between them
    assert len(launches) == 1 and launches[0]["resumed"] is False
    assert launches[0]["kernels"] == torch.backends.cpu.get_cpu_capability()
    # one history row per epoch; the default loss is awta_auto (conf/loss/awta_auto.yaml): T0 measured on the
    # first batches (the hypotheses' mean ADE, metres), then T = T0 * rho^t with t the fractional epoch
    # (batch b of n in epoch e: t = e + b / n), reaching T_end = 0.1 m at half of the 2 epochs (t = 1); the
    # history holds each epoch's last step
    lines = (run / "history.csv").read_text().splitlines()
    header, rows = lines[0].split(","), [dict(zip(lines[0].split(","), r.split(","))) for r in lines[1:]]
    assert "temperature" in header and len(rows) == 2
    temps = [float(r["temperature"]) for r in rows]
    T0, rho, n = float(rows[1]["T0"]), float(rows[1]["rho"]), int(rows[0]["global_step"])
    assert T0 > 1.0 and T0 * rho == pytest.approx(0.1, rel=1e-5)
    assert temps[1] == pytest.approx(T0 * rho ** (1 + (n - 1) / n), rel=1e-5) and temps[1] < 0.1 < temps[0]
    assert all(float(r["train_epoch_s"]) > 0 for r in rows)  # wall time of each epoch's training batches
    assert float(rows[1]["minFDE6"]) == pytest.approx(metrics["minFDE6"])
    assert sorted(p.name for p in (run / "plots").glob("*.png")) == [
        "epoch000_000.png", "epoch000_001.png", "epoch001_000.png", "epoch001_001.png"]


def test_evaluate_reproduces_the_final_validation(trained, tmp_path):
    import evaluate

    run, data = trained
    out, preds = tmp_path / "eval.json", tmp_path / "preds.npz"
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("evaluate", [f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", f"output={out}",
                                   f"data.val_dir={next(data.glob('synthetic_s0_*')) / 'val'}",
                                   "save_predictions=true", f"predictions={preds}",
                                   "trainer.enable_progress_bar=false"])
    evaluate.evaluate(cfg)
    final = json.loads((run / "metrics.json").read_text())
    got = json.loads(out.read_text())
    for key in ("minADE6", "minFDE6", "miss_rate", "brier_minFDE6", "wADE6", "count"):
        assert got[key] == pytest.approx(final[key], rel=1e-9), key
    assert got["object_type/VEHICLE/count"] == got["count"]
    assert got["machine"]["kernels"] == cpu_kernels() and got["machine"]["gpu"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.json", "preds.npz"]  # no temporary left
    assert sum(v for k, v in got.items() if k.startswith("trajectory_type/") and k.endswith("/count")) == got["count"]
    assert sum(v for k, v in got.items() if k.startswith("kalman/") and k.endswith("/count")) == got["count"]
    with np.load(preds, allow_pickle=False) as f:
        p = {k: f[k] for k in f.files}
    assert p["trajs"].shape == (got["count"], 6, 60, 2)
    np.testing.assert_allclose(p["probs"].sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(p["minFDE"].mean(), got["minFDE6"], rtol=1e-6)
    i = 3
    np.testing.assert_allclose(p["trajs_world"][i], to_world(p["trajs"][i].astype(np.float64), p["origin"][i]),
                               atol=1e-6)


def test_plot_cli_renders_checkpoint_and_curves(trained, tmp_path):
    from unitraj_awta import viz

    run, _ = trained
    viz.main([f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "n=3", f"out={tmp_path / 'samples'}"])
    assert sorted(p.name for p in (tmp_path / "samples").iterdir()) == [f"sample_{i:03d}.png" for i in range(3)]
    viz.main([f"history={run / 'history.csv'}", f"out={tmp_path / 'curves.png'}"])
    assert (tmp_path / "curves.png").stat().st_size > 1000
