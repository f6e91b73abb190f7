"""TFRecord framing: a reader that verifies both CRC32C checksums of every record, and a writer.

A TFRecord file is a sequence of records, each framed as

    uint64 length            (little endian)
    uint32 masked_crc32c(length bytes)
    byte   payload[length]
    uint32 masked_crc32c(payload)

with masked_crc(c) = ((c >> 15) | (c << 17)) + 0xa282ead8 (mod 2^32). The `tfrecord` package checks
neither CRC, so a flipped bit can parse as a valid proto with wrong values; here every read checks both.
No TensorFlow is needed.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator

import google_crc32c
import numpy as np

_HEADER = 12  # 8-byte length + 4-byte length CRC
_FOOTER = 4  # payload CRC
_MASK_DELTA = 0xA282EAD8


class RecordError(ValueError):
    """A record that cannot be read: its reason starts with "truncated record", "CRC mismatch in
    length" or "CRC mismatch in payload" and names the byte offset."""

    def __init__(self, path: str, offset: int, reason: str):
        super().__init__(f"{reason} (record at byte {offset} of {path})")
        self.path = str(path)
        self.offset = int(offset)
        self.reason = reason


def masked_crc(data: bytes) -> int:
    """TFRecord's masked CRC32C of `data`."""
    crc = google_crc32c.value(data)
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + _MASK_DELTA) & 0xFFFFFFFF


def _read_header(f, path: str, offset: int, file_size: int) -> int:
    """Read and check the 12-byte header at the current position; return the payload length."""
    header = f.read(_HEADER)
    if len(header) < _HEADER:
        raise RecordError(path, offset, f"truncated record: header has {len(header)} of {_HEADER} bytes")
    length_bytes = header[:8]
    (length,) = struct.unpack("<Q", length_bytes)
    (length_crc,) = struct.unpack("<I", header[8:])
    if masked_crc(length_bytes) != length_crc:
        raise RecordError(path, offset, "CRC mismatch in length")
    available = file_size - offset - _HEADER
    if length + _FOOTER > available:
        raise RecordError(path, offset, f"truncated record: needs {length + _FOOTER} bytes after the header, "
                                        f"file has {max(available, 0)}")
    return length


def _read_payload(f, path: str, offset: int, length: int) -> bytes:
    payload = f.read(length)
    footer = f.read(_FOOTER)
    if len(payload) < length or len(footer) < _FOOTER:
        raise RecordError(path, offset, "truncated record: file ended inside the payload")
    if masked_crc(payload) != struct.unpack("<I", footer)[0]:
        raise RecordError(path, offset, "CRC mismatch in payload")
    return payload


def iter_records(path: str | os.PathLike) -> Iterator[tuple[int, bytes]]:
    """Yield (byte offset, payload) of every record, in file order.

    Raises `RecordError` at the first bad record (nothing after a bad length can be located).
    """
    path = str(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        offset = 0
        while offset < size:
            length = _read_header(f, path, offset, size)
            yield offset, _read_payload(f, path, offset, length)
            offset += _HEADER + length + _FOOTER


def read_record_at(path: str | os.PathLike, offset: int) -> bytes:
    """The payload of the record starting at byte `offset`, both CRCs checked; raises `RecordError`."""
    path = str(path)
    size = os.path.getsize(path)
    if not 0 <= offset < size:
        raise RecordError(path, offset, f"truncated record: offset outside the file of {size} bytes")
    with open(path, "rb") as f:
        f.seek(offset)
        length = _read_header(f, path, offset, size)
        return _read_payload(f, path, offset, length)


_SCAN_CHUNK = 1 << 22


def _valid_record_at(f, offset: int, size: int) -> bool:
    """Whether a whole record with both CRCs right starts at `offset` (`f` is positioned anywhere)."""
    f.seek(offset)
    header = f.read(_HEADER)
    if len(header) < _HEADER or masked_crc(header[:8]) != struct.unpack("<I", header[8:])[0]:
        return False
    (length,) = struct.unpack("<Q", header[:8])
    if offset + _HEADER + length + _FOOTER > size:
        return False
    payload = f.read(length)
    footer = f.read(_FOOTER)
    return len(footer) == _FOOTER and masked_crc(payload) == struct.unpack("<I", footer)[0]


def next_valid_record(path: str | os.PathLike, start: int) -> int | None:
    """The first offset >= `start` where a whole record with a right length CRC *and* payload CRC
    begins (how to resynchronise after a corrupted length field), or None if there is none.

    Only positions whose length is < 4 GiB and whose 12-byte header passes the length CRC are tried
    further (a false match is a 1-in-2^32 event per byte, then the payload CRC must match too).
    """
    path = str(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        pos = max(int(start), 0)
        while pos + _HEADER + _FOOTER <= size:
            f.seek(pos)
            block = f.read(_SCAN_CHUNK + _HEADER)
            last = min(len(block) - _HEADER, _SCAN_CHUNK - 1)
            b = np.frombuffer(block, np.uint8)
            # candidates: the 4 high bytes of the length are zero (records < 4 GiB, as every WOMD one)
            zero_high = ((b[4:last + 5] == 0) & (b[5:last + 6] == 0) & (b[6:last + 7] == 0)
                         & (b[7:last + 8] == 0))
            for i in np.flatnonzero(zero_high).tolist():
                if masked_crc(block[i:i + 8]) != int.from_bytes(block[i + 8:i + 12], "little"):
                    continue
                if _valid_record_at(f, pos + i, size):
                    return pos + i
            pos += last + 1
    return None


def index_records(path: str | os.PathLike, skipped: list[tuple[int, int]] | None = None) -> list[int]:
    """Byte offsets of all records, found by reading the headers (length CRC checked).

    A record whose header is bad or truncated is still listed (reading it with `read_record_at`
    raises the `RecordError` that says why); the scan then resynchronises on the next offset where a
    whole record with both CRCs right begins (`next_valid_record`) and goes on from there. Each
    unreadable stretch is appended to `skipped` as (start offset, bytes skipped). Payload CRCs of
    records with a good header are not checked here; a bad payload does not hide the records after it.
    """
    path = str(path)
    size = os.path.getsize(path)
    offsets: list[int] = []
    with open(path, "rb") as f:
        offset = 0
        while offset < size:
            offsets.append(offset)
            f.seek(offset)
            try:
                length = _read_header(f, path, offset, size)
            except RecordError:
                resume = next_valid_record(path, offset + 1)
                if skipped is not None:
                    skipped.append((offset, (size if resume is None else resume) - offset))
                if resume is None:
                    break
                offset = resume
                continue
            offset += _HEADER + length + _FOOTER
    return offsets


def write_records(path: str | os.PathLike, payloads: Iterable[bytes]) -> list[int]:
    """Write `payloads` as a TFRecord file (replacing it); return the byte offset of each record."""
    offsets = []
    with open(path, "wb") as f:
        for payload in payloads:
            payload = bytes(payload)
            offsets.append(f.tell())
            length_bytes = struct.pack("<Q", len(payload))
            f.write(length_bytes)
            f.write(struct.pack("<I", masked_crc(length_bytes)))
            f.write(payload)
            f.write(struct.pack("<I", masked_crc(payload)))
    return offsets
