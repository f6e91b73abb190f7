"""`Scene` -> a ScenarioNet database (UniTraj's input format), for benchmarks against UniTraj on the
very scenes our other readers read (e.g. the real WOMD scenario as ScenarioNet would hold it).

Writes what UniTraj's `BaseDataset.preprocess` reads: `tracks` (type + per-frame state), `map_features`
(lanes / lines / edges as `polyline`, crosswalks and speed bumps as `polygon`, stop signs as `position`),
`dynamic_map_states`, and `metadata` with `ts`, `sdc_id`, `dataset`, `scenario_id` and the per-track
`object_summary` MetaDrive computes (track length, valid length, moving distance over the valid
frames). `tracks_to_predict` is written only when asked, so a reader's filter can be exercised.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np

from data_prep.scenarionet import MAPPING_FILE, SUMMARY_FILE
from unitraj_awta.data.samples import path_length
from unitraj_awta.scene import ObjectType, PolylineType, Scene

_P = PolylineType
#: our polyline type -> MetaDrive's type string
MAP_TYPE_NAMES = {
    _P.LANE_UNDEFINED: "LANE_UNKNOWN", _P.LANE_FREEWAY: "LANE_FREEWAY",
    _P.LANE_SURFACE_STREET: "LANE_SURFACE_STREET", _P.LANE_BIKE: "LANE_BIKE_LANE", _P.DRIVEWAY: "DRIVEWAY",
    _P.ROAD_LINE_UNKNOWN: "UNKNOWN_LINE", _P.ROAD_EDGE_BOUNDARY: "ROAD_EDGE_BOUNDARY",
    _P.ROAD_EDGE_MEDIAN: "ROAD_EDGE_MEDIAN", _P.STOP_SIGN: "STOP_SIGN", _P.CROSSWALK: "CROSSWALK",
    _P.SPEED_BUMP: "SPEED_BUMP", _P.DRIVABLE_AREA: "DRIVABLE_AREA",
    **{t: t.name for t in _P if t.name.startswith("ROAD_LINE_") and t != _P.ROAD_LINE_UNKNOWN},
}
_POLYGONS = {_P.CROSSWALK, _P.SPEED_BUMP, _P.DRIVABLE_AREA}


def scenarionet_dict(scene: Scene, with_tracks_to_predict: bool = False) -> dict:
    """One ScenarioNet scenario dict of `scene` (float64 arrays, as ScenarioNet's converters write)."""
    T = scene.num_frames
    moving = path_length(scene)
    tracks, summary = {}, {}
    for i, tid in enumerate(scene.track_ids):
        tid = str(tid)
        v = scene.valid[i]
        tracks[tid] = {
            "type": ObjectType(int(scene.object_type[i])).name,
            "state": {"position": scene.positions[i].astype(np.float64),
                      "velocity": scene.velocities[i].astype(np.float64),
                      "heading": scene.headings[i].astype(np.float64),
                      "length": scene.sizes[i, :, 0].astype(np.float64),
                      "width": scene.sizes[i, :, 1].astype(np.float64),
                      "height": scene.sizes[i, :, 2].astype(np.float64),
                      "valid": v.astype(np.float64)},
            "metadata": {"track_length": T, "type": ObjectType(int(scene.object_type[i])).name, "object_id": tid},
        }
        summary[tid] = {"type": ObjectType(int(scene.object_type[i])).name, "object_id": tid, "track_length": T,
                        "moving_distance": float(moving[i]), "valid_length": int(v.sum()),
                        "continuous_valid_length": int(np.argmin(np.append(v[np.argmax(v):], False)))}
    features = {}
    for j in range(scene.num_polylines):
        t = PolylineType(int(scene.map_types[j]))
        pts = scene.polyline(j).astype(np.float64)
        key = str(int(scene.map_ids[j]))
        if t == _P.STOP_SIGN:
            features[key] = {"type": MAP_TYPE_NAMES[t], "position": pts[0], "lane": []}
        elif t in _POLYGONS:
            features[key] = {"type": MAP_TYPE_NAMES[t], "polygon": pts}
        else:
            features[key] = {"type": MAP_TYPE_NAMES[t], "polyline": pts}
    sdc = scene.track_ids[np.flatnonzero(scene.is_sdc)[0]] if scene.is_sdc.any() else scene.track_ids[0]
    meta = {"scenario_id": str(scene.scenario_id), "id": str(scene.scenario_id), "dataset": scene.source,
            "ts": scene.timestamps.astype(np.float64), "sdc_id": str(sdc), "object_summary": summary,
            "current_time_index": int(scene.current_index), "coordinate": "right-handed"}
    if with_tracks_to_predict:
        meta["tracks_to_predict"] = {str(scene.track_ids[i]): {"track_index": int(i), "track_id": str(scene.track_ids[i]),
                                                            "difficulty": 0, "object_type": ObjectType(int(scene.object_type[i])).name}
                                     for i in np.flatnonzero(scene.to_predict)}
    return {"id": str(scene.scenario_id), "version": "unitraj_awta", "length": T, "tracks": tracks,
            "map_features": features, "dynamic_map_states": {}, "metadata": meta}


def write_scenarionet_database(scenes: list[Scene], out_dir: str | os.PathLike,
                               with_tracks_to_predict: bool = False) -> Path:
    """A ScenarioNet database folder with one `sd_<id>.pkl` per scene, its summary and mapping."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary, mapping = {}, {}
    for scene in scenes:
        name = f"sd_{scene.source}_{scene.scenario_id}.pkl"
        sd = scenarionet_dict(scene, with_tracks_to_predict)
        with open(out / name, "wb") as f:
            pickle.dump(sd, f)
        summary[name], mapping[name] = sd["metadata"], ""
    with open(out / SUMMARY_FILE, "wb") as f:
        pickle.dump(summary, f)
    with open(out / MAPPING_FILE, "wb") as f:
        pickle.dump(mapping, f)
    return out
