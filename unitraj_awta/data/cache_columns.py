"""The compressed columns of a cache shard (schema 3), and reading / rewriting any column of a shard.

A compressed column `<name>` is `<name>.z.npy` (the zlib'd blocks, concatenated) and `<name>.zidx.npy`
([B + 1, 2] row / byte offsets of the blocks), described in the shard's `columns.json` (dtype, row
shape, whether it is delta-coded). Lossless: each block's bytes are shuffled by byte plane (all first
bytes of the values, then all second bytes, ...), optionally after delta-coding along axis 0 on the
integer bit patterns (wrapping arithmetic, so exactly invertible), then zlib'd.
"""

from __future__ import annotations

import json
import os
import zlib
from pathlib import Path

import numpy as np

COLUMNS = "columns.json"
#: zlib level: 6 gives within 1 % of 9's size at a third of its time; decoding speed is the same
ZLIB_LEVEL = 6

_INT = {1: np.uint8, 2: np.int16, 4: np.int32, 8: np.int64}
_UINT = {2: np.uint16, 4: np.uint32, 8: np.uint64}
def encode_block(arr: np.ndarray, delta: bool) -> bytes:
    """One block [R, ...] -> zlib bytes of its (delta-coded,) byte-plane-shuffled values."""
    a = np.ascontiguousarray(arr)
    w = a.dtype.itemsize
    if delta and a.shape[0]:
        iv = a.view(_INT[w]).reshape(a.shape[0], -1)
        a = np.diff(iv, axis=0, prepend=np.zeros((1, iv.shape[1]), iv.dtype))  # wraps: invertible
    planes = np.frombuffer(a.tobytes(), np.uint8).reshape(-1, w).T
    return zlib.compress(planes.tobytes(), ZLIB_LEVEL)


def decode_block(data: bytes, dtype: np.dtype, tail: tuple[int, ...], rows: int, delta: bool) -> np.ndarray:
    """Inverse of `encode_block`: bit-identical values [rows, *tail]."""
    if rows == 0:
        return np.zeros((0,) + tail, dtype)
    w = dtype.itemsize
    planes = np.frombuffer(zlib.decompress(data), np.uint8).reshape(w, -1)
    if w == 1:
        flat = planes[0]
    else:  # join the byte planes with shifts (little-endian: plane j holds bits 8j..8j+7), ~3x a transpose
        u = _UINT[w]
        flat = planes[0].astype(u)
        for j in range(1, w):
            flat |= planes[j].astype(u) << u(8 * j)
    if delta:
        flat = np.cumsum(flat.view(_INT[w]).reshape(rows, -1), axis=0, dtype=_INT[w])
    return flat.view(dtype).reshape((rows,) + tail)


def write_zcolumn(shard_dir: Path, name: str, arr: np.ndarray, row_offsets: np.ndarray, delta: bool) -> dict:
    """Store `arr` as compressed blocks cut at `row_offsets` [B + 1] (delta-coded along axis 0 if `delta`);
    return its columns.json entry."""
    rows = np.asarray(row_offsets, np.int64)
    blocks = [encode_block(arr[r0:r1], delta) for r0, r1 in zip(rows[:-1], rows[1:])]
    byte_off = np.concatenate([[0], np.cumsum([len(b) for b in blocks], dtype=np.int64)]).astype(np.int64)
    np.save(shard_dir / f"{name}.z.npy", np.frombuffer(b"".join(blocks), np.uint8), allow_pickle=False)
    np.save(shard_dir / f"{name}.zidx.npy", np.stack([rows, byte_off], axis=1), allow_pickle=False)
    return {"dtype": np.dtype(arr.dtype).str, "shape": list(arr.shape[1:]), "delta": delta}


class ZColumn:
    """Random access to the rows of a compressed column; keeps the last decoded block (the reads of one
    scene's samples share its map block)."""

    def __init__(self, shard_dir: Path, name: str, spec: dict):
        self.name = name
        self.data = np.load(shard_dir / f"{name}.z.npy", mmap_mode="r", allow_pickle=False)
        self.index = np.load(shard_dir / f"{name}.zidx.npy", allow_pickle=False)  # [B + 1, 2], small
        self.starts = self.index[:, 0]
        self.dtype, self.tail, self.delta = np.dtype(spec["dtype"]), tuple(spec["shape"]), bool(spec["delta"])
        self._last: tuple[int, np.ndarray] = (-1, np.zeros((0,) + self.tail, self.dtype))

    def __len__(self) -> int:
        return int(self.starts[-1])

    def block(self, b: int) -> np.ndarray:
        """The decoded rows [R, *tail] of block b (the last one decoded is kept)."""
        if self._last[0] != b:
            (r0, b0), (r1, b1) = self.index[b], self.index[b + 1]
            self._last = (b, decode_block(self.data[b0:b1].tobytes(), self.dtype, self.tail, int(r1 - r0),
                                           self.delta))
        return self._last[1]

    def rows(self, r0: int, r1: int) -> np.ndarray:
        """Rows [r0, r1) (read-only view when inside one block)."""
        if r1 <= r0:
            return np.zeros((0,) + self.tail, self.dtype)
        b = int(np.searchsorted(self.starts, r0, side="right")) - 1
        if r1 <= self.starts[b + 1]:
            return self.block(b)[r0 - self.starts[b]:r1 - self.starts[b]]
        parts = []
        while r0 < r1:
            end = min(r1, int(self.starts[b + 1]))
            parts.append(self.block(b)[r0 - self.starts[b]:end - self.starts[b]])
            r0, b = end, b + 1
        return np.concatenate(parts)

    def all(self) -> np.ndarray:
        return self.rows(0, len(self))


def columns_spec(shard_dir: Path) -> dict:
    with open(Path(shard_dir) / COLUMNS) as f:
        return json.load(f)


def read_column(shard_dir: str | os.PathLike, name: str) -> np.ndarray:
    """Any column of a shard as a full array (plain or compressed)."""
    shard_dir = Path(shard_dir)
    spec = columns_spec(shard_dir)
    if name in spec:
        return ZColumn(shard_dir, name, spec[name]).all().copy()
    return np.load(shard_dir / f"{name}.npy", allow_pickle=False)


def rewrite_column(shard_dir: str | os.PathLike, name: str, arr: np.ndarray) -> None:
    """Replace a column's values in place, same shape and blocks (for repairs and fault-injection tests)."""
    shard_dir = Path(shard_dir)
    spec = columns_spec(shard_dir)
    if name in spec:
        rows = np.load(shard_dir / f"{name}.zidx.npy", allow_pickle=False)[:, 0]
        write_zcolumn(shard_dir, name, np.asarray(arr, spec[name]["dtype"]), rows, bool(spec[name]["delta"]))
    else:
        np.save(shard_dir / f"{name}.npy", arr, allow_pickle=False)
