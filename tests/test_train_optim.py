"""Optimizer and LR schedule per model family from config (docs/method.md §2)."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from unitraj_awta.optim import (
    OPTIM_KEYS,
    StepDecayFactor,
    configure_optimization,
    split_model_config,
    step_decay,
)

REPO = Path(__file__).resolve().parents[1]


def compose_train(overrides):
    with initialize_config_dir(str(REPO / "conf"), version_base="1.3"):
        return compose("train", [*overrides, "run_dir=/tmp/unused", "run_name=x"])


def lrs(optim_cfg, epochs):
    p = torch.nn.Parameter(torch.zeros(1))
    opt = instantiate(optim_cfg.optimizer)([p])  # _partial_: true
    sched = instantiate(optim_cfg.scheduler)(opt)
    out = []
    for _ in range(epochs):
        out.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return opt, out


def test_mtr_step_decay():
    cfg = compose_train(["model=mtr"])
    assert cfg.trainer.gradient_clip_val == 1000
    opt, lr = lrs(cfg.model, 61)
    assert isinstance(opt, torch.optim.AdamW) and opt.defaults["weight_decay"] == 0.01
    assert lr[0] == lr[43] == pytest.approx(1e-4)
    assert (lr[44], lr[48], lr[56], lr[58], lr[60]) == pytest.approx((5e-5, 2.5e-5, 1.25e-5, 6.25e-6, 6.25e-6))
    assert StepDecayFactor([1, 2, 3], 0.1, 0.005)(10) == 0.005  # the floor


def test_step_decay_floor_is_absolute_and_state_round_trips():
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.SGD([p], lr=1e-3)
    sched = step_decay(opt, milestones=[1, 2, 3], gamma=0.1, min_lr=2e-6)
    for _ in range(4):
        opt.step()
        sched.step()
    assert opt.param_groups[0]["lr"] == pytest.approx(2e-6)
    state = sched.state_dict()
    torch.save(state, "/dev/null")  # picklable: resumable from a checkpoint
    assert state["lr_lambdas"][0]["milestones"] == [1, 2, 3]


def test_wayformer_one_cycle_over_epochs():
    cfg = compose_train(["model=wayformer", "trainer.max_epochs=150"])
    assert cfg.trainer.gradient_clip_val == 5 and cfg.model.scheduler_interval == "epoch"
    opt, lr = lrs(cfg.model, 150)
    assert opt.defaults["eps"] == 1e-4
    assert lr[0] == pytest.approx(2e-6)  # max_lr / div_factor
    assert max(lr) == pytest.approx(2e-4, rel=1e-3) and lr.index(max(lr)) in (2, 3)  # pct_start 0.02 of 150
    assert lr[-1] == pytest.approx(2e-7, rel=0.05)  # initial / final_div_factor


def test_optim_is_nested_in_the_model_and_can_be_overridden():
    assert compose_train(["model=mtr_tiny"]).model.scheduler._target_ == "unitraj_awta.optim.step_decay"
    assert compose_train(["model=mtr_nms"]).model.optimizer.lr == 1e-4
    assert compose_train(["model=wayformer_tiny"]).model.scheduler._target_.endswith("OneCycleLR")
    swapped = compose_train(["model=wayformer", "model/optim=mtr"])
    assert swapped.model.gradient_clip_val == swapped.trainer.gradient_clip_val == 1000
    assert swapped.model.d_model == 256  # the network stays the paper's Wayformer
    assert compose_train(["model=mtr", "model.optimizer.lr=3e-4"]).model.optimizer.lr == 3e-4


def test_configure_optimization_from_the_nested_config():
    cfg = compose_train(["model=mtr_tiny"])
    network, optim = split_model_config(cfg.model)
    assert not set(OPTIM_KEYS) & set(network) and set(optim) == set(OPTIM_KEYS)
    p = torch.nn.Parameter(torch.zeros(1))
    out = configure_optimization(optim, [p])
    assert isinstance(out["optimizer"], torch.optim.AdamW) and out["optimizer"].defaults["lr"] == 5e-3
    assert isinstance(out["lr_scheduler"]["scheduler"], torch.optim.lr_scheduler.LambdaLR)
    assert out["lr_scheduler"]["interval"] == "epoch"
    # a config without _partial_ (checkpoints written before the optimizer moved into the model) builds too
    plain = {**optim, "optimizer": {k: v for k, v in optim["optimizer"].items() if k != "_partial_"}}
    assert configure_optimization(plain, [p])["optimizer"].defaults["weight_decay"] == 0.01
    assert "lr_scheduler" not in configure_optimization({**optim, "scheduler": None}, [p])


def test_default_run_config():
    """`python train.py` (issue 13 item 6): Wayformer-tiny (the paper's network class), aWTA with the paper's
    T0 rule cooled by half the run, 64 polylines per synthetic sample; the paper experiments keep the
    official fixed schedule."""
    cfg = compose_train([])
    assert cfg.model._target_ == compose_train(["model=wayformer"]).model._target_
    assert cfg.loss.method == "awta" and cfg.loss.T0 == "auto" and cfg.loss.cool_by == 0.5
    assert cfg.loss.T_end == 0.1
    assert cfg.data.sample.max_polylines == 64 and cfg.data.synthetic.train_scenes == 1500
    paper = compose_train(["experiment=wayformer_av2_awta"])
    assert (paper.loss.T0, paper.loss.rho, paper.loss.cool_by) == (12.0, 0.89, None)
    assert compose_train(["loss=awta"]).loss.T0 == 10.0
