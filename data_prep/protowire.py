"""Decoding of hot repeated protobuf sub-messages straight from the wire format, with numpy.

A reader that walks e.g. 7,500 `ObjectState` and 20,000 `MapPoint` messages of a parsed proto in
Python spends most of its time on attribute access. Here the parsed proto only gives structure and
counts, and the values of the hot messages come from the serialized bytes:

1. `fast_message_class` builds (once) a copy of a message type in a private descriptor pool in which
   the hot repeated message fields are `repeated bytes`: a field's occurrences keep their order and
   raw bytes (repeated fields have no merge semantics, so nothing else changes). Parsing with it
   validates everything else exactly as the original type does; `len()` of a hot field is its count.
2. `collect_entries` locates a hot field's occurrences in the serialized message: runs of entries
   with the same one-byte tag and one-byte length are matched by a compiled regular expression (C
   speed), anything else is walked field by field. The count must be the parsed message's.
3. `FixedFieldsDecoder` decodes the entries of a message type made of fixed64 / fixed32 / varint-bool
   fields: entries are grouped by length, each group's field layout is read off one entry (tag
   bytes, value offsets) and checked on all of them at once; matching entries are decoded by strided
   views, the others take the next layout. Fields may be absent (proto3 writers omit zero values:
   absent fields read their default), repeated (last one wins) and in any order.

Anything else (an unknown field inside a hot entry, a wire type that does not match the schema, a
group, a varint of 10 bytes, a count that disagrees) raises `WireUnsupported`: callers then use their
per-message reference path, so results never depend on this module recognising a layout.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

_MASK64 = (1 << 64) - 1

#: wire types
VARINT, FIXED64, LEN, FIXED32 = 0, 1, 2, 5

#: value kinds of `FixedFieldsDecoder` -> wire type
KIND_WIRE_TYPES = {"double": FIXED64, "float": FIXED32, "bool": VARINT}

#: after this many distinct layouts in one group of equal-length entries, decode entry by entry
MAX_LAYOUTS = 16


class WireUnsupported(Exception):
    """A layout the fast path does not handle (or malformed bytes): use the reference path."""


# ------------------------------------------------------------------------------- message classes

def fast_message_class(message_descriptor, as_bytes: Iterable[tuple[str, str]]):
    """A class for `message_descriptor`'s type in a private pool where the repeated message fields
    `as_bytes` ((full message name, field name) pairs) are `repeated bytes` instead."""
    from google.protobuf import descriptor_pb2, descriptor_pool

    as_bytes = set(as_bytes)
    pool = descriptor_pool.DescriptorPool()
    added: set[str] = set()
    changed: set[tuple[str, str]] = set()

    def retype(messages, prefix: str) -> None:
        for m in messages:
            full = f"{prefix}.{m.name}" if prefix else m.name
            for field in m.field:
                if (full, field.name) in as_bytes:
                    if field.label != descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED or \
                            field.type != descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE:
                        raise ValueError(f"{full}.{field.name} is not a repeated message field")
                    field.type = descriptor_pb2.FieldDescriptorProto.TYPE_BYTES
                    field.ClearField("type_name")
                    changed.add((full, field.name))
            retype(m.nested_type, full)

    def add(file_descriptor) -> None:
        if file_descriptor.name in added:
            return
        for dep in file_descriptor.dependencies:
            add(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        file_descriptor.CopyToProto(proto)
        retype(proto.message_type, proto.package)
        pool.Add(proto)
        added.add(file_descriptor.name)

    add(message_descriptor.file)
    if changed != as_bytes:
        raise ValueError(f"fields not found: {sorted(as_bytes - changed)}")
    descriptor = pool.FindMessageTypeByName(message_descriptor.full_name)
    try:
        from google.protobuf.message_factory import GetMessageClass
    except ImportError:  # protobuf < 4.22
        from google.protobuf.message_factory import MessageFactory

        return MessageFactory(pool).GetPrototype(descriptor)
    return GetMessageClass(descriptor)


# ----------------------------------------------------------------------------------- wire walking

def read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    """(value as uint64, position after it). IndexError past the end of `buf`."""
    b = buf[pos]
    if b < 0x80:
        return b, pos + 1
    value, shift = b & 0x7F, 7
    pos += 1
    while True:
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value & _MASK64, pos
        shift += 7
        if shift >= 70:
            raise WireUnsupported("varint longer than 10 bytes")


def skip_value(buf: bytes, pos: int, wire_type: int, end: int) -> int:
    """Position after the value of wire type `wire_type` that starts at `pos` (within `end`)."""
    if wire_type == VARINT:
        _, pos = read_varint(buf, pos)
    elif wire_type == FIXED64:
        pos += 8
    elif wire_type == LEN:
        n, pos = read_varint(buf, pos)
        pos += n
    elif wire_type == FIXED32:
        pos += 4
    else:
        raise WireUnsupported(f"wire type {wire_type}")
    if pos > end:
        raise WireUnsupported("field runs past the end of its message")
    return pos


def field_spans(buf: bytes, start: int, end: int, fields: frozenset[int] | set[int],
                limit: int | None = None) -> list[tuple[int, int, int]]:
    """(field number, value start, value end) of every length-delimited field in `fields` of the
    message at buf[start:end], in wire order; other fields are skipped. Stops after `limit` spans."""
    out: list[tuple[int, int, int]] = []
    pos = start
    left = -1 if limit is None else limit
    while pos < end:
        key = buf[pos]  # one-byte keys and lengths inline: the common case
        if key < 0x80:
            pos += 1
        else:
            key, pos = read_varint(buf, pos)
        wire_type = key & 7
        if wire_type == LEN:
            n = buf[pos]
            if n < 0x80:
                pos += 1
            else:
                n, pos = read_varint(buf, pos)
            if pos + n > end:
                raise WireUnsupported("field runs past the end of its message")
            if (key >> 3) in fields:
                out.append((key >> 3, pos, pos + n))
                left -= 1
                if left == 0:
                    break
            pos += n
        elif wire_type == FIXED64:
            pos += 8
        elif wire_type == FIXED32:
            pos += 4
        else:
            pos = skip_value(buf, pos, wire_type, end)
    if pos > end:
        raise WireUnsupported("field runs past the end of its message")
    return out


#: regex of one varint (at most 10 bytes)
VARINT_PATTERN = rb"[\x80-\xff]{0,9}[\x00-\x7f]"


def _is_repeated(field) -> bool:
    return field.is_repeated if hasattr(field, "is_repeated") else field.label == field.LABEL_REPEATED


def scalar_prefix_pattern(message_descriptor, below: int) -> bytes:
    """Regex of the fields numbered below `below` of a message as a serializer writes them (in
    field-number order, each optional); they must be singular scalars with one-byte keys."""
    out = b""
    for field in sorted(message_descriptor.fields, key=lambda f: f.number):
        if field.number >= below:
            break
        if field.type in (field.TYPE_MESSAGE, field.TYPE_GROUP, field.TYPE_STRING, field.TYPE_BYTES) \
                or field.number >= 16 or _is_repeated(field):
            raise ValueError(f"{message_descriptor.full_name}.{field.name} is not a singular scalar")
        if field.type in (field.TYPE_DOUBLE, field.TYPE_FIXED64, field.TYPE_SFIXED64):
            wire_type, value = FIXED64, rb".{8}"
        elif field.type in (field.TYPE_FLOAT, field.TYPE_FIXED32, field.TYPE_SFIXED32):
            wire_type, value = FIXED32, rb".{4}"
        else:
            wire_type, value = VARINT, VARINT_PATTERN
        out += b"(?:" + re.escape(bytes([(field.number << 3) | wire_type])) + value + b")?"
    return out


_RUN_PATTERNS: dict[tuple[int, int], re.Pattern] = {}


def _run_pattern(tag: int, length: int) -> re.Pattern:
    """Regex matching a run of entries `tag length <length bytes>` (one-byte tag and length)."""
    pattern = _RUN_PATTERNS.get((tag, length))
    if pattern is None:
        pattern = re.compile(b"(?:" + re.escape(bytes([tag, length])) + b".{%d})*" % length, re.DOTALL)
        _RUN_PATTERNS[(tag, length)] = pattern
    return pattern


class EntryRuns:
    """Where the entries of one hot field lie: runs of `count` entries of `length` bytes each, the
    first at `start`, entry k at start + k * (length + header). header is 2 (a one-byte tag and
    length precede every entry of the run) or 0 (a single entry; its header is not included)."""

    def __init__(self) -> None:
        self.starts: list[int] = []
        self.lengths: list[int] = []
        self.counts: list[int] = []
        self.headers: list[int] = []
        self.total = 0

    def add(self, start: int, length: int, count: int, header: int) -> None:
        self.starts.append(start)
        self.lengths.append(length)
        self.counts.append(count)
        self.headers.append(header)
        self.total += count


def collect_entries(buf: bytes, spans: Iterable[tuple[int, int]], field: int, need: int,
                    runs: EntryRuns) -> None:
    """Append to `runs` the first `need` occurrences of the length-delimited `field` in the message
    made of the byte ranges `spans` (a merged message: its parts in order). Raises WireUnsupported
    if there are fewer."""
    if need == 0:
        return
    tag = (field << 3) | LEN
    found = 0
    patterns = _RUN_PATTERNS
    starts, lengths, counts, headers = runs.starts, runs.lengths, runs.counts, runs.headers
    for start, end in spans:
        pos = start
        while pos < end:
            if buf[pos] == tag and tag < 0x80 and pos + 1 < end and buf[pos + 1] < 0x80:  # one-byte headers
                length = buf[pos + 1]
                pattern = patterns.get((tag, length)) or _run_pattern(tag, length)
                stop = pattern.match(buf, pos, end).end()
                n = (stop - pos) // (length + 2)
                if n == 0:
                    raise WireUnsupported("entry runs past the end of its message")
                found += n
                if found > need:
                    raise WireUnsupported(f"more than {need} entries of field {field}")
                starts.append(pos + 2)
                lengths.append(length)
                counts.append(n)
                headers.append(2)
                runs.total += n
                if found == need:
                    return
                pos = stop
                continue
            key, pos = read_varint(buf, pos)
            if key == tag:
                length, pos = read_varint(buf, pos)
                if pos + length > end:
                    raise WireUnsupported("entry runs past the end of its message")
                runs.add(pos, length, 1, 0)
                found += 1
                if found == need:
                    return
                pos += length
            else:
                pos = skip_value(buf, pos, key & 7, end)
    raise WireUnsupported(f"found {found} of {need} entries of field {field}")


# ----------------------------------------------------------------------------------------- decoding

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
