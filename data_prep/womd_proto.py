"""WOMD `Scenario` protos read message by message: the enum tables, the map, the states and the
traffic lights. The reference the fast wire-format decoder (`data_prep.womd_wire`) is tested against,
and its fallback; `data_prep.womd` turns either into a `Scene`.
"""

from __future__ import annotations

import operator

import numpy as np
from waymo_open_dataset.protos import scenario_pb2

from unitraj_awta.scene import PolylineType, close_polygon, map_fields

# Waymo enums -> ours. Lane and road-line numbering differ from `PolylineType`, so map explicitly.
LANE_TYPES = {
    0: PolylineType.LANE_UNDEFINED,
    1: PolylineType.LANE_FREEWAY,
    2: PolylineType.LANE_SURFACE_STREET,
    3: PolylineType.LANE_BIKE,
}
ROAD_LINE_TYPES = {
    0: PolylineType.ROAD_LINE_UNKNOWN,
    1: PolylineType.ROAD_LINE_BROKEN_SINGLE_WHITE,
    2: PolylineType.ROAD_LINE_SOLID_SINGLE_WHITE,
    3: PolylineType.ROAD_LINE_SOLID_DOUBLE_WHITE,
    4: PolylineType.ROAD_LINE_BROKEN_SINGLE_YELLOW,
    5: PolylineType.ROAD_LINE_BROKEN_DOUBLE_YELLOW,
    6: PolylineType.ROAD_LINE_SOLID_SINGLE_YELLOW,
    7: PolylineType.ROAD_LINE_SOLID_DOUBLE_YELLOW,
    8: PolylineType.ROAD_LINE_PASSING_DOUBLE_YELLOW,
}
# We have no "unknown road edge": an edge of unknown kind is still a physical boundary.
ROAD_EDGE_TYPES = {
    0: PolylineType.ROAD_EDGE_BOUNDARY,
    1: PolylineType.ROAD_EDGE_BOUNDARY,
    2: PolylineType.ROAD_EDGE_MEDIAN,
}
POLYGON_TYPES = {
    "crosswalk": PolylineType.CROSSWALK,
    "speed_bump": PolylineType.SPEED_BUMP,
    "driveway": PolylineType.DRIVEWAY,
}
#: MapFeature oneof member with a `type` enum -> (its table, the type of a value newer than the table)
_ENUM_TYPES = {
    "lane": (LANE_TYPES, PolylineType.LANE_UNDEFINED),
    "road_line": (ROAD_LINE_TYPES, PolylineType.ROAD_LINE_UNKNOWN),
    "road_edge": (ROAD_EDGE_TYPES, PolylineType.ROAD_LINE_UNKNOWN),
}
#: MapFeature oneof member -> the name of its repeated MapPoint field (a stop sign has one `position`)
GEOMETRY_FIELDS = {"lane": "polyline", "road_line": "polyline", "road_edge": "polyline",
                   "crosswalk": "polygon", "speed_bump": "polygon", "driveway": "polygon"}
#: the ObjectState fields in the column order of the [A, T, 10] state array
STATE_FIELDS = ("center_x", "center_y", "center_z", "length", "width", "height", "heading",
                "velocity_x", "velocity_y", "valid")
_STATE_ROW = operator.attrgetter(*STATE_FIELDS)


def feature_type(kind: str | None, member) -> PolylineType | None:
    """Our type of a map feature whose oneof member `kind` is `member`; None for a kind newer than our
    protos (or none set). An enum value newer than our tables keeps its geometry, type unknown."""
    if kind in _ENUM_TYPES:
        table, newer = _ENUM_TYPES[kind]
        return table.get(member.type, newer)
    if kind == "stop_sign":
        return PolylineType.STOP_SIGN
    return POLYGON_TYPES.get(kind) if kind is not None else None


def _points(msgs) -> np.ndarray:
    """[n, 3] float64 from a repeated MapPoint."""
    return np.array([(p.x, p.y, p.z) for p in msgs], dtype=np.float64).reshape(-1, 3)


def map_arrays(scenario: scenario_pb2.Scenario) -> tuple[list[np.ndarray], list[int], list[int]]:
    """Polylines [n, 3] float64 (polygons closed), types and ids of every map feature with geometry,
    in proto order."""
    polylines, types, ids = [], [], []
    for feature in scenario.map_features:
        kind = feature.WhichOneof("feature_data")
        member = getattr(feature, kind) if kind is not None else None
        ptype = feature_type(kind, member)
        if ptype is None:
            continue
        if kind == "stop_sign":
            p = member.position
            pts = np.array([[p.x, p.y, p.z]], np.float64)
        else:
            pts = _points(getattr(member, GEOMETRY_FIELDS[kind]))
            if kind in POLYGON_TYPES:
                pts = close_polygon(pts)
        if len(pts) == 0:  # no geometry: nothing for the sample builder to use
            continue
        polylines.append(pts)
        types.append(int(ptype))
        ids.append(int(feature.id))
    return polylines, types, ids


def reference_map(scenario: scenario_pb2.Scenario) -> dict[str, np.ndarray]:
    """The map fields of the `Scene` (`unitraj_awta.scene.map_fields`), message by message."""
    return map_fields(*map_arrays(scenario))


def reference_states(scenario: scenario_pb2.Scenario, A: int, T: int) -> np.ndarray:
    """[A, T, 10] float64 state rows (`STATE_FIELDS`) read message by message."""
    states = np.zeros((A, T, 10), np.float64)
    for i, track in enumerate(scenario.tracks):
        states[i] = [_STATE_ROW(s) for s in track.states]
    return states


def signals(scenario, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`signals_reference` with the stop point read once per lane (its last lane state), not per frame."""
    frames, lanes, states, last = [], [], [], {}
    for t, dyn in enumerate(scenario.dynamic_map_states[:T]):
        for ls in dyn.lane_states:
            lane = ls.lane
            frames.append(t)
            lanes.append(lane)
            states.append(ls.state)
            last[lane] = ls
    lane_ids = np.array(sorted(last), np.int64)
    out = np.zeros((T, len(lane_ids)), np.int8)
    if frames:
        out[np.asarray(frames, np.int64), np.searchsorted(lane_ids, np.asarray(lanes, np.int64))] = \
            np.asarray(states, np.int64)
    stops = [last[int(lane)].stop_point for lane in lane_ids]
    points = np.array([(p.x, p.y, p.z) for p in stops], np.float32).reshape(-1, 3)
    return lane_ids, out, points


def signals_reference(scenario: scenario_pb2.Scenario, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Traffic lights: (lane ids [S] sorted, states [T, S] int8 `SignalState`, stop points [S, 3]).

    A signal is every controlled lane that appears in any frame; a frame where it is absent reads
    UNKNOWN (WOMD's own "no information"). The stop point is the last one given for that lane.
    """
    entries = []  # (frame, lane, state)
    stop: dict[int, tuple[float, float, float]] = {}
    for t, dyn in enumerate(scenario.dynamic_map_states[:T]):
        for ls in dyn.lane_states:
            entries.append((t, int(ls.lane), int(ls.state)))
            stop[int(ls.lane)] = (ls.stop_point.x, ls.stop_point.y, ls.stop_point.z)
    lane_ids = np.array(sorted(stop), np.int64)
    states = np.zeros((T, len(lane_ids)), np.int8)
    if entries:
        e = np.asarray(entries, np.int64)
        states[e[:, 0], np.searchsorted(lane_ids, e[:, 1])] = e[:, 2]
    points = np.array([stop[int(lane)] for lane in lane_ids], np.float32).reshape(-1, 3)
    return lane_ids, states, points
