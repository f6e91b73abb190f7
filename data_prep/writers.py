"""Exporters of any `Scene` to the raw formats, so the readers can be tested at any scale.

- AV2: `write_av2_scenario` writes `<dir>/<scenario_id>/scenario_<id>.parquet` with av2's own
  serializer and `log_map_archive_<id>.json` in the format `ArgoverseStaticMap.from_json` reads.
- WOMD: `scene_to_womd_proto` builds a `Scenario` proto; `write_womd_tfrecord` frames protos with
  our CRC-checked TFRecord writer.

What each format cannot hold is dropped or approximated (docs/datasets.md has the table):
AV2 keeps 2D tracks only (no z, no sizes; the SDC is renamed "AV"; tracks with no valid frame are
dropped), lanes become lane segments with boundaries offset +-half a lane width (mark type NONE),
crosswalks become quadrilaterals, drivable areas stay; road lines, road edges, stop signs, speed bumps
and driveways have no AV2 form. WOMD keeps everything but drivable areas; track ids must be
integers (else tracks are numbered 0..A-1).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from unitraj_awta.scene import LANE_TYPES, ObjectType, PolylineType, Scene, TrackRole

#: half lane width (m) used to make AV2 lane boundaries from a centerline
HALF_LANE_WIDTH = 1.75
HALF_BIKE_LANE_WIDTH = 0.9


# ---------------------------------------------------------------------------------------------- AV2

_AV2_OBJECT_TYPES = {
    ObjectType.VEHICLE: "vehicle",
    ObjectType.PEDESTRIAN: "pedestrian",
    ObjectType.CYCLIST: "cyclist",
    ObjectType.OTHER: "unknown",
    ObjectType.UNSET: "unknown",
}


def _json_points(points: np.ndarray) -> list[dict]:
    return [{"x": float(x), "y": float(y), "z": float(z)} for x, y, z in np.asarray(points, np.float64)]


def _offset_boundaries(center: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right boundaries [n, 3] at +-half_width along the xy normal of a centerline [n, 3]."""
    c = np.asarray(center, np.float64)
    tangent = np.gradient(c[:, :2], axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # left of the driving direction
    offset = np.concatenate([normal * half_width, np.zeros((len(c), 1))], axis=1)
    return c + offset, c - offset


def _quadrilateral(polygon: np.ndarray) -> np.ndarray:
    """[4, 3] corners p0..p3 of a polygon: itself if it has 4 corners, else its oriented bounding box."""
    p = np.asarray(polygon, np.float64)
    if len(p) >= 2 and np.array_equal(p[0], p[-1]):
        p = p[:-1]
    if len(p) == 4:
        return p
    center = p[:, :2].mean(0)
    xy = p[:, :2] - center
    axes = np.linalg.svd(xy, full_matrices=False)[2]  # rows: principal directions
    proj = xy @ axes.T
    lo, hi = proj.min(0), proj.max(0)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]) @ axes + center
    return np.concatenate([corners, np.full((4, 1), p[:, 2].mean())], axis=1)


def _unique_ids(scene: Scene) -> np.ndarray:
    ids = np.asarray(scene.map_ids, np.int64)
    if len(np.unique(ids)) == len(ids) and (ids >= 0).all():
        return ids
    return np.arange(len(ids), dtype=np.int64)


def av2_map_json(scene: Scene) -> dict:
    """The scene's map as the dict that `ArgoverseStaticMap.from_json` reads."""
    ids = _unique_ids(scene)
    lanes, crossings, areas = {}, {}, {}
    for i in range(scene.num_polylines):
        ptype, pts, pid = int(scene.map_types[i]), scene.polyline(i), int(ids[i])
        if ptype in LANE_TYPES and len(pts) >= 2:
            bike = ptype == PolylineType.LANE_BIKE
            left, right = _offset_boundaries(pts, HALF_BIKE_LANE_WIDTH if bike else HALF_LANE_WIDTH)
            lanes[str(pid)] = {
                "id": pid, "is_intersection": False, "lane_type": "BIKE" if bike else "VEHICLE",
                "centerline": _json_points(pts),
                "left_lane_boundary": _json_points(left), "right_lane_boundary": _json_points(right),
                "left_lane_mark_type": "NONE", "right_lane_mark_type": "NONE",
                "left_neighbor_id": None, "right_neighbor_id": None, "predecessors": [], "successors": [],
            }
        elif ptype == PolylineType.CROSSWALK and len(pts) >= 3:
            q = _quadrilateral(pts)
            # av2's polygon is edge1[0], edge1[1], edge2[1], edge2[0]: that gives back p0, p1, p2, p3
            crossings[str(pid)] = {"id": pid, "edge1": _json_points(q[[0, 1]]), "edge2": _json_points(q[[3, 2]])}
        elif ptype == PolylineType.DRIVABLE_AREA and len(pts) >= 3:
            # AV2 stores the open ring; av2's loader appends the first vertex again
            ring = pts[:-1] if np.array_equal(pts[0], pts[-1]) else pts
            areas[str(pid)] = {"id": pid, "area_boundary": _json_points(ring)}
    return {"drivable_areas": areas, "lane_segments": lanes, "pedestrian_crossings": crossings}


def av2_track_ids(scene: Scene) -> np.ndarray:
    """[A] str: the ids the AV2 export uses (the SDC becomes "AV", AV2's ego id)."""
    ids = [str(t) for t in scene.track_ids]
    if scene.is_sdc.any():
        if any(t == "AV" and not sdc for t, sdc in zip(ids, scene.is_sdc)):
            raise ValueError("a track other than the SDC is named 'AV'")
        ids[int(np.flatnonzero(scene.is_sdc)[0])] = "AV"
    return np.array(ids, dtype=str)


def write_av2_scenario(scene: Scene, output_dir: str | os.PathLike) -> Path:
    """Write `scene` as an AV2 scenario directory under `output_dir`; return that directory.

    Tracks: 2D positions, headings, velocities of valid frames; `observed` = frame <= current_index;
    category = role; object types VEHICLE/PEDESTRIAN/CYCLIST -> vehicle/pedestrian/cyclist, others
    "unknown". Timestamps: `meta["start_timestamp_ns"]` (default 0) + scene seconds.
    """
    from av2.datasets.motion_forecasting.data_schema import (
        ArgoverseScenario,
        ObjectState,
        Track,
        TrackCategory,
    )
    from av2.datasets.motion_forecasting.data_schema import ObjectType as Av2ObjectType
    from av2.datasets.motion_forecasting.scenario_serialization import (
        serialize_argoverse_scenario_parquet,
    )

    sid = str(scene.scenario_id)
    out = Path(output_dir) / sid
    out.mkdir(parents=True, exist_ok=True)
    ids = av2_track_ids(scene)
    tracks = []
    for i in range(scene.num_tracks):
        frames = np.flatnonzero(scene.valid[i])
        if len(frames) == 0:  # AV2 stores states, not tracks: an empty track has no rows
            continue
        pos = scene.positions[i].astype(np.float64)
        vel = scene.velocities[i].astype(np.float64)
        head = scene.headings[i].astype(np.float64)
        states = [ObjectState(observed=bool(t <= scene.current_index), timestep=int(t),
                              position=(pos[t, 0], pos[t, 1]), heading=head[t], velocity=(vel[t, 0], vel[t, 1]))
                  for t in frames]
        otype = Av2ObjectType(_AV2_OBJECT_TYPES.get(ObjectType(int(scene.object_type[i])), "unknown"))
        tracks.append(Track(track_id=str(ids[i]), object_states=states, object_type=otype,
                            category=TrackCategory(int(scene.role[i]))))
    focal = np.flatnonzero(scene.role == TrackRole.FOCAL)
    if len(focal) == 0:
        focal = np.flatnonzero(scene.to_predict)
    focal_id = str(ids[focal[0]]) if len(focal) else (str(ids[0]) if len(ids) else "")
    start_ns = float(scene.meta.get("start_timestamp_ns", 0.0))
    ts_ns = np.round(start_ns + (scene.timestamps - scene.timestamps[0]) * 1e9).astype(np.int64)
    map_id = scene.meta.get("map_id")
    scenario = ArgoverseScenario(
        scenario_id=sid, timestamps_ns=ts_ns, tracks=tracks, focal_track_id=focal_id,
        city_name=str(scene.meta.get("city", "synthetic")),
        map_id=int(map_id) if map_id is not None else None,
        slice_id=str(scene.meta["slice_id"]) if "slice_id" in scene.meta else None,
    )
    serialize_argoverse_scenario_parquet(out / f"scenario_{sid}.parquet", scenario)
    with open(out / f"log_map_archive_{sid}.json", "w") as f:
        json.dump(av2_map_json(scene), f)
    return out


# --------------------------------------------------------------------------------------------- WOMD

def womd_track_ids(scene: Scene) -> np.ndarray:
    """[A] int64: the scene's track ids if all are int32 integers, else 0..A-1."""
    try:
        ids = np.array([int(t) for t in scene.track_ids], np.int64)
        if len(ids) and (ids.min() < -(2 ** 31) or ids.max() >= 2 ** 31 or len(np.unique(ids)) != len(ids)):
            raise ValueError
        return ids
    except ValueError:
        return np.arange(scene.num_tracks, dtype=np.int64)


def scene_to_womd_proto(scene: Scene):
    """The scene as a `waymo.open_dataset.Scenario` proto (invalid states hold -1, as in WOMD)."""
    from waymo_open_dataset.protos import scenario_pb2

    from data_prep.womd_proto import LANE_TYPES as W_LANES
    from data_prep.womd_proto import ROAD_LINE_TYPES as W_LINES

    lane_enum = {int(v): k for k, v in W_LANES.items()}
    line_enum = {int(v): k for k, v in W_LINES.items()}
    edge_enum = {int(PolylineType.ROAD_EDGE_BOUNDARY): 1, int(PolylineType.ROAD_EDGE_MEDIAN): 2}
    polygon_field = {int(PolylineType.CROSSWALK): "crosswalk", int(PolylineType.SPEED_BUMP): "speed_bump",
                     int(PolylineType.DRIVEWAY): "driveway"}

    sc = scenario_pb2.Scenario()
    sc.scenario_id = str(scene.scenario_id)
    sc.timestamps_seconds.extend(np.asarray(scene.timestamps, np.float64).tolist())
    sc.current_time_index = int(scene.current_index)
    ids = womd_track_ids(scene)
    T = scene.num_frames
    for i in range(scene.num_tracks):
        tr = sc.tracks.add()
        tr.id = int(ids[i])
        tr.object_type = int(scene.object_type[i])
        p, s, h, v = (scene.positions[i].astype(np.float64), scene.sizes[i].astype(np.float64),
                      scene.headings[i].astype(np.float64), scene.velocities[i].astype(np.float64))
        for t in range(T):
            st = tr.states.add()
            if scene.valid[i, t]:
                st.center_x, st.center_y, st.center_z = p[t]
                st.length, st.width, st.height = s[t]
                st.heading = h[t]
                st.velocity_x, st.velocity_y = v[t]
                st.valid = True
            else:
                st.center_x = st.center_y = st.center_z = -1.0
                st.length = st.width = st.height = st.heading = st.velocity_x = st.velocity_y = -1.0
    sdc = np.flatnonzero(scene.is_sdc)
    sc.sdc_track_index = int(sdc[0]) if len(sdc) else -1
    for i in np.flatnonzero(scene.to_predict):
        sc.tracks_to_predict.add(track_index=int(i))
    if scene.objects_of_interest is not None:
        sc.objects_of_interest.extend(int(ids[i]) for i in np.flatnonzero(scene.objects_of_interest))

    for i in range(scene.num_polylines):
        ptype, pts = int(scene.map_types[i]), scene.polyline(i).astype(np.float64)
        if ptype == PolylineType.DRIVABLE_AREA or len(pts) == 0:
            continue  # WOMD has no drivable-area feature
        feat = sc.map_features.add()
        feat.id = int(scene.map_ids[i])
        if ptype in lane_enum:
            feat.lane.type = lane_enum[ptype]
            target = feat.lane.polyline
        elif ptype in line_enum:
            feat.road_line.type = line_enum[ptype]
            target = feat.road_line.polyline
        elif ptype in edge_enum:
            feat.road_edge.type = edge_enum[ptype]
            target = feat.road_edge.polyline
        elif ptype == PolylineType.STOP_SIGN:
            feat.stop_sign.position.x, feat.stop_sign.position.y, feat.stop_sign.position.z = pts[0]
            continue
        else:
            if len(pts) >= 2 and np.array_equal(pts[0], pts[-1]):
                pts = pts[:-1]  # WOMD polygons are implicitly closed
            target = getattr(feat, polygon_field[ptype]).polygon
        for x, y, z in pts:
            target.add(x=x, y=y, z=z)

    S = len(scene.signal_lane_ids)
    for t in range(T):
        dyn = sc.dynamic_map_states.add()
        for j in range(S if scene.signal_states is not None else 0):
            ls = dyn.lane_states.add(lane=int(scene.signal_lane_ids[j]), state=int(scene.signal_states[t, j]))
            if scene.signal_points is not None:
                ls.stop_point.x, ls.stop_point.y, ls.stop_point.z = scene.signal_points[j].astype(np.float64)
    return sc


def write_womd_tfrecord(path: str | os.PathLike, scenes: Iterable[Scene]) -> list[int]:
    """Write scenes as a TFRecord of `Scenario` protos; return each record's byte offset."""
    from data_prep.tfrecord import write_records

    return write_records(path, (scene_to_womd_proto(s).SerializeToString() for s in scenes))
