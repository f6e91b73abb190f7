"""Issue 14, bad input: absurd coordinates (D6), broken ScenarioNet indexes (D7), a sample config no
sample can be built with (D9), empty TFRecords (D13), tracks to predict dropped by type (D14),
records hidden behind a corrupted length (D15), an AV2 focal track with no rows (D16), `~` in
--input (D17). Real sample data, copied to a temporary folder first."""

from __future__ import annotations

import json
import pickle
import shutil

import numpy as np
import pytest

from data_prep.pipeline import run_pipeline
from data_prep.tfrecord import write_records
from data_prep.womd import WomdSource
from tests.helpers.real_data_copies import (
    AV2_ID,
    SN_MINI,
    WOMD,
    av2_copy,
    cli,
    copy_tree,
    edit_av2_table,
    manifest,
)
from unitraj_awta.data.samples import SampleConfig

CFG = SampleConfig(max_polylines=64, current_frame=20)


# --------------------------------------------------------------------------------------- D6

def test_d6_absurd_coordinate_is_rejected_and_counted_per_record(tmp_path):
    split = av2_copy(tmp_path)

    def poison(cols):
        focal = np.flatnonzero((cols["track_id"] == "138951") & (cols["timestep"] == 80))[0]
        cols["position_x"] = cols["position_x"].copy()
        cols["position_x"][focal] = 1e30  # finite, absurd, in the future
        return cols

    edit_av2_table(split, poison)
    res = cli("av2", "--input", str(split), "--output", str(tmp_path / "c"))
    assert res.returncode == 0, res.stderr
    m = manifest(tmp_path / "c")
    assert m["counts"]["scenes_failed"] == 1 and m["counts"]["samples_written"] == 0
    (fail,) = m["failures"]
    assert fail["record"] == AV2_ID
    assert fail["reason"].startswith("position out of range: track '138951' frame 80 has [1e+30")


def test_d6_plausible_scene_passes(tmp_path):
    res = cli("av2", "--input", str(av2_copy(tmp_path)), "--output", str(tmp_path / "c"))
    assert res.returncode == 0 and manifest(tmp_path / "c")["counts"]["samples_written"] == 2


# --------------------------------------------------------------------------------------- D7

@pytest.mark.parametrize("name", ["dataset_mapping.pkl", "dataset_summary.pkl"])
def test_d7_truncated_scenarionet_index_is_a_clear_error(tmp_path, name):
    db = copy_tree(SN_MINI, tmp_path / "db")
    data = (db / name).read_bytes()
    (db / name).write_bytes(data[: len(data) // 2])
    res = cli("scenarionet", "--input", str(db), "--output", str(tmp_path / "c"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"{db / name}: cannot read the database index" in res.stderr


def test_d7_mapping_pickled_as_a_list_is_a_clear_error(tmp_path):
    db = copy_tree(SN_MINI, tmp_path / "db")
    with open(db / "dataset_mapping.pkl", "rb") as f:
        mapping = pickle.load(f)
    with open(db / "dataset_mapping.pkl", "wb") as f:
        pickle.dump(list(mapping), f)
    res = cli("scenarionet", "--input", str(db), "--output", str(tmp_path / "c"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "dataset_mapping.pkl: expected a dict of scenario file -> folder" in res.stderr
    assert "got a list" in res.stderr


# --------------------------------------------------------------------------------------- D9

@pytest.mark.parametrize("setting, key", [("max_agents=0", "max_agents=0"), ("max_points=-3", "max_points=-3"),
                                          ("max_polylines=0", "max_polylines=0"),
                                          ("point_spacing=0", "point_spacing=0.0"),
                                          ("object_types=[TRUCK]", "object_types=('TRUCK',)"),
                                          ("max_agents=abc", "max_agents='abc'"), ("object_types=TRUCK", "object_types='TRUCK'")])
def test_d9_sample_config_is_validated_before_any_work(tmp_path, setting, key):
    res = cli("synthetic", "--num-scenes", "20", "--output", str(tmp_path / "c"), "--set", setting)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"sample config key {key}: must" in res.stderr or f"sample config key {key}: unknown" in res.stderr
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())


def test_d9_run_pipeline_validates_too(tmp_path):
    from data_prep.synthetic import SyntheticSource
    from unitraj_awta.data.sample_checks import SampleConfigError

    with pytest.raises(SampleConfigError, match="max_agents=0"):
        run_pipeline(SyntheticSource(2), tmp_path, SampleConfig(max_agents=0), progress=False)
    assert not list(tmp_path.iterdir())


# -------------------------------------------------------------------------------------- D13

def test_d13_empty_tfrecord_is_named_in_the_manifest(tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    shutil.copy(WOMD, raw / "a.tfrecord")
    (raw / "b.tfrecord").write_bytes(b"")
    res = cli("womd", "--input", str(raw), "--output", str(tmp_path / "c"))
    assert res.returncode == 0, res.stderr
    m = manifest(tmp_path / "c")
    assert m["counts"]["work_items"] == 2 and m["counts"]["scenes_read"] == 1
    assert m["failures"] == [{"file": str(raw / "b.tfrecord"), "record": "0",
                              "reason": "empty TFRecord file (0 bytes): no record to read"}]


# -------------------------------------------------------------------------------------- D14

def test_d14_tracks_to_predict_dropped_by_object_type_are_counted(tmp_path):
    m = run_pipeline(WomdSource(str(WOMD)), tmp_path, CFG, progress=False)
    # the WOMD sample asks for 2 vehicles and 1 pedestrian; object_types keeps vehicles only
    assert m["counts"]["samples_written"] == 2
    assert m["counts"]["samples_dropped"] == {"object_type_not_selected_PEDESTRIAN": 1}


# -------------------------------------------------------------------------------------- D15

def test_d15_records_behind_a_corrupted_length_are_found_again(tmp_path):
    payload = WOMD.read_bytes()[12:-4]
    path = tmp_path / "three.tfrecord"
    offsets = write_records(path, [payload] * 3)
    data = bytearray(path.read_bytes())
    data[offsets[1] + 2] ^= 0x40  # the length of record 1: nothing tells where record 2 starts
    path.write_bytes(bytes(data))
    m = run_pipeline(WomdSource(str(path)), tmp_path / "c", CFG, progress=False)
    assert m["counts"]["scenes_read"] == 2 and m["counts"]["samples_written"] == 4
    (fail,) = m["failures"]
    assert fail["record"] == str(offsets[1])
    assert fail["reason"] == (f"CRC mismatch in length; skipped {offsets[2] - offsets[1]} bytes to the next "
                              f"valid record at byte {offsets[2]}")


def test_d15_corruption_with_no_record_after_reports_the_skipped_tail(tmp_path):
    payload = WOMD.read_bytes()[12:-4]
    path = tmp_path / "two.tfrecord"
    offsets = write_records(path, [payload] * 2)
    data = bytearray(path.read_bytes())
    data[offsets[1] + 9] ^= 0x01
    path.write_bytes(bytes(data))
    m = run_pipeline(WomdSource(str(path)), tmp_path / "c", CFG, progress=False)
    assert m["counts"]["scenes_read"] == 1
    assert m["failures"][0]["reason"].endswith(
        f"skipped the last {len(data) - offsets[1]} bytes of the file (no valid record after it)")


# -------------------------------------------------------------------------------------- D16

def test_d16_focal_track_without_rows_is_counted(tmp_path):
    split = av2_copy(tmp_path)
    edit_av2_table(split, lambda cols: {k: v[cols["track_id"] != "138951"] for k, v in cols.items()})
    res = cli("av2", "--input", str(split), "--output", str(tmp_path / "c"))
    assert res.returncode == 0, res.stderr
    m = manifest(tmp_path / "c")
    assert m["counts"]["scene_notes"] == {"focal_track_without_rows": 1}
    assert m["notes"] == [{"file": str(split / AV2_ID), "record": AV2_ID, "note": "focal_track_without_rows",
                           "detail": f"focal track '138951' has no rows in scenario_{AV2_ID}.parquet"}]
    assert m["counts"]["samples_written"] == 1  # the scored track still makes its sample


# -------------------------------------------------------------------------------------- D17

def test_d17_tilde_in_a_quoted_input_glob_is_expanded(tmp_path):
    home = tmp_path / "home"
    (home / "womd" / "training").mkdir(parents=True)
    shutil.copy(WOMD, home / "womd" / "training" / "training.tfrecord-00000-of-01000")
    res = cli("womd", "--input", "~/womd/training/*.tfrecord*", "--output", "~/cache", env={"HOME": str(home)})
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["scenes_read"] == 1 and (home / "cache" / "manifest.json").is_file()
