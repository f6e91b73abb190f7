"""Reference rows of the study: oracle from the generator's own futures, best single, constant velocity."""

import numpy as np
import pytest

from data_prep.splits import ensure_synthetic_split
from studies.references import REFERENCES, attainable_gain, reference_forecasts, summary
from unitraj_awta.data.samples import SampleConfig


def test_reference_rows_on_a_small_split(tmp_path):
    cache = tmp_path / "val"
    ensure_synthetic_split(cache, 24, 11, SampleConfig(max_agents=8, max_polylines=64, max_points=20))
    refs = reference_forecasts(cache)
    rows = summary(refs)
    assert list(rows) == list(REFERENCES)
    S = len(refs["sample"]["index"])
    assert S > 30 and all(refs[n]["minFDE"].shape == (S,) for n in REFERENCES)
    o, b, c = (rows[n]["minFDE6"] for n in REFERENCES)
    # the oracle has the true branch and profile among its 6: within the acceleration spread
    assert o < 1.5 and rows["oracle"]["MR"] < 0.15
    # one hypothesis cannot cover a multimodal future: far worse, and worse than the oracle per sample
    assert o < b < c + 2.0 and c > 10.0 and rows["constant_velocity"]["MR"] > 0.6
    assert np.all(refs["oracle"]["minFDE"] <= refs["best_single"]["minFDE"] + 2.0)


def test_attainable_gain():
    assert attainable_gain(24.0, 24.0, 0.5) == 0.0
    assert attainable_gain(0.5, 24.0, 0.5) == 1.0
    assert attainable_gain(12.25, 24.0, 0.5) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="worse than the oracle"):
        attainable_gain(3.0, 1.0, 2.0)
