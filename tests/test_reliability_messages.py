"""Issue 14, clear messages: malformed map JSON and ScenarioNet metadata name the fault (D22), ids
print as ids, not np.str_('...') (D23), and an --input file where a folder is needed says so (D24)."""

from __future__ import annotations

import pickle

import numpy as np

from data_prep.av2 import Av2Source
from data_prep.scenarionet import ScenarioNetSource
from tests.helpers.real_data_copies import AV2_ID, SN_MINI, av2_copy, cli, copy_tree, edit_av2_table


def _read_one(source, item):
    (got,) = list(source.read(item))
    return got


# -------------------------------------------------------------------------------------- D22

def test_d22_map_json_that_is_a_list_is_named(tmp_path):
    split = av2_copy(tmp_path)
    (split / AV2_ID / f"log_map_archive_{AV2_ID}.json").write_text("[]")
    fail = _read_one(Av2Source(split), str(split / AV2_ID))
    assert fail.record == AV2_ID
    assert fail.reason == (f"scene '{AV2_ID}' (av2): map JSON log_map_archive_{AV2_ID}.json: expected an "
                           "object with ['lane_segments', 'pedestrian_crossings', 'drivable_areas'], got a list")


def test_d22_map_json_with_a_section_of_the_wrong_kind_is_named(tmp_path):
    split = av2_copy(tmp_path)
    (split / AV2_ID / f"log_map_archive_{AV2_ID}.json").write_text(
        '{"lane_segments": [], "pedestrian_crossings": {}, "drivable_areas": {}}')
    fail = _read_one(Av2Source(split), str(split / AV2_ID))
    assert "'lane_segments' must be an object of id -> entry, got a list" in fail.reason


def test_d22_scenarionet_metadata_as_a_string_is_named(tmp_path):
    db = copy_tree(SN_MINI, tmp_path / "db")
    path = sorted(db.glob("sd_*.pkl"))[0]
    with open(path, "rb") as f:
        sd = pickle.load(f)
    sd["metadata"] = "not a dict"
    with open(path, "wb") as f:
        pickle.dump(sd, f)
    fail = _read_one(ScenarioNetSource(db), str(path))
    assert fail.reason == "not a ScenarioNet scenario: 'metadata' is a str, expected a dict"


# -------------------------------------------------------------------------------------- D23

def test_d23_track_ids_print_as_plain_strings(tmp_path):
    split = av2_copy(tmp_path)

    def bad_category(cols):
        cols["object_category"] = np.where(cols["track_id"] == "138951", 9, cols["object_category"])
        return cols

    edit_av2_table(split, bad_category)
    fail = _read_one(Av2Source(split), str(split / AV2_ID))
    assert "np.str_" not in fail.reason
    assert fail.reason == f"scene '{AV2_ID}' (av2): track '138951': unknown object_category 9"


def test_d23_scene_validation_prints_plain_ids():
    from tests.helpers.known_scenes import straight_scene
    from unitraj_awta.scene import SceneError

    scene = straight_scene()
    scene.scenario_id = np.str_("138951")
    scene.positions[0, scene.current_index, 0] = np.nan
    try:
        scene.validate()
    except SceneError as e:
        assert "np.str_" not in str(e) and str(e).startswith("scene '138951'")
    else:
        raise AssertionError("a non-finite valid position must be refused")


# -------------------------------------------------------------------------------------- D24

def test_d24_av2_input_file_is_not_called_a_missing_directory(tmp_path):
    split = av2_copy(tmp_path)
    parquet = split / AV2_ID / f"scenario_{AV2_ID}.parquet"
    res = cli("av2", "--input", str(parquet), "--output", str(tmp_path / "c"))
    assert res.returncode == 2 and "does not exist" not in res.stderr
    assert f"not a file: {parquet}" in res.stderr and "scenario directory" in res.stderr


def test_d24_scenarionet_input_file_is_not_called_a_missing_directory(tmp_path):
    db = copy_tree(SN_MINI, tmp_path / "db")
    res = cli("scenarionet", "--input", str(db / "dataset_summary.pkl"), "--output", str(tmp_path / "c"))
    assert res.returncode == 2 and "does not exist" not in res.stderr
    assert f"must be a database directory (with dataset_summary.pkl), not a file: {db / 'dataset_summary.pkl'}" \
        in res.stderr


def test_scenarionet_help_keeps_the_trusted_input_warning():
    res = cli("scenarionet", "--help")
    assert res.returncode == 0 and "TRUSTED input only" in res.stdout and "pickle" in res.stdout
