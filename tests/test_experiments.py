"""The paper's experiment configs: the values of docs/method.md, and every one composes and trains one step on synthetic
data with the tiny model of its family."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from unitraj_awta.optim import OPTIM_KEYS

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = sorted(p.stem for p in (REPO / "conf" / "experiment").glob("*.yaml"))

# docs/method.md §1 defaults table: T0 / rho of aWTA per model x dataset (the released configs)
AWTA = {"mtr_av2_awta": (10.0, 0.834), "mtr_womd_awta": (10.0, 0.834),
        "wayformer_av2_awta": (12.0, 0.89), "wayformer_womd_awta": (8.0, 0.834)}


def compose_train(overrides, hydra_cfg=False):
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        return compose("train", overrides, return_hydra_config=hydra_cfg)


def test_the_paper_grid_is_there():
    for model in ("mtr", "wayformer"):
        for data in ("av2", "womd"):
            for loss in ("wta", "awta"):
                assert f"{model}_{data}_{loss}" in EXPERIMENTS
        for loss in ("rwta", "ewta", "dac"):
            assert f"{model}_av2_{loss}" in EXPERIMENTS
    assert {"mtr_av2_wta_nms", "mtr_womd_wta_nms"} <= set(EXPERIMENTS)


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_spec_values(name):
    cfg = compose_train([f"experiment={name}", "run_dir=/tmp/unused", "run_name=x"], hydra_cfg=True)
    choices = cfg.hydra.runtime.choices
    family, dataset, method = name.split("_")[0], name.split("_")[1], name.split("_")[2]
    assert choices.data == dataset and choices.trainer == "ddp"
    assert cfg.seed == 42 and cfg.trainer.max_epochs == 150 and cfg.trainer.devices == 8
    assert cfg.trainer.strategy == "ddp" and cfg.callbacks.best_checkpoint.monitor == "val/minFDE6"
    assert cfg.loss.method == method
    s = cfg.data.sample
    if family == "mtr":
        assert choices.model == ("mtr_nms" if name.endswith("_nms") else "mtr")
        assert (s.max_agents, s.max_polylines, s.max_points) == (64, 768, 20)
        assert cfg.data.batch_size * cfg.trainer.devices == 256
        assert cfg.loss.cls_reduction == "sum"  # reproduces MTR/UniTraj's summed CE
        o = cfg.model
        assert o.optimizer._target_ == "torch.optim.AdamW" and o.optimizer.lr == 1e-4 and o.optimizer.weight_decay == 0.01
        assert list(o.scheduler.milestones) == [44, 48, 56, 58] and o.scheduler.gamma == 0.5
        assert o.scheduler.min_lr == 1e-6 and cfg.trainer.gradient_clip_val == 1000
    else:
        assert choices.model == "wayformer"
        assert (s.max_agents, s.max_polylines, s.max_points) == (32, 384, 30)
        assert cfg.data.batch_size * cfg.trainer.devices == 128
        assert cfg.loss.cls_reduction == "mean"
        o = cfg.model
        assert o.optimizer.eps == 1e-4 and o.scheduler._target_.endswith("OneCycleLR")
        assert (o.scheduler.max_lr, o.scheduler.total_steps, o.scheduler.pct_start) == (2e-4, 150, 0.02)
        assert (o.scheduler.div_factor, o.scheduler.final_div_factor) == (100, 10)
        assert cfg.trainer.gradient_clip_val == 5
    assert cfg.data.agent_feat_dim == 18 + s.past_len and s.past_len == 21 and s.future_len == 60
    if name in AWTA:
        assert (cfg.loss.T0, cfg.loss.rho) == AWTA[name] and cfg.loss.schedule_unit == "epoch"
    if name.endswith("_nms"):
        assert cfg.loss.assign == "anchor" and cfg.model.num_queries == 64 and cfg.model.nms
        assert cfg.model.intention_points is None  # train.py computes them from the training cache


def tiny_overrides(name, tmp):
    cfg = compose_train([f"experiment={name}", "run_dir=/tmp/unused", "run_name=x"], hydra_cfg=True)
    model = cfg.hydra.runtime.choices.model
    swap = {"mtr": ["model=mtr_tiny"], "wayformer": ["model=wayformer_tiny"],
            # the NMS baseline: more queries than kept modes, anchors per query, NMS at inference
            "mtr_nms": ["model=mtr_tiny", "model.nms=true", "model.num_queries=8",
                        "model.intention_points=[[5,0],[15,0],[30,0],[45,0],[10,8],[10,-8],[25,15],[25,-15]]"]}[model]
    # one synthetic cache per family: MTR's samples are bigger (a cache is refused under another sample config)
    return [f"experiment={name}", *swap, "data=synthetic", f"paths.data_dir={tmp}/{name.split('_')[0]}", "data.synthetic.train_scenes=2",
            "data.synthetic.val_scenes=2", "data.batch_size=2", "data.val_batch_size=2", "trainer=cpu",
            "trainer.devices=1", "trainer.max_epochs=1", "trainer.limit_train_batches=1",
            "trainer.limit_val_batches=1", "trainer.num_sanity_val_steps=0", "trainer.enable_progress_bar=false",
            "trainer.enable_model_summary=false", "logger=none", "callbacks.plots=null",
            f"run_dir={tmp}/runs/{name}", f"run_name={name}"]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("experiments")


@pytest.mark.slow  # one training step per experiment: the longest group of the suite; CI runs it
@pytest.mark.parametrize("name", EXPERIMENTS)
def test_one_step_with_the_tiny_model(name, data_dir):
    import train

    cfg = compose_train(tiny_overrides(name, data_dir))
    # the experiment's own settings survive the swap
    assert cfg.loss.method == name.split("_")[2] and cfg.seed == 42
    metrics = train.train(cfg)
    assert metrics["global_step"] == 1 and metrics["count"] > 0 and metrics["minFDE6"] > 0


def test_slurm_launcher_one_job_per_run():
    cfg = compose_train(["hydra/launcher=slurm", "experiment=mtr_av2_awta", "trainer.num_nodes=2",
                         "run_dir=/tmp/unused", "run_name=x"], hydra_cfg=True)
    launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=False)
    assert launcher["_target_"].endswith("SlurmLauncher")
    assert cfg.hydra.launcher.tasks_per_node == cfg.hydra.launcher.gpus_per_node == 8
    assert cfg.hydra.launcher.nodes == 2


def test_tiny_vanilla_mtr_is_mtr_tiny_with_64_queries_and_nms():
    tiny = compose_train(["model=mtr_tiny"])
    nms = compose_train(["model=mtr_tiny_nms"])
    assert nms.model.num_queries == 64 and nms.model.nms is True and nms.model.intention_points is None
    assert tiny.model.num_queries == 6 and tiny.model.nms is False
    same = {k for k in tiny.model if k not in ("num_queries", "nms", "intention_points")}
    assert all(nms.model[k] == tiny.model[k] for k in same)
    assert all(nms.model[k] == tiny.model[k] for k in OPTIM_KEYS) and tiny.model.optimizer.lr == 5e-3
    # the CPU budget's lr halvings follow the run's length: 40/60/80/90 % of it
    assert list(tiny.model.scheduler.milestones) == [6, 9, 12, 14]  # trainer=cpu: 15 epochs
    assert list(compose_train(["model=mtr_tiny", "trainer.max_epochs=30"]).model.scheduler.milestones) == [12, 18, 24, 27]


def test_epochs_at_rounds_fractions_of_the_run_and_refuses_bad_ones():
    from omegaconf import OmegaConf

    from unitraj_awta.config_resolvers import epochs_at

    assert list(epochs_at(10, [0.4, 0.6, 0.8, 0.9])) == [4, 6, 8, 9]
    assert list(epochs_at(7, [0.5, 1.0])) == [4, 7]
    resolved = OmegaConf.create({"e": 3, "m": "${epochs_at:${e},[0.5]}"})
    OmegaConf.resolve(resolved)  # `--cfg job --resolve` stores the value in place
    assert list(resolved.m) == [2]
    with pytest.raises(ValueError, match="fractions must lie in"):
        epochs_at(10, [1.5])
    with pytest.raises(ValueError, match="max_epochs must be >= 1"):
        epochs_at(0, [0.5])
