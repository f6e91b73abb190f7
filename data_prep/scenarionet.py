"""ScenarioNet database reader: `dataset_summary.pkl`, `dataset_mapping.pkl`, `sd_*.pkl` -> `Scene`.

ScenarioNet (UniTraj's input format) stores each scenario as a pickled dict of numpy arrays and
lists (`tracks`, `map_features`, `dynamic_map_states`, `metadata`). A database maps every scenario
file to the folder that holds it (`dataset_mapping.pkl`, paths relative to the database), which is
how merged databases nest others. One work item per scenario file.

SECURITY: files are read with `pickle`, which runs code from the file. Read only databases you trust.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from data_prep.source import DirectorySource, Failure
from unitraj_awta.scene import (
    ObjectType,
    PolylineType,
    Scene,
    SceneError,
    SignalState,
    TrackRole,
    close_polygon,
    map_fields,
)

SUMMARY_FILE = "dataset_summary.pkl"
MAPPING_FILE = "dataset_mapping.pkl"

#: current frame when the metadata has no `current_time_index` (ScenarioNet's WOMD and AV2 converters
#: write one): the official index of the dataset, else UniTraj's (2 s of history, index 20, which
#: is also nuScenes' 2 s of history).
DEFAULT_CURRENT_INDEX = {"waymo": 10, "womd": 10, "av2": 49, "argoverse2": 49}
FALLBACK_CURRENT_INDEX = 20

OBJECT_TYPES = {
    "UNSET": ObjectType.UNSET,
    "VEHICLE": ObjectType.VEHICLE,
    "PEDESTRIAN": ObjectType.PEDESTRIAN,
    "CYCLIST": ObjectType.CYCLIST,
    "OTHER": ObjectType.OTHER,
}  # anything else (TRAFFIC_CONE, TRAFFIC_BARRIER, TRAFFIC_OBJECT, ...) is OTHER
_OBJECT_TYPE_VALUES = {name: int(t) for name, t in OBJECT_TYPES.items()}

_P = PolylineType
MAP_TYPES: dict[str, PolylineType] = {
    "LANE_SURFACE_STREET": _P.LANE_SURFACE_STREET,
    "LANE_SURFACE_UNSTRUCTURE": _P.LANE_SURFACE_STREET,
    "LANE_FREEWAY": _P.LANE_FREEWAY,
    "LANE_BIKE_LANE": _P.LANE_BIKE,
    "LANE_UNKNOWN": _P.LANE_UNDEFINED,
    "UNKNOWN_LINE": _P.ROAD_LINE_UNKNOWN,
    "ROAD_LINE_UNKNOWN": _P.ROAD_LINE_UNKNOWN,
    # MetaDrive writes "UNKNOWN" both for WOMD road lines and road edges of unknown type
    "UNKNOWN": _P.ROAD_LINE_UNKNOWN,
    "ROAD_LINE_BROKEN_SINGLE_WHITE": _P.ROAD_LINE_BROKEN_SINGLE_WHITE,
    "ROAD_LINE_SOLID_SINGLE_WHITE": _P.ROAD_LINE_SOLID_SINGLE_WHITE,
    "ROAD_LINE_SOLID_DOUBLE_WHITE": _P.ROAD_LINE_SOLID_DOUBLE_WHITE,
    "ROAD_LINE_BROKEN_SINGLE_YELLOW": _P.ROAD_LINE_BROKEN_SINGLE_YELLOW,
    "ROAD_LINE_BROKEN_DOUBLE_YELLOW": _P.ROAD_LINE_BROKEN_DOUBLE_YELLOW,
    "ROAD_LINE_SOLID_SINGLE_YELLOW": _P.ROAD_LINE_SOLID_SINGLE_YELLOW,
    "ROAD_LINE_SOLID_DOUBLE_YELLOW": _P.ROAD_LINE_SOLID_DOUBLE_YELLOW,
    "ROAD_LINE_PASSING_DOUBLE_YELLOW": _P.ROAD_LINE_PASSING_DOUBLE_YELLOW,
    "ROAD_EDGE_BOUNDARY": _P.ROAD_EDGE_BOUNDARY,
    "ROAD_EDGE_MEDIAN": _P.ROAD_EDGE_MEDIAN,
    "ROAD_EDGE_SIDEWALK": _P.ROAD_EDGE_BOUNDARY,  # a sidewalk polygon's outline is a physical edge
    "STOP_SIGN": _P.STOP_SIGN,
    "CROSSWALK": _P.CROSSWALK,
    "SPEED_BUMP": _P.SPEED_BUMP,
    "DRIVEWAY": _P.DRIVEWAY,
    "DRIVABLE_AREA": _P.DRIVABLE_AREA,
}

# MetaDrive's simplified light colours (nuPlan) next to WOMD's lane states
SIGNAL_STATES = {s.name: s for s in SignalState}
SIGNAL_STATES.update({f"LANE_STATE_{s.name}": s for s in SignalState})
SIGNAL_STATES.update({
    "TRAFFIC_LIGHT_RED": SignalState.STOP,
    "TRAFFIC_LIGHT_YELLOW": SignalState.CAUTION,
    "TRAFFIC_LIGHT_GREEN": SignalState.GO,
    "TRAFFIC_LIGHT_UNKNOWN": SignalState.UNKNOWN,
})


def feature_id(key) -> int:
    """int64 map id of a ScenarioNet feature / lane key: the integer itself when it is one (WOMD, AV2),
    else a stable 63-bit hash of the string (nuScenes uses tokens such as UUIDs and "boundary_3")."""
    s = str(key)
    if s.lstrip("-").isdigit() and -(2 ** 63) <= int(s) < 2 ** 63:
        return int(s)
    return int.from_bytes(hashlib.blake2b(s.encode(), digest_size=8).digest(), "little") & (2 ** 63 - 1)


def _points(value, kind: str, key) -> np.ndarray:
    """[n, 2] or [n, 3] float64 from a list / array of 2D or 3D points of the `kind` ("map feature",
    "signal") `key`, which an error names."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 3))
    if arr.ndim == 1 and arr.shape[0] in (2, 3):  # a single point (stop sign position)
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise SceneError(f"{kind} {key!r}: expected [n, 2|3] points, got shape {arr.shape}")
    return arr


def _points3(value, kind: str, key) -> np.ndarray:
    """[n, 3] float64 from a list / array of 2D or 3D points (z = 0 when absent); see `_points`."""
    arr = _points(value, kind, key)
    if arr.shape[1] == 2:
        arr = np.concatenate([arr, np.zeros((len(arr), 1))], axis=1)
    return arr


def _per_frame(state: dict, key: str, T: int, width: int, tid: str) -> np.ndarray:
    """state[key] as [T, width] float64, accepting [T], [T, 1] and [T, width] (and lists)."""
    if key not in state:
        raise SceneError(f"track {tid!r}: missing state {key!r}")
    arr = np.asarray(state[key], dtype=np.float64)
    if arr.shape[0] != T:
        raise SceneError(f"track {tid!r}: state {key!r} has {arr.shape[0]} frames, expected {T}")
    arr = arr.reshape(T, -1)
    if arr.shape[1] == width:
        return arr
    if key == "position" and arr.shape[1] == 2:
        return np.concatenate([arr, np.zeros((T, 1))], axis=1)
    raise SceneError(f"track {tid!r}: state {key!r} has shape {np.shape(state[key])}, expected ({T}, {width})")


def _stacked(states: list[dict], key: str, T: int, width: int) -> np.ndarray | None:
    """Every track's state[key] as [A, T, width] float64 in one go, when all are numeric arrays of one
    shape that `_per_frame` accepts; else None (the per-track path then reads them, or says what is
    wrong). A missing key is None too."""
    try:
        cols = [st[key] for st in states]
        if all(type(c) is np.ndarray for c in cols) and len({c.shape for c in cols}) == 1:
            arr = np.concatenate(cols).reshape((len(cols),) + cols[0].shape)  # np.stack, faster
        else:
            arr = np.stack(cols)
    except (KeyError, ValueError, TypeError):
        return None
    if arr.dtype.kind not in "biuf" or arr.ndim < 2 or arr.shape[1] != T:
        return None
    arr = arr.reshape(arr.shape[0], T, -1).astype(np.float64, copy=False)
    if arr.shape[2] == width:
        return arr
    if key == "position" and arr.shape[2] == 2:
        return np.concatenate([arr, np.zeros(arr.shape[:2] + (1,))], axis=2)
    return None


def _tracks_stacked(tracks: dict, T: int) -> tuple[np.ndarray, ...] | None:
    """(positions [A, T, 3], velocities [A, T, 2], headings [A, T], sizes [A, T, 3], valid [A, T] float64)
    read for all tracks at once, or None where some track differs from the others (then `_tracks`
    reads them one by one): the same values as the per-track path."""
    states = [track["state"] for track in tracks.values()]
    columns = [_stacked(states, key, T, width) for key, width in
               (("position", 3), ("velocity", 2), ("heading", 1), ("valid", 1))]
    if any(c is None for c in columns):
        return None
    with_size = sum("size" in st for st in states)
    if with_size == len(states):
        size = _stacked(states, "size", T, 3)
    elif with_size:
        return None
    else:
        size = np.zeros((len(states), T, 3))
        for k, key in enumerate(("length", "width", "height")):
            present = sum(key in st for st in states)
            if present == len(states):
                col = _stacked(states, key, T, 1)
                if col is None:
                    return None
                size[:, :, k] = col[:, :, 0]
            elif present:
                return None
    if size is None:
        return None
    pos, vel, head, valid = columns
    return pos, vel, head[:, :, 0], size, valid[:, :, 0]


def _tracks(tracks: dict, T: int) -> dict[str, np.ndarray]:
    A = len(tracks)
    stacked = _tracks_stacked(tracks, T) if A else None
    if stacked is not None:
        pos, vel, head, size, valid_f = stacked
        valid = valid_f > 0.5
    else:
        pos = np.zeros((A, T, 3))
        vel = np.zeros((A, T, 2))
        head = np.zeros((A, T))
        size = np.zeros((A, T, 3))
        valid = np.zeros((A, T), bool)
        for i, (tid, track) in enumerate(tracks.items()):
            tid = str(tid)
            st = track["state"]
            pos[i] = _per_frame(st, "position", T, 3, tid)
            vel[i] = _per_frame(st, "velocity", T, 2, tid)
            head[i] = _per_frame(st, "heading", T, 1, tid)[:, 0]
            valid[i] = _per_frame(st, "valid", T, 1, tid)[:, 0] > 0.5
            if "size" in st:  # older ScenarioNet files
                size[i] = _per_frame(st, "size", T, 3, tid)
            else:
                for k, key in enumerate(("length", "width", "height")):
                    size[i, :, k] = _per_frame(st, key, T, 1, tid)[:, 0] if key in st else 0.0
    types = np.array([_OBJECT_TYPE_VALUES.get(str(track.get("type", "OTHER")), int(ObjectType.OTHER))
                      for track in tracks.values()], np.int8).reshape(A)
    invalid = ~valid
    for arr in (pos, vel, size):
        np.copyto(arr, 0.0, where=invalid[:, :, None])
    np.copyto(head, 0.0, where=invalid)
    return {"positions": pos.astype(np.float32), "velocities": vel.astype(np.float32),
            "headings": head.astype(np.float32), "sizes": size.astype(np.float32), "valid": valid,
            "object_type": types}


def _map(features: dict) -> tuple[list[np.ndarray], list[int], list[int], int]:
    """Polylines ([n, 2|3] float64 each; `map_fields` adds z = 0 where absent), types, ids of the map
    features we know; and how many were skipped."""
    polylines, types, ids = [], [], []
    skipped = 0
    for key, feat in features.items():
        ptype = MAP_TYPES.get(str(feat.get("type", "")))
        if ptype is None:  # e.g. a type newer than this table: not guessable
            skipped += 1
            continue
        line = feat.get("polyline")
        if ptype == PolylineType.STOP_SIGN and "position" in feat:
            pts = _points(feat["position"], "map feature", key)
        elif line is not None and len(line) > 0:
            # lanes carry both a centerline ("polyline") and an outline ("polygon"): use the centerline
            pts = _points(line, "map feature", key)
        elif feat.get("polygon") is not None:
            pts = close_polygon(_points(feat["polygon"], "map feature", key))
        else:
            pts = np.zeros((0, 3))
        if len(pts) == 0:
            skipped += 1
            continue
        polylines.append(pts)
        types.append(int(ptype))
        ids.append(feature_id(key))
    return polylines, types, ids, skipped


def _signals(states: dict, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lane ids [S], states [T, S] int8, stop points [S, 3]) from `dynamic_map_states`."""
    lanes, rows, points = [], [], []
    for key, obj in states.items():
        lane = obj.get("lane", key)
        per_frame = list((obj.get("state") or {}).get("object_state") or [])[:T]
        row = np.zeros(T, np.int8)
        row[:len(per_frame)] = [SIGNAL_STATES.get(str(s), SignalState.UNKNOWN) if s is not None
                                else SignalState.UNKNOWN for s in per_frame]
        stop = obj.get("stop_point")
        lanes.append(feature_id(lane if lane is not None else key))
        rows.append(row)
        points.append(_points3(stop, "signal", key)[0] if stop is not None and len(stop) else np.zeros(3))
    S = len(lanes)
    return (np.asarray(lanes, np.int64).reshape(S),
            (np.stack(rows, 1) if S else np.zeros((T, 0))).astype(np.int8),
            np.asarray(points, np.float32).reshape(S, 3))


def scene_from_scenarionet(sd: dict) -> Scene:
    """Convert one ScenarioNet scenario dict to a validated `Scene`.

    Dtypes and shapes are normalised (float64 -> float32, [T, 1] sizes -> [T], Python-list or 2D
    polylines -> [n, 3]). `to_predict` is the metadata's `tracks_to_predict` (SCORED role), all
    False when there is none: the sample builder then applies its selection filter.
    Raises `SceneError`.
    """
    for key in ("tracks", "map_features", "metadata"):
        if key not in sd:
            raise SceneError(f"not a ScenarioNet scenario: missing key {key!r}")
    for key, kinds in (("metadata", (dict,)), ("tracks", (dict,)), ("map_features", (dict, type(None))),
                       ("dynamic_map_states", (dict, type(None)))):
        if key in sd and not isinstance(sd[key], kinds):
            raise SceneError(f"not a ScenarioNet scenario: {key!r} is a {type(sd[key]).__name__}, expected a dict")
    meta = sd["metadata"]
    sid = str(meta.get("scenario_id", sd.get("id", "")))
    tracks = sd["tracks"]
    ts = meta.get("ts")
    T = int(sd.get("length") or (len(ts) if ts is not None else 0))
    if T <= 0:
        raise SceneError(f"scene {sid!r} (scenarionet): no frames")
    if ts is not None and len(ts) == T:
        timestamps = np.asarray(ts, np.float64)
    else:
        timestamps = np.arange(T, dtype=np.float64) * float(meta.get("sample_rate", 0.1))
    try:
        arrays = _tracks(tracks, T)
    except SceneError as e:
        raise SceneError(f"scene {sid!r} (scenarionet): {e}") from None
    track_ids = np.array([str(k) for k in tracks], dtype=str).reshape(len(tracks))

    ttp = meta.get("tracks_to_predict") or {}
    predict_ids = [str(k) for k in (ttp.keys() if isinstance(ttp, dict) else ttp)]
    to_predict = np.isin(track_ids, np.array(predict_ids, dtype=str))
    interest = meta.get("objects_of_interest")
    objects_of_interest = None if interest is None else np.isin(track_ids, np.array(list(interest), str))
    is_sdc = track_ids == str(meta.get("sdc_id", ""))
    role = np.where(to_predict, TrackRole.SCORED, TrackRole.UNSCORED).astype(np.int8)

    dataset = str(meta.get("dataset", ""))
    current = meta.get("current_time_index")
    if current is None:
        current = DEFAULT_CURRENT_INDEX.get(dataset.lower(), FALLBACK_CURRENT_INDEX)
    current = min(int(current), T - 1)

    try:
        polylines, types, ids, skipped = _map(sd["map_features"] or {})
        sig_lanes, sig_states, sig_points = _signals(sd.get("dynamic_map_states") or {}, T)
    except SceneError as e:
        raise SceneError(f"scene {sid!r} (scenarionet): {e}") from None

    out_meta = {"dataset": dataset, "version": str(sd.get("version", ""))}
    if skipped:
        out_meta["skipped_map_features"] = float(skipped)
    if "map" in meta:
        out_meta["map"] = str(meta["map"])
    return Scene(
        scenario_id=sid,
        source="scenarionet",
        timestamps=timestamps,
        current_index=current,
        track_ids=track_ids,
        role=role,
        is_sdc=is_sdc,
        to_predict=to_predict,
        **map_fields(polylines, types, ids),
        signal_lane_ids=sig_lanes,
        signal_states=sig_states if len(sig_lanes) else None,
        signal_points=sig_points if len(sig_lanes) else None,
        objects_of_interest=objects_of_interest,
        meta=out_meta,
        **arrays,
    ).validate()


def _load_pickle(path: Path):
    with open(path, "rb") as f:
        return pickle.load(f)  # trusted input only (see module docstring)


def _load_index(path: Path):
    """An index pickle of the database; a truncated or corrupt one is a `ValueError` naming it."""
    try:
        return _load_pickle(path)
    except Exception as e:  # EOFError, UnpicklingError, ...: the run cannot start without its index
        raise ValueError(f"{path}: cannot read the database index: {type(e).__name__}: {e} "
                         "(truncated or not a pickle?)") from None


def database_files(db_dir: str | os.PathLike) -> list[str]:
    """Paths of all scenario files of a ScenarioNet database, resolved through its mapping, sorted.

    Uses `dataset_mapping.pkl` (file -> folder relative to the database) when present, else the
    files named in `dataset_summary.pkl`, else the `sd_*.pkl` files of the folder.
    """
    root = Path(db_dir).expanduser()
    if root.is_file():
        raise NotADirectoryError(f"ScenarioNet input must be a database directory (with {SUMMARY_FILE}), "
                                 f"not a file: {root}")
    if not root.is_dir():
        raise FileNotFoundError(f"ScenarioNet database directory does not exist: {root}")
    mapping: dict[str, str] = {}
    if (root / MAPPING_FILE).is_file():
        found = _load_index(root / MAPPING_FILE)
        if not isinstance(found, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                                  for k, v in found.items()):
            raise ValueError(f"{root / MAPPING_FILE}: expected a dict of scenario file -> folder (str -> str), "
                             f"got a {type(found).__name__}; rebuild the database's index with ScenarioNet")
        mapping = dict(found)
    if (root / SUMMARY_FILE).is_file():
        summary = _load_index(root / SUMMARY_FILE)
        if not isinstance(summary, dict):
            raise ValueError(f"{root / SUMMARY_FILE}: expected a dict of scenario file -> summary, got a "
                             f"{type(summary).__name__}; rebuild the database's index with ScenarioNet")
        for name in summary:
            mapping.setdefault(str(name), "")
    if not mapping:
        mapping = {p.name: "" for p in root.glob("sd_*.pkl")}
    if not mapping:
        raise FileNotFoundError(f"no ScenarioNet database in {root}: no {MAPPING_FILE}, "
                                f"{SUMMARY_FILE} or sd_*.pkl files")
    return sorted(os.path.normpath(root / sub / name) for name, sub in mapping.items())


class ScenarioNetSource(DirectorySource):
    """A ScenarioNet database directory; one work item per `sd_*.pkl` (trusted input only: pickle)."""

    name = "scenarionet"
    items_per_shard = 64

    def work_items(self) -> list[str]:
        return database_files(self.input_dir)

    def read(self, item: str) -> Iterator[Scene | Failure]:
        path = Path(item)
        record = path.name
        if not path.is_file():
            yield Failure(item, record, f"missing scenario file {path}")
            return
        try:
            sd = _load_pickle(path)
        except Exception as e:
            yield Failure(item, record, f"cannot unpickle: {type(e).__name__}: {e}")
            return
        if not isinstance(sd, dict):
            yield Failure(item, record, f"not a ScenarioNet scenario: a pickled {type(sd).__name__}")
            return
        yield self.guarded(item, record, lambda: scene_from_scenarionet(sd))
