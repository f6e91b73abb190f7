"""Reference rows of the study: oracle from the generator's own futures, best single, constant velocity."""

import numpy as np
import pytest

from data_prep.splits import ensure_synthetic_split
from studies.references import (
    REFERENCES,
    SUMMARY_KEYS,
    attainable_gain,
    missed_fde,
    reference_forecasts,
    summary,
)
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
    assert all(set(rows[n]) == set(SUMMARY_KEYS) for n in REFERENCES)
    # a miss is an endpoint more than 2 m off: their mean is above 2 m and above the mean over all samples
    for n in REFERENCES:
        assert rows[n]["FDE_missed"] > max(2.0, rows[n]["minFDE6"])


def test_missed_fde_averages_only_the_misses():
    assert missed_fde(np.array([1.0, 5.0, 9.0]), np.array([0.0, 1.0, 1.0])) == 7.0
    assert np.isnan(missed_fde(np.array([1.0]), np.array([0.0])))


def test_attainable_gain():
    assert attainable_gain(24.0, 24.0, 0.5) == 0.0
    assert attainable_gain(0.5, 24.0, 0.5) == 1.0
    assert attainable_gain(12.25, 24.0, 0.5) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="worse than the oracle"):
        attainable_gain(3.0, 1.0, 2.0)


def test_reference_rows_remake_a_cache_that_lacks_a_column(tmp_path):
    import json

    from studies.wta import reference_rows

    cache = tmp_path / "val"
    ensure_synthetic_split(cache, 8, 11, SampleConfig(max_agents=8, max_polylines=64, max_points=20))
    old = {n: {"minADE6": 1.0, "minFDE6": 2.0, "MR": 0.5, "brier_minFDE6": 2.5} for n in REFERENCES}
    (cache / "references.json").write_text(json.dumps(old))  # newer than the manifest, one column short
    rows = reference_rows(str(cache))
    assert rows["oracle"]["minFDE6"] != 2.0 and all(set(rows[n]) == set(SUMMARY_KEYS) for n in REFERENCES)
    assert json.loads((cache / "references.json").read_text()) == rows
    # a complete cache is read, not remade
    (cache / "references.json").write_text(json.dumps({n: {**rows[n], "minFDE6": 7.0} for n in REFERENCES}))
    assert reference_rows(str(cache))["oracle"]["minFDE6"] == 7.0
