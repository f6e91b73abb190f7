"""loss.T0=auto (the paper's rule: T0 = mean ADE of the hypotheses over the first N batches) and
loss.cool_by (rho such that T reaches T_end at a fraction of the run): values, checkpoint, resume."""

import csv
from pathlib import Path

import pytest
import torch

from tests.helpers.train_runs import fit
from unitraj_awta.data.batch import random_batch
from unitraj_awta.losses import AnnealedWTA, assignment_distance, schedules
from unitraj_awta.losses.auto_temperature import AutoTemperature
from unitraj_awta.losses.schedules import Progress


def test_cooling_rate_reaches_T_end_at_the_fraction():
    for unit, length in (("epoch", 30), ("step", 12_000)):
        rho = schedules.cool_by_schedule(8.0, 0.1, 0.66, length)["rho"]
        t_cold = 0.66 * length
        at = Progress(epoch=int(t_cold), step=int(t_cold)) if t_cold == int(t_cold) else None
        T = schedules.exponential_temperature(t_cold, 8.0, rho)
        assert T == pytest.approx(0.1, rel=1e-9)
        assert schedules.exponential_temperature(0.5 * t_cold, 8.0, rho) == pytest.approx((8.0 * 0.1) ** 0.5)
        if at is not None:
            assert schedules.temperature(at, T0=8.0, rho=rho, unit=unit) == pytest.approx(0.1, rel=1e-9)
    le = schedules.cool_by_schedule(8.0, 0.1, 0.5, 40, "linear")["linear_end"]
    assert schedules.linear_temperature(20, 8.0, le) == pytest.approx(0.1)
    assert schedules.cooling_rate(0.05, 0.1, 10) == 1.0  # already colder than T_end: no cooling
    with pytest.raises(ValueError, match="cool_by"):
        schedules.cool_by_schedule(8.0, 0.1, 1.5, 10)
    with pytest.raises(ValueError, match="max_steps"):
        schedules.run_length(Progress(0, 0, max_epochs=10), "step")
    assert schedules.run_length(Progress(0, 0, max_epochs=10, max_steps=400), "step") == 400


def test_annealed_wta_measures_only_with_auto_or_cool_by():
    base = {"T0": "auto", "rho": 0.8, "T0_auto_batches": 3, "cool_by": None, "T_end": 0.1}
    w = AnnealedWTA(**base)
    auto = w._calibration
    assert w.T0 == 1.0 and w.observing and auto.auto and auto.batches == 3 and auto.cool_by is None
    fixed = AnnealedWTA(**{**base, "T0": 10.0})
    assert fixed._calibration is None and fixed.T0 == 10.0 and not fixed.observing and fixed.state_dict() == {}
    with pytest.raises(ValueError, match="'auto'"):
        AnnealedWTA(**{**base, "T0": "warm"})
    with pytest.raises(ValueError, match="T0_auto_batches"):
        AnnealedWTA(**{**base, "T0_auto_batches": 0})
    cooled = AnnealedWTA(**{**base, "T0": 10.0, "cool_by": 0.5})
    assert not cooled.observing and cooled.state_dict() == {"ade_sum": 0.0, "seen": 0}
    # the hooks the training module drives: the batch's ADE in, the measured T0 out, and back from a checkpoint
    ade, valid = torch.tensor([[1.0, 3.0], [9.0, 9.0]]), torch.tensor([True, False])
    assert w.observe(ade, valid) == {"hypothesis_ade": 2.0} and w.T0 == 2.0
    assert w.schedule_values(Progress(1, 0), 2) == {"temperature": pytest.approx(1.6), "T0": 2.0, "rho": 0.8}
    fresh = AnnealedWTA(**base)
    fresh.load_state_dict(w.state_dict())
    assert fresh.T0 == 2.0 and fresh.state_dict() == {"ade_sum": 2.0, "seen": 1}


def observe(auto, trajs, batch, loss):
    """What the training module hands the method: the batch's hypothesis ADE and its valid samples."""
    ade = assignment_distance("ade", trajs.detach().float(), batch.target, batch.target_mask)
    return auto.observe(ade, batch.target_mask.bool().any(-1), loss)


def test_auto_T0_is_the_mean_ADE_of_the_first_batches():
    loss = AnnealedWTA(T0=1.0, rho=0.5)
    auto = AutoTemperature(auto=True, batches=3)
    by_hand = []
    for i in range(5):
        batch = random_batch(batch_size=4, seed=i)
        batch.target_mask[1] = False  # a sample without future: not part of the mean
        trajs = torch.randn(4, 6, 60, 5, generator=torch.Generator().manual_seed(100 + i)) * 5
        got = observe(auto, trajs, batch, loss)
        if i < 3:
            ok = batch.target_mask.any(-1)
            err = torch.linalg.vector_norm(trajs[..., :2] - batch.target[:, None, :, :2], dim=-1)  # [B, K, T]
            m = batch.target_mask[:, None].float()
            ade = (err * m).sum(-1) / m.sum(-1).clamp_min(1)  # [B, K]
            by_hand.append(float(ade[ok].mean()))
            assert got == pytest.approx(by_hand[-1], rel=1e-6)
            # while measuring, the loss runs with the running mean so far
            assert loss.T0 == pytest.approx(sum(by_hand) / len(by_hand), rel=1e-6)
        else:
            assert got is None  # measured: later batches change nothing
    assert auto.T0 == loss.T0 == pytest.approx(sum(by_hand) / 3, rel=1e-6)

    # the state restores T0 into a fresh loss (what a resumed run or evaluate.py gets)
    fresh, again = AnnealedWTA(T0=1.0), AutoTemperature(auto=True, batches=3)
    again.load_state_dict(auto.state_dict(), fresh)
    assert fresh.T0 == loss.T0 and not again.measuring


def test_auto_T0_with_cool_by_sets_rho_from_the_measured_T0():
    loss = AnnealedWTA(T0=1.0, rho=0.834, schedule_unit="step")
    auto = AutoTemperature(auto=True, batches=1, cool_by=0.5, T_end=0.1)
    auto.start(loss, Progress(0, 0, max_epochs=2, max_steps=200))
    batch = random_batch(batch_size=3, seed=0)
    observe(auto, torch.randn(3, 6, 60, 5) * 3, batch, loss)
    assert loss.rho == pytest.approx((0.1 / loss.T0) ** (1 / 100))
    T = loss.schedule_values(Progress(epoch=1, step=100), 6)["temperature"]
    assert T == pytest.approx(0.1, rel=1e-6)


def test_auto_T0_refuses_a_non_finite_measurement():
    """An absurd future (1e30 m) must stop with a message, not turn T0 into inf and rho into 0."""
    loss = AnnealedWTA(T0=1.0, rho=0.5)
    auto = AutoTemperature(auto=True, batches=2, cool_by=0.5, T_end=0.1)
    batch = random_batch(batch_size=3, seed=0)
    batch.target[0, 5, 0] = float("inf")
    with pytest.raises(FloatingPointError, match="loss.T0=auto: the mean ADE of training batch 0"):
        observe(auto, torch.randn(3, 6, 60, 5), batch, loss)
    assert auto.seen == 0 and loss.T0 == 1.0


AUTO = ("loss=awta", "loss.T0=auto", "loss.T0_auto_batches=3", "loss.cool_by=0.5", "loss.T_end=0.1")


def logged(run: Path, key: str) -> list[float]:
    with (run / "csv" / "metrics.csv").open() as f:
        return [float(r[key]) for r in csv.DictReader(f) if r.get(key) not in (None, "")]


@pytest.mark.slow  # among the longest of the suite (--durations); CI runs it
def test_auto_T0_in_training_is_checkpointed_and_resume_is_exact(tmp_path):
    straight = fit(tmp_path, "straight", *AUTO)
    ckpt = torch.load(straight / "checkpoints" / "last.ckpt", weights_only=True)
    ades = logged(straight, "train/hypothesis_ade")[:3]  # steps 0, 1, 2 (Lightning repeats a last value)
    assert ckpt["loss_weighting"]["seen"] == 3  # the first 3 training batches were measured, no more
    T0 = ckpt["loss_weighting"]["ade_sum"] / 3
    assert T0 == pytest.approx(sum(ades) / 3, rel=1e-5)
    temps = logged(straight, "train/temperature")
    # epoch units, 2 epochs, cool_by 0.5: T0 for epoch 0, T_end from epoch 1 on
    assert temps[-1] == pytest.approx(0.1, rel=1e-6) and temps[3] == pytest.approx(T0, rel=1e-6)

    first = fit(tmp_path, "first", *AUTO, "trainer.max_steps=4")  # killed after its first epoch
    resumed = fit(tmp_path, "resumed", *AUTO, f"ckpt_path={first / 'checkpoints' / 'last.ckpt'}")
    assert logged(first, "train/temperature") + logged(resumed, "train/temperature") == pytest.approx(temps, rel=1e-9)
    b = torch.load(resumed / "checkpoints" / "last.ckpt", weights_only=True)
    assert b["loss_weighting"] == ckpt["loss_weighting"]
    for key, value in ckpt["state_dict"].items():
        torch.testing.assert_close(b["state_dict"][key], value, rtol=1e-6, atol=1e-7, msg=key)
