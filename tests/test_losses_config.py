"""The ``loss`` group (conf/loss/*.yaml) -> `MultiHypothesisLoss` with its method under ``loss.weighting``:
spec defaults, the short ``loss.<knob>`` overrides, the checks, and a new method added with one class and
one config file, registered nowhere else."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tests.helpers.train_runs import train_tiny
from unitraj_awta.losses import AnnealedWTA, MultiHypothesisLoss, Progress, RelaxedWTA, Weighting
from unitraj_awta.losses.hydra_config import build_objective, objective_config

REPO = Path(__file__).resolve().parents[1]


def loss_group(*overrides: str) -> dict:
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        cfg = compose("train", list(overrides))
    return OmegaConf.to_container(cfg.loss, resolve=True)


@pytest.mark.parametrize("name", ["wta", "awta", "rwta", "ewta", "dac"])
def test_configs_instantiate_with_spec_defaults(name):
    fn = build_objective(loss_group(f"loss={name}"))  # as ForecastModule builds it
    assert isinstance(fn, MultiHypothesisLoss) and fn.weighting.name == name
    assert (fn.assign, fn.use_last, fn.regression, fn.cls_reduction) == ("ade", True, "nll", "mean")
    assert (fn.reg_weight, fn.vel_weight, fn.cls_weight, fn.dense_weight) == (1.0, 0.5, 1.0, 1.0)
    w = fn.weighting
    if name == "awta":
        assert isinstance(w, AnnealedWTA) and not w.observing and w.state_dict() == {}
        assert (w.T0, w.rho, w.schedule, w.schedule_unit, w.T_min) == (10.0, 0.834, "exp", "epoch", 1e-8)
        assert w.schedule_values(Progress(1, 0), 6) == {"temperature": pytest.approx(8.34)}
    if name == "rwta":
        assert w.eps == 0.05
    if name in ("ewta", "dac"):
        assert w.stage_epochs is None and w.schedule_unit == "epoch"


def test_short_overrides_reach_the_weighting():
    """The README's `loss.T0=5 loss.rho=0.8`, `loss.schedule=linear`, `loss.T0=auto loss.cool_by=0.5`."""
    w = build_objective(loss_group("loss=awta", "loss.T0=5", "loss.rho=0.8", "loss.schedule=linear",
                                   "loss.linear_end=20", "loss.assign=fde")).weighting
    assert (w.T0, w.rho, w.schedule, w.linear_end) == (5.0, 0.8, "linear", 20.0)
    assert w.schedule_values(Progress(10, 0), 6)["temperature"] == pytest.approx(2.5)
    auto = build_objective(loss_group("loss=awta", "loss.T0=auto", "loss.cool_by=0.5", "loss.T0_auto_batches=3"))
    assert auto.weighting.observing and auto.assign == "ade"
    assert set(auto.weighting.schedule_values(Progress(0, 0), 6)) == {"temperature", "T0", "rho"}
    assert build_objective(loss_group("loss=rwta", "loss.eps=0.2")).weighting.eps == 0.2
    default = loss_group()  # python train.py: awta_auto
    assert (default["method"], default["T0"], default["weighting"]["T0"], default["weighting"]["cool_by"]) == \
        ("awta", "auto", "auto", 0.5)
    cfg, label = objective_config(loss_group("loss=ewta", "loss.stage_epochs=3"))
    assert label == "ewta" and "stage_epochs" not in cfg and cfg["weighting"]["stage_epochs"] == 3


def test_config_mistakes_are_refused_with_the_key():
    cfg = loss_group("loss=awta")
    with pytest.raises(ValueError, match=r"loss.T0=10.0 but loss.weighting.T0=3"):
        build_objective({**cfg, "weighting": {**cfg["weighting"], "T0": 3.0}})
    with pytest.raises(ValueError, match=r"loss.method='wta' but loss.weighting is AnnealedWTA"):
        build_objective({**cfg, "method": "wta"})
    with pytest.raises(ValueError, match="loss.weighting must name"):
        build_objective({k: v for k, v in cfg.items() if k != "weighting"})
    with pytest.raises(ValueError, match="'auto'"):
        AnnealedWTA(T0="warm")
    with pytest.raises(ValueError, match="schedule_unit"):
        AnnealedWTA(schedule_unit="hour")
    with pytest.raises(ValueError, match="eps"):
        RelaxedWTA(eps=1.5)
    with pytest.raises(TypeError, match="Weighting"):
        MultiHypothesisLoss("awta")  # type: ignore[arg-type]


# ---------------------------------------------------------------- a new method: one class + one config file


class ShrinkingRelaxedWTA(Weighting):
    """RWTA whose eps shrinks with the epochs, eps0 / (1 + epoch): defined here only, to show that a method
    needs no registration (its schedule value ``eps`` is logged by the training module as it comes)."""

    name = "shrinking_rwta"

    def __init__(self, eps0: float = 0.5) -> None:
        self.eps0 = float(eps0)

    def schedule_values(self, progress, num_modes):
        return {"eps": self.eps0 / (1 + progress.epoch)}

    def weights(self, dist, values=None):
        return RelaxedWTA(values["eps"]).weights(dist)


CONFIG = """\
defaults:
  - _base
  - _self_
method: shrinking_rwta
eps0: 0.5
weighting:
  _target_: tests.test_losses_config.ShrinkingRelaxedWTA
  eps0: ${..eps0}
"""


def test_a_new_method_is_one_class_and_one_config_file(tmp_path):
    extra = tmp_path / "conf"
    (extra / "loss").mkdir(parents=True)
    (extra / "loss" / "shrinking_rwta.yaml").write_text(CONFIG)
    searchpath = f"hydra.searchpath=[file://{extra}]"
    fn = build_objective(loss_group(searchpath, "loss=shrinking_rwta", "loss.eps0=0.4"))
    d = torch.tensor([[3.0, 1.0, 2.0, 5.0, 4.0, 6.0]])
    values = fn.weighting.schedule_values(Progress(epoch=1, step=0), 6)
    assert values == {"eps": 0.2}
    torch.testing.assert_close(fn.weighting.weights(d, values), torch.tensor([[0.04, 0.8, 0.04, 0.04, 0.04, 0.04]]))
    # trained by the LightningModule, which logs the method's own schedule value per epoch
    run = train_tiny(tmp_path, searchpath, "loss=shrinking_rwta", "trainer.max_epochs=2")
    lines = (run / "history.csv").read_text().splitlines()
    rows = [dict(zip(lines[0].split(","), r.split(","))) for r in lines[1:]]
    assert [float(r["eps"]) for r in rows] == [0.5, 0.25]
    # nothing in the library or its configs names it
    for path in [*(REPO / "unitraj_awta").rglob("*.py"), *(REPO / "conf").rglob("*.yaml")]:
        assert "shrinking" not in path.read_text(encoding="utf-8"), path



def test_the_module_checkpoints_the_methods_state_and_reads_the_older_key():
    from unitraj_awta.module import ForecastModule

    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        auto_cfg = compose("train", ["loss=awta", "loss.T0=auto"])
        fixed_cfg = compose("train", ["loss=awta"])
    module = ForecastModule.from_config(auto_cfg)
    assert module.loss_fn.weighting.observe(torch.tensor([[1.0, 3.0]]), torch.tensor([True])) == {"hypothesis_ade": 2.0}
    ckpt: dict = {}
    module.on_save_checkpoint(ckpt)
    assert ckpt == {"loss_weighting": {"ade_sum": 2.0, "seen": 1}}
    resumed = ForecastModule.from_config(auto_cfg)
    resumed.on_load_checkpoint({"auto_temperature": ckpt["loss_weighting"]})  # the key of older checkpoints
    assert resumed.loss_fn.weighting.T0 == 2.0 and resumed.loss_fn.weighting.state_dict() == ckpt["loss_weighting"]
    fixed: dict = {}
    ForecastModule.from_config(fixed_cfg).on_save_checkpoint(fixed)
    assert fixed == {}  # a method without measured state adds nothing
