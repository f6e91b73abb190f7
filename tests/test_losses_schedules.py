"""Schedules: pure functions of Progress (docs/method.md §1 defaults table, §6.2, §7)."""

import pytest

from unitraj_awta.losses import Progress, schedules


def T(epoch, T0=10.0, rho=0.834, **kw):
    return schedules.temperature(Progress(epoch=epoch, step=0), T0=T0, rho=rho, **kw)


def test_exponential_per_completed_epoch_as_official_code():
    assert T(0) == 10.0
    assert T(3) == pytest.approx(10 * 0.834**3, rel=1e-12)
    assert T(100) == pytest.approx(1.3e-7, rel=0.05)  # docs/method.md §1 table
    assert T(114) > 1e-8 and T(115) == 1e-8 and T(10_000) == 1e-8  # floor first hit at epoch 115
    assert T(100, T0=12.0, rho=0.89) == pytest.approx(1.0e-4, rel=0.05)  # Wayformer AV2
    # unit=epoch ignores the fraction of the current epoch: T is constant within an epoch
    assert schedules.temperature(Progress(2, 999, epoch_fraction=0.7), T0=10, rho=0.5) == 2.5


def test_fractional_epoch_and_step_units():
    p = Progress(epoch=2, step=7, epoch_fraction=0.5)
    assert schedules.temperature(p, T0=10, rho=0.5, unit="fractional_epoch") == pytest.approx(10 * 0.5**2.5)
    assert schedules.temperature(p, T0=10, rho=0.5, unit="step") == pytest.approx(10 * 0.5**7)
    with pytest.raises(ValueError):
        schedules.progress_time(p, "hour")


def test_linear_schedule_never_reaches_zero():
    assert T(0, schedule="linear") == 10.0
    assert T(50, schedule="linear") == pytest.approx(5.0)
    for t in [x / 4 for x in range(0, 1200)]:  # through and far past linear_end = 100, fractional too
        v = schedules.linear_temperature(t, 10.0, 100.0, 1e-8)
        assert v >= 1e-8 > 0
    assert T(100, schedule="linear") == 1e-8 and T(150, schedule="linear") == 1e-8
    assert schedules.linear_temperature(99.0, 10.0, 100.0, 0.5) == 0.5  # floor wins over 0.1


def test_ewta_n_sequence_and_stages():
    assert schedules.ewta_top_n_sequence(6) == [6, 3, 1]
    assert schedules.ewta_top_n_sequence(64) == [64, 32, 16, 8, 4, 2, 1]
    assert schedules.ewta_top_n_sequence(1) == [1]
    ns = [schedules.ewta_top_n(Progress(e, 0, max_epochs=150), 6) for e in range(160)]
    assert ns == [6] * 50 + [3] * 50 + [1] * 60
    assert [schedules.ewta_top_n(Progress(e, 0), 6, stage_epochs=2) for e in range(8)] == [6, 6, 3, 3, 1, 1, 1, 1]
    # fractional stage lengths with fractional epochs
    fr = [schedules.ewta_top_n(Progress(0, 0, epoch_fraction=f), 6, stage_epochs=0.25, unit="fractional_epoch")
          for f in (0.0, 0.3, 0.6)]
    assert fr == [6, 3, 1]
    assert [schedules.ewta_top_n(Progress(0, s), 6, stage_epochs=10, unit="step") for s in (0, 9, 10, 25)] == [6, 6, 3, 1]


def test_dac_depth_stages():
    assert schedules.dac_max_depth(6) == 3 and schedules.dac_max_depth(64) == 6
    assert schedules.dac_max_depth(1) == 0 and schedules.dac_max_depth(8) == 3 and schedules.dac_max_depth(9) == 4
    ds = [schedules.dac_depth(Progress(e, 0, max_epochs=100), 6) for e in range(110)]
    assert ds == [0] * 25 + [1] * 25 + [2] * 25 + [3] * 35


def test_stage_length_needs_max_epochs_or_stage_epochs():
    with pytest.raises(ValueError, match="max_epochs"):
        schedules.ewta_top_n(Progress(0, 0), 6)
    with pytest.raises(ValueError, match="step"):
        schedules.dac_depth(Progress(0, 0, max_epochs=10), 6, unit="step")


def test_bad_schedule_parameters():
    with pytest.raises(ValueError):
        T(0, schedule="cosine")
    with pytest.raises(ValueError):
        T(0, T0=-1.0)
    with pytest.raises(ValueError):
        T(0, rho=1.5)
