"""Decoding the entries of a hot field located by `data_prep.protowire` (step 3 of its recipe).

`FixedFieldsDecoder` decodes the entries of a message type made of fixed64 / fixed32 / varint-bool
fields: entries are grouped by length, each group's field layout is read off one entry (tag bytes,
value offsets) and checked on all of them at once; matching entries are decoded by strided views, the
others take the next layout. Fields may be absent (proto3 writers omit zero values: absent fields
read their default), repeated (last one wins) and in any order. Anything else raises `WireUnsupported`.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from data_prep.protowire import FIXED32, FIXED64, VARINT, EntryRuns, WireUnsupported, read_varint

#: value kinds of `FixedFieldsDecoder` -> wire type
KIND_WIRE_TYPES = {"double": FIXED64, "float": FIXED32, "bool": VARINT}

#: after this many distinct layouts in one group of equal-length entries, decode entry by entry
MAX_LAYOUTS = 16


class FixedFieldsDecoder:
    """Decodes entries of a message type whose fields (the ones listed) are double, float or bool.

    `fields`: field number -> (kind, output column); `defaults`: the value of each column when its
    field is absent. `decode` returns [N, columns] float64 (bools as 0.0 / 1.0), N the entries of
    the runs in order. Raises WireUnsupported for a field not listed or of another wire type.
    """

    def __init__(self, fields: dict[int, tuple[str, int]], defaults: Iterable[float]):
        self.fields = {int(k): (KIND_WIRE_TYPES[kind], kind, int(col)) for k, (kind, col) in fields.items()}
        self.defaults = np.asarray(list(defaults), np.float64)
        self._dtypes: dict[tuple, tuple[np.dtype, list, list]] = {}

    def layout(self, entry: bytes) -> list[tuple[int, bytes, int, int, str, int]]:
        """[(tag offset, tag bytes, value offset, value length, kind, column)] of one entry."""
        out = []
        pos, end = 0, len(entry)
        while pos < end:
            key, value_pos = read_varint(entry, pos)
            spec = self.fields.get(key >> 3)
            if spec is None or spec[0] != key & 7:
                raise WireUnsupported(f"field {key >> 3} of wire type {key & 7}")
            wire_type, kind, col = spec
            if wire_type == VARINT:
                n = 1
                while value_pos + n - 1 < end and entry[value_pos + n - 1] >= 0x80:
                    n += 1
                if n >= 10:
                    raise WireUnsupported("10-byte varint")
            else:
                n = 8 if wire_type == FIXED64 else 4
            if value_pos + n > end:
                raise WireUnsupported("value runs past the end of its entry")
            out.append((pos, entry[pos:value_pos], value_pos, n, kind, col))
            pos = value_pos + n
        return out

    def decode(self, buf: bytes, runs: EntryRuns) -> np.ndarray:
        out = np.empty((runs.total, len(self.defaults)), np.float64)
        out[:] = self.defaults
        if not runs.total:
            return out
        counts = np.asarray(runs.counts, np.int64)
        first = np.cumsum(counts) - counts  # output row of each run's first entry
        groups: dict[tuple[int, int], list[int]] = {}
        for k, key in enumerate(zip(runs.lengths, runs.headers)):
            groups.setdefault(key, []).append(k)
        view = memoryview(buf)
        starts, n_k = runs.starts, runs.counts
        for (length, header), ks in groups.items():
            if length == 0:
                continue  # an empty entry: all defaults
            stride = length + header
            if len(ks) == 1:
                k = ks[0]
                blob = view[starts[k] - header:starts[k] - header + n_k[k] * stride]
                index = np.arange(first[k], first[k] + n_k[k])
            else:
                blob = b"".join([view[starts[k] - header:starts[k] - header + n_k[k] * stride] for k in ks])
                kc = counts[ks]
                index = np.arange(int(kc.sum())) + np.repeat(first[ks] - (np.cumsum(kc) - kc), kc)
            self._decode_group(blob, length, header, index, out)
        return out

    def _record_dtype(self, layout: tuple, stride: int, header: int) -> tuple:
        """For entries of one layout (with their header): a record dtype with the values as fields,
        [(field, kind, column)], and the checks that an entry has this layout: columns of its bytes
        that must equal the tag bytes, and varint bytes that must (not) have the continuation bit."""
        key = (layout, stride, header)
        got = self._dtypes.get(key)
        if got is not None:
            return got
        names, formats, offsets, values = [], [], [], []
        equal_cols, equal_bytes, high_cols, low_cols = [], [], [], []

        def field(fmt: str, offset: int) -> str:
            names.append(f"f{len(names)}")
            formats.append(fmt)
            offsets.append(header + offset)
            return names[-1]

        for tag_off, tag, value_off, n, kind, col in layout:
            equal_cols += [header + tag_off + j for j in range(len(tag))]
            equal_bytes += list(tag)
            if kind == "bool":
                high_cols += [header + value_off + j for j in range(n - 1)]
                low_cols.append(header + value_off + n - 1)
                values.append(([field("u1", value_off + j) for j in range(n)], kind, col))
            else:
                values.append((field("<f8" if kind == "double" else "<f4", value_off), kind, col))
        dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": stride})
        checks = (np.array(equal_cols, np.intp), np.array(equal_bytes, np.uint8),
                  np.array(high_cols, np.intp), np.array(low_cols, np.intp))
        self._dtypes[key] = got = (dtype, values, checks)
        return got

    def _decode_group(self, blob, length: int, header: int, index: np.ndarray, out: np.ndarray) -> None:
        """Entries of `length` bytes each `header` bytes after the previous one's end, in `blob`."""
        stride = length + header
        n = len(index)
        layout = tuple(self.layout(bytes(blob[header:stride])))
        dtype, values, (equal_cols, equal_bytes, high_cols, low_cols) = self._record_dtype(layout, stride, header)
        rows = np.frombuffer(blob, np.uint8, n * stride).reshape(n, stride)
        same = (rows[:, equal_cols] == equal_bytes).all()
        if high_cols.size:
            same = same and bool((rows[:, high_cols] >= 0x80).all())
        if low_cols.size:
            same = same and bool((rows[:, low_cols] < 0x80).all())
        if not same:  # more than one layout: entry subsets
            self._decode_rows(rows[:, header:], index, out)
            return
        rec = np.frombuffer(blob, dtype, n)
        cols = [col for _, _, col in values]
        contiguous = int(index[-1]) - int(index[0]) == n - 1  # index is increasing
        block = out[int(index[0]):int(index[0]) + n] if contiguous else np.empty((n, out.shape[1]))
        if not contiguous and len(set(cols)) < out.shape[1]:
            block[:] = self.defaults
        for name, kind, col in values:
            if kind == "bool":
                nonzero = (rec[name[0]] & 0x7F) != 0
                for other in name[1:]:
                    nonzero |= (rec[other] & 0x7F) != 0
                block[:, col] = nonzero
            else:
                block[:, col] = rec[name]
        if not contiguous:
            out[index] = block

    def _decode_rows(self, rows: np.ndarray, index: np.ndarray, out: np.ndarray) -> None:
        remaining = np.arange(len(rows))
        for _ in range(MAX_LAYOUTS):
            if not remaining.size:
                return
            layout = self.layout(rows[remaining[0]].tobytes())
            sub = rows[remaining]
            ok = np.ones(len(sub), bool)
            for tag_off, tag, value_off, n, kind, _ in layout:
                for j, byte in enumerate(tag):
                    ok &= sub[:, tag_off + j] == byte
                if kind == "bool":  # the varint's continuation bits
                    for j in range(n - 1):
                        ok &= sub[:, value_off + j] >= 0x80
                    ok &= sub[:, value_off + n - 1] < 0x80
            hit = sub[ok]
            target = index[remaining[ok]]
            for _, _, value_off, n, kind, col in layout:
                out[target, col] = self._values(hit, value_off, n, kind)
            remaining = remaining[~ok]
        for r in remaining:  # many distinct layouts: entry by entry
            row = rows[r:r + 1]
            for _, _, value_off, n, kind, col in self.layout(row[0].tobytes()):
                out[index[r], col] = self._values(row, value_off, n, kind)[0]

    @staticmethod
    def _values(rows: np.ndarray, offset: int, n: int, kind: str) -> np.ndarray:
        if kind == "double":
            return np.ascontiguousarray(rows[:, offset:offset + 8]).view("<f8")[:, 0]
        if kind == "float":
            return np.ascontiguousarray(rows[:, offset:offset + 4]).view("<f4")[:, 0].astype(np.float64)
        return ((rows[:, offset:offset + n] & 0x7F) != 0).any(axis=1).astype(np.float64)  # bool
