"""The sample cache: sharded, memory-mapped numpy arrays with a JSON manifest. No pickle.

Layout of a cache directory:
    job.json                  the job (source settings, limit, sample config, shard size), written
                              before the first shard: a rerun resumes only this very job
    manifest.json             schema version, sample config, source, counts, failures, shard list
    shard_00000/              one directory per shard (ragged data as flat arrays + offsets, so only
      report.json             what is valid is stored); report.json marks it finished and records the
      columns.json            work items and sample config it was written with; columns.json describes
      <name>.npy              the compressed columns; small fields are plain `.npy` (memory-mapped),
      <name>.z.npy            the bulky ones (agents, map points, targets) zlib-compressed blocks
      <name>.zidx.npy         (`.z.npy` bytes, `.zidx.npy` [B + 1, 2] row / byte offsets of the blocks)

Compression (schema 3) is lossless: each block's bytes are shuffled by byte plane (all first bytes of
the values, then all second bytes, ...), map points are first delta-coded along the polyline on their
integer bit patterns (wrapping int32 arithmetic, so exactly invertible), then zlib'd (`cache_columns`).
A block is what one read needs: one sample's agents, one scene's map points, so a random read
decompresses a few tens of KB, never a whole shard.

Each scene's map segments are stored once per shard (`seg_*`, `scene_*`); a sample keeps the indices
of its segments (`map_index`) and its frame (`origin`, `origin_z`); its agent-frame map is rebuilt at
load time by `map_segments.map_to_agent_frame`, bit-identical to what `build_samples` returned.
    ...

A shard is written under a temporary name and renamed when complete, so a killed job never leaves a
half-written shard behind; a rerun keeps finished shards and redoes the rest.
"""

from __future__ import annotations

import json
import os
import shutil
from bisect import bisect_right
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from unitraj_awta import atomic_io
from unitraj_awta.data.cache_columns import COLUMNS, ZColumn, columns_spec, write_zcolumn
from unitraj_awta.data.map_segments import MapSegments, gather_segments, map_to_agent_frame
from unitraj_awta.data.samples import Sample, SampleConfig
from unitraj_awta.geometry import last_valid_index

SCHEMA_VERSION = 3
MANIFEST = "manifest.json"
SHARD_REPORT = "report.json"

# per-sample fixed-size fields, stored with a leading [S] dimension
_FIXED = ("origin", "origin_z", "object_type", "trajectory_type", "kalman_difficulty", "mode_label",
          "target", "target_mask", "target_final_idx", "scenario_id", "track_id")
# per-agent ragged fields, indexed by agent_offsets
_AGENT = ("agent_states", "agent_valid", "agent_type", "agent_is_sdc", "agent_future", "agent_future_valid")


class CacheError(ValueError):
    """A cache that cannot be used as asked (missing, corrupt, or built with another config)."""


def shard_name(index: int) -> str:
    return f"shard_{index:05d}"


def write_json_atomic(path: Path, obj: dict) -> None:
    """Write `obj` as JSON (sorted keys) under a temporary name, then rename; a failed write (disk full)
    leaves nothing behind and raises `CacheError` naming the file."""
    try:
        atomic_io.write_json_atomic(path, obj, sort_keys=True)
    except OSError as e:
        raise CacheError(f"{path}: cannot write: {e.strerror or e}") from e


def _pack(samples: list[Sample], cfg: SampleConfig) -> dict[str, np.ndarray]:
    """Stack a list of samples into the shard's flat arrays."""
    S, Tp, T = len(samples), cfg.past_len, cfg.future_len
    arrays: dict[str, np.ndarray] = {}
    arrays["origin"] = np.array([s.origin for s in samples], np.float64).reshape(S, 3)
    arrays["object_type"] = np.array([s.object_type for s in samples], np.int8)
    arrays["trajectory_type"] = np.array([s.trajectory_type for s in samples], np.int8)
    arrays["kalman_difficulty"] = np.array([s.kalman_difficulty for s in samples], np.float32)
    arrays["mode_label"] = np.array([s.mode_label for s in samples], np.int16)
    arrays["target"] = np.array([s.target for s in samples], np.float32).reshape(S, T, 4)
    arrays["target_mask"] = np.array([s.target_mask for s in samples], bool).reshape(S, T)
    arrays["target_final_idx"] = last_valid_index(arrays["target_mask"])
    arrays["scenario_id"] = np.array([s.scenario_id for s in samples], dtype=np.str_)
    arrays["track_id"] = np.array([s.track_id for s in samples], dtype=np.str_)
    counts = [s.agent_states.shape[0] for s in samples]
    arrays["agent_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    empty = {"agent_states": (0, Tp, 9), "agent_valid": (0, Tp), "agent_type": (0,), "agent_is_sdc": (0,),
             "agent_future": (0, T, 4), "agent_future_valid": (0, T)}
    dtypes = {"agent_states": np.float32, "agent_valid": bool, "agent_type": np.int8, "agent_is_sdc": bool,
              "agent_future": np.float32, "agent_future_valid": bool}
    for name in _AGENT:
        parts = [getattr(s, name) for s in samples]
        arrays[name] = (np.concatenate(parts).astype(dtypes[name]) if parts
                        else np.zeros(empty[name], dtypes[name]))
    arrays.update(_map_columns(samples))
    return arrays


class _KeptSegments(NamedTuple):
    """The segments of one scene that its samples use: points [Q, 3], offsets [G + 1], types [G],
    center [2] (as in `MapSegments`)."""

    points: np.ndarray
    offsets: np.ndarray
    types: np.ndarray
    center: np.ndarray


def _map_columns(samples: list[Sample]) -> dict[str, np.ndarray]:
    """The maps of a shard: each scene's segments once (those some sample of it uses), each sample's
    chosen segments as indices into them, and its frame's z."""
    sources: list[MapSegments] = []
    indices: list[np.ndarray] = []
    for s in samples:
        if s.map_source is None or s.map_index is None:
            raise ValueError(f"sample {s.scenario_id}/{s.track_id} has no map_source: build it with build_samples")
        sources.append(s.map_source)
        indices.append(s.map_index)
    scene_of: dict[int, int] = {}
    maps: list[MapSegments] = []
    for src in sources:
        if id(src) not in scene_of:
            scene_of[id(src)] = len(maps)
            maps.append(src)
    sample_scene = [scene_of[id(src)] for src in sources]
    # keep only the segments some sample of the scene uses, and renumber the samples' indices
    used = [np.unique(np.concatenate([ix for ix, g_ix in zip(indices, sample_scene) if g_ix == g])).astype(np.int64)
            for g in range(len(maps))]
    kept: list[_KeptSegments] = []
    for m, u in zip(maps, used):
        point_idx, offsets = gather_segments(m.offsets, u)
        kept.append(_KeptSegments(m.points[point_idx], offsets, m.types[u], m.center))
    arrays: dict[str, np.ndarray] = {}
    arrays["sample_scene"] = np.array(sample_scene, np.int32)
    arrays["origin_z"] = np.array([s.origin_z for s in samples], np.float32)
    arrays["poly_offsets"] = np.concatenate([[0], np.cumsum([ix.shape[0] for ix in indices])]).astype(np.int64)
    arrays["map_index"] = (np.concatenate([np.searchsorted(used[g], ix) for ix, g in zip(indices, sample_scene)])
                           .astype(np.int32) if samples else np.zeros(0, np.int32))
    arrays["scene_map_center"] = np.array([k.center for k in kept], np.float64).reshape(len(kept), 2)
    arrays["scene_seg_start"] = np.concatenate([[0], np.cumsum([k.types.shape[0] for k in kept])]).astype(np.int64)
    arrays["seg_point_offsets"] = np.concatenate(
        [[0], np.cumsum(np.concatenate([np.diff(k.offsets) for k in kept]) if kept else [])]).astype(np.int64)
    arrays["seg_points"] = (np.concatenate([k.points for k in kept]).astype(np.float32)
                            if kept else np.zeros((0, 3), np.float32))
    arrays["seg_types"] = (np.concatenate([k.types for k in kept]).astype(np.int8)
                           if kept else np.zeros(0, np.int8))
    return arrays


#: compressed per sample (blocks = the sample's rows), per scene, or as one block per shard
_Z_PER_SAMPLE = {name: "agent_offsets" for name in _AGENT} | {"map_index": "poly_offsets"}
_Z_PER_SCENE = ("seg_points",)
_Z_WHOLE = ("target", "seg_point_offsets")
#: delta-coded along axis 0 (consecutive map points are close, their bit patterns too)
_Z_DELTA = ("seg_points",)


def _save_shard_arrays(shard_dir: Path, arrays: dict[str, np.ndarray]) -> None:
    """Plain `.npy` for the small fields, compressed blocks for the bulky ones, and columns.json."""
    seg_point_offsets = arrays["seg_point_offsets"]
    scene_rows = seg_point_offsets[arrays["scene_seg_start"]]
    specs = {}
    for name, arr in arrays.items():
        if name in _Z_PER_SAMPLE:
            specs[name] = write_zcolumn(shard_dir, name, arr, arrays[_Z_PER_SAMPLE[name]], name in _Z_DELTA)
        elif name in _Z_PER_SCENE:
            specs[name] = write_zcolumn(shard_dir, name, arr, scene_rows, name in _Z_DELTA)
        elif name in _Z_WHOLE:
            specs[name] = write_zcolumn(shard_dir, name, arr, np.array([0, arr.shape[0]]), name in _Z_DELTA)
        else:
            np.save(shard_dir / f"{name}.npy", arr, allow_pickle=False)
    with open(shard_dir / COLUMNS, "w") as f:
        json.dump(specs, f, indent=2, sort_keys=True)


def write_shard(out_dir: Path, index: int, samples: list[Sample], cfg: SampleConfig, report: dict) -> Path:
    """Write one shard atomically: a temporary directory renamed to `shard_XXXXX` when complete."""
    out_dir = Path(out_dir)
    final = out_dir / shard_name(index)
    tmp = out_dir / f"{shard_name(index)}{atomic_io.tmp_suffix()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    arrays = _pack(samples, cfg)
    report = dict(report, samples_written=len(samples))
    try:
        tmp.mkdir(parents=True)
        _save_shard_arrays(tmp, arrays)
        with open(tmp / SHARD_REPORT, "w") as f:
            json.dump(report, f, indent=2, sort_keys=True)
        if final.exists():  # an unfinished leftover (no report): replace it
            shutil.rmtree(final)
        os.rename(tmp, final)
    except OSError as e:  # e.g. disk full: leave no half-written shard behind
        shutil.rmtree(tmp, ignore_errors=True)
        raise CacheError(f"{final}: cannot write the shard: {e.strerror or e} (finished shards are kept; "
                         "free space and rerun the same command to resume)") from e
    return final


def read_shard_report(out_dir: Path, index: int) -> dict | None:
    """The report of a finished shard, or None if the shard is missing or unfinished."""
    path = Path(out_dir) / shard_name(index) / SHARD_REPORT
    if not path.is_file():
        return None
    with open(path) as f:
        return json.load(f)


def config_mismatch(expected: dict, found: dict) -> str | None:
    """Name the first differing key of two sample configs (None when equal)."""
    for key in sorted(set(expected) | set(found)):
        if key not in found:
            return f"key {key!r} missing from the cache's config (expected {expected[key]!r})"
        if key not in expected:
            return f"key {key!r} = {found[key]!r} in the cache is unknown to this config"
        if expected[key] != found[key]:
            return f"key {key!r}: cache has {found[key]!r}, config asks for {expected[key]!r}"
    return None


class _Shard:
    def __init__(self, path: Path):
        self.path = path
        spec = columns_spec(path)
        self.arrays = {p.name[:-4]: np.load(p, mmap_mode="r", allow_pickle=False) for p in path.glob("*.npy")
                       if not p.name.endswith((".z.npy", ".zidx.npy"))}
        self.z = {name: ZColumn(path, name, entry) for name, entry in spec.items()}
        self.size = int(self.arrays["origin"].shape[0])
        # small and hit on every read: keep in memory
        self.seg_point_offsets = self.z["seg_point_offsets"].all()
        self.agent_offsets = np.asarray(self.arrays["agent_offsets"])
        self.poly_offsets = np.asarray(self.arrays["poly_offsets"])

    def column(self, name: str) -> np.ndarray:
        return self.z[name].all() if name in self.z else np.asarray(self.arrays[name])


class CacheReader:
    """Random access to the samples of a cache directory.

    Args:
        root: the cache directory (with `manifest.json`).
        expected_config: if given, the sample config the caller needs; a cache built with another
            one, or with another schema version, is refused with an error naming the differing key.
    """

    def __init__(self, root: str | os.PathLike, expected_config: SampleConfig | dict | None = None):
        self.root = Path(root)
        manifest_path = self.root / MANIFEST
        if not manifest_path.is_file():
            raise CacheError(f"{self.root}: no {MANIFEST}; build the cache with `python -m data_prep ...`")
        with open(manifest_path) as f:
            self.manifest = json.load(f)
        version = self.manifest.get("schema_version")
        if version != SCHEMA_VERSION:
            raise CacheError(f"{manifest_path}: key 'schema_version': cache has {version!r}, "
                             f"this code reads {SCHEMA_VERSION}; rebuild the cache")
        self.config = SampleConfig.from_dict(self.manifest["sample_config"])
        if expected_config is not None:
            exp = expected_config.to_dict() if isinstance(expected_config, SampleConfig) else dict(expected_config)
            diff = config_mismatch(exp, self.manifest["sample_config"])
            if diff:
                raise CacheError(f"{manifest_path}: cache built with another sample config: {diff}")
        self._shards: list[_Shard] = []
        self._starts: list[int] = []
        total = 0
        for entry in self.manifest["shards"]:
            if entry["samples"] == 0:
                continue
            shard = _Shard(self.root / entry["name"])
            written_with = (read_shard_report(self.root, int(entry["name"].split("_")[-1])) or {}).get(
                "sample_config")
            diff = config_mismatch(self.manifest["sample_config"], written_with) if written_with else None
            if diff:
                raise CacheError(f"{shard.path}: written with another sample config than the manifest's: {diff}; "
                                 "rebuild the cache")
            if shard.size != entry["samples"]:
                raise CacheError(f"{shard.path}: holds {shard.size} samples, manifest says {entry['samples']}")
            self._starts.append(total)
            self._shards.append(shard)
            total += shard.size
        self._len = total

    def __len__(self) -> int:
        return self._len

    def _locate(self, index: int) -> tuple[_Shard, int]:
        if not 0 <= index < self._len:
            raise IndexError(f"sample {index} outside cache of {self._len}")
        k = bisect_right(self._starts, index) - 1
        return self._shards[k], index - self._starts[k]

    def __getitem__(self, index: int) -> Sample:
        shard, i = self._locate(int(index))
        a, z = shard.arrays, shard.z
        a0, a1 = int(shard.agent_offsets[i]), int(shard.agent_offsets[i + 1])
        p0, p1 = int(shard.poly_offsets[i]), int(shard.poly_offsets[i + 1])
        g = int(a["sample_scene"][i])
        seg = int(a["scene_seg_start"][g]) + np.asarray(z["map_index"].rows(p0, p1), np.int64)
        point_idx, map_offsets = gather_segments(shard.seg_point_offsets, seg)
        origin = np.array(a["origin"][i])
        if point_idx.size:
            lo, hi = int(point_idx.min()), int(point_idx.max()) + 1
            points = z["seg_points"].rows(lo, hi)[point_idx - lo]
        else:
            points = np.zeros((0, 3), np.float32)
        map_points = map_to_agent_frame(points, np.asarray(a["scene_map_center"][g]), origin, float(a["origin_z"][i]))
        agents: dict[str, Any] = {name: np.array(z[name].rows(a0, a1)) for name in _AGENT}
        return Sample(
            scenario_id=str(a["scenario_id"][i]), track_id=str(a["track_id"][i]),
            origin=origin, **agents,
            map_points=map_points, map_offsets=map_offsets, map_types=np.array(a["seg_types"][seg]),
            object_type=int(a["object_type"][i]), trajectory_type=int(a["trajectory_type"][i]),
            kalman_difficulty=float(a["kalman_difficulty"][i]), mode_label=int(a["mode_label"][i]),
            origin_z=float(a["origin_z"][i]),
        )

    def column(self, name: str) -> np.ndarray:
        """A per-sample fixed-size field over the whole cache, e.g. "target" -> [S, T, 4]."""
        if name not in _FIXED:
            raise KeyError(f"{name!r} is not a per-sample field; choose from {_FIXED}")
        if not self._shards:
            return np.zeros((0,))
        return np.concatenate([s.column(name) for s in self._shards])

    def nbytes(self) -> int:
        """Bytes on disk of all shards."""
        return sum(p.stat().st_size for s in self._shards for p in s.path.iterdir())
