"""TFRecord framing: both CRCs checked on every read, offsets, truncation, the writer."""

from __future__ import annotations

import struct

import pytest

from data_prep.tfrecord import (
    RecordError,
    index_records,
    iter_records,
    masked_crc,
    read_record_at,
    write_records,
)

WOMD_SAMPLE = "/work/shared/data/womd/motion_data_one_scenario.tfrecord"
PAYLOADS = [b"first record", b"", b"x" * 1000, bytes(range(256))]


def _flip(path, pos: int) -> None:
    with open(path, "r+b") as f:
        f.seek(pos)
        b = f.read(1)
        f.seek(pos)
        f.write(bytes([b[0] ^ 0x01]))


def test_masked_crc_matches_a_real_tfrecord(tmp_path):
    """The CRCs that TensorFlow wrote into the WOMD sample are the ones we compute."""
    with open(WOMD_SAMPLE, "rb") as f:
        data = f.read()
    (length,) = struct.unpack("<Q", data[:8])
    assert masked_crc(data[:8]) == struct.unpack("<I", data[8:12])[0]
    assert masked_crc(data[12:12 + length]) == struct.unpack("<I", data[12 + length:16 + length])[0]
    assert [o for o, _ in iter_records(WOMD_SAMPLE)] == [0] == index_records(WOMD_SAMPLE)
    # our writer reproduces the file byte for byte
    write_records(tmp_path / "copy.tfrecord", [data[12:12 + length]])
    assert (tmp_path / "copy.tfrecord").read_bytes() == data


def test_masked_crc_formula():
    import google_crc32c

    crc = google_crc32c.value(b"abc")
    assert masked_crc(b"abc") == ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + 0xA282EAD8) % 2 ** 32


def test_write_then_read_every_way(tmp_path):
    path = tmp_path / "r.tfrecord"
    offsets = write_records(path, PAYLOADS)
    assert offsets[0] == 0 and offsets[1] == 16 + len(PAYLOADS[0])
    assert index_records(path) == offsets
    assert list(iter_records(path)) == list(zip(offsets, PAYLOADS))
    assert [read_record_at(path, o) for o in offsets] == PAYLOADS
    assert path.stat().st_size == sum(16 + len(p) for p in PAYLOADS)


def test_flipped_payload_byte(tmp_path):
    path = tmp_path / "r.tfrecord"
    offsets = write_records(path, PAYLOADS)
    _flip(path, offsets[2] + 12 + 500)
    with pytest.raises(RecordError, match="CRC mismatch in payload") as e:
        read_record_at(path, offsets[2])
    assert e.value.offset == offsets[2] and e.value.reason == "CRC mismatch in payload"
    # the length is intact, so every record stays reachable and the others read fine
    assert index_records(path) == offsets
    assert read_record_at(path, offsets[3]) == PAYLOADS[3]
    with pytest.raises(RecordError, match="CRC mismatch in payload"):
        list(iter_records(path))


def test_flipped_payload_crc_byte(tmp_path):
    path = tmp_path / "r.tfrecord"
    offsets = write_records(path, PAYLOADS)
    _flip(path, offsets[1] - 2)  # last CRC byte of record 0
    with pytest.raises(RecordError, match="CRC mismatch in payload"):
        read_record_at(path, offsets[0])
    assert read_record_at(path, offsets[1]) == PAYLOADS[1]


def test_flipped_length_crc_byte_resynchronises_the_index(tmp_path):
    path = tmp_path / "r.tfrecord"
    offsets = write_records(path, PAYLOADS)
    _flip(path, offsets[2] + 9)
    with pytest.raises(RecordError, match="CRC mismatch in length"):
        read_record_at(path, offsets[2])
    # the bad record is listed (its failure is reported), then the scan finds the next whole record
    skipped = []
    assert index_records(path, skipped) == offsets
    assert skipped == [(offsets[2], offsets[3] - offsets[2])]
    assert read_record_at(path, offsets[1]) == PAYLOADS[1]


def test_flipped_length_byte(tmp_path):
    path = tmp_path / "r.tfrecord"
    offsets = write_records(path, PAYLOADS)
    _flip(path, offsets[3])  # the length itself: its CRC no longer matches
    with pytest.raises(RecordError, match="CRC mismatch in length"):
        read_record_at(path, offsets[3])


@pytest.mark.parametrize("cut", [5, 12, 40, 1015])
def test_truncated_file(tmp_path, cut):
    path = tmp_path / "r.tfrecord"
    offsets = write_records(path, PAYLOADS)
    data = path.read_bytes()
    path.write_bytes(data[:offsets[2] + cut])  # record 2 (1000-byte payload) is cut
    assert index_records(path) == offsets[:3]
    with pytest.raises(RecordError, match="^truncated record") as e:
        read_record_at(path, offsets[2])
    assert e.value.offset == offsets[2] and str(path) in str(e.value)
    assert read_record_at(path, offsets[1]) == PAYLOADS[1]
    got = []
    with pytest.raises(RecordError, match="truncated record"):
        for item in iter_records(path):
            got.append(item)
    assert got == list(zip(offsets[:2], PAYLOADS[:2]))


def test_offset_outside_the_file(tmp_path):
    path = tmp_path / "r.tfrecord"
    write_records(path, PAYLOADS[:1])
    with pytest.raises(RecordError, match="truncated record"):
        read_record_at(path, 10_000)


def test_empty_file_has_no_records(tmp_path):
    path = tmp_path / "empty.tfrecord"
    path.write_bytes(b"")
    assert index_records(path) == [] and list(iter_records(path)) == []
