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
3. `FixedFieldsDecoder` (`data_prep.protowire_decode`) decodes the entries of a message type made of
   fixed64 / fixed32 / varint-bool fields with numpy, one layout at a time.

Anything else (an unknown field inside a hot entry, a wire type that does not match the schema, a
group, a varint of 10 bytes, a count that disagrees) raises `WireUnsupported`: callers then use their
per-message reference path, so results never depend on this module recognising a layout.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

_MASK64 = (1 << 64) - 1

#: wire types
VARINT, FIXED64, LEN, FIXED32 = 0, 1, 2, 5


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
