"""Serial DAQ framing: CRC, frame layout, parser resynchronisation, lost/duplicate detection.

Independent references: the CRC-16/CCITT-FALSE check value 0x29B1 of b"123456789"
(the catalogue value of that CRC), and a frame written out byte by byte from the
layout table in :mod:`shakerlab.drivers.daq`'s docstring.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shakerlab.drivers import daq as dq


def test_crc_check_value() -> None:
    assert dq.crc16(b"123456789") == 0x29B1


def test_frame_layout_byte_by_byte() -> None:
    payload = bytes([0x01, 0x02, 0x03])
    body = bytes([0x01]) + (3).to_bytes(2, "little") + (7).to_bytes(4, "little") + (1000).to_bytes(8, "little") + payload
    expected = b"\xa5\x5a" + body + dq.crc16(body).to_bytes(2, "little")
    assert dq.encode_frame(dq.FrameType.DATA, 7, 1000, payload) == expected
    frames = dq.FrameParser().feed(expected)
    assert frames == [dq.Frame(1, 7, 1000, payload)]


def test_data_round_trip_and_counts() -> None:
    ins = np.array([1, -2, 2**31 - 1, -(2**31), 0, 5])
    outs = np.array([-32768, 32767, 0, 1, -1, 7])
    raw = dq.encode_data(42, 123456, 0x0003, 17, 9, ins, outs)
    (f,) = dq.FrameParser().feed(raw)
    status, fifo, index, i2, o2 = dq.decode_data(f.payload, 6, 6)
    assert (f.seq, f.timestamp_us, status, fifo, index) == (42, 123456, 3, 17, 9)
    np.testing.assert_array_equal(i2, ins)
    np.testing.assert_array_equal(o2, outs)
    with pytest.raises(ValueError, match="expected"):
        dq.decode_data(f.payload, 6, 5)


def test_setpoint_frames_split_and_reassemble() -> None:
    rows = np.arange(6 * 21).reshape(21, 6) - 60
    frames = dq.encode_setpoints(100, rows)
    assert len(frames) == 3
    parsed = dq.FrameParser().feed(b"".join(frames))
    assert [f.seq for f in parsed] == [100, 108, 116]
    back = np.vstack([dq.decode_setpoints(f.payload, 6) for f in parsed])
    np.testing.assert_array_equal(back, rows)


def test_info_round_trip() -> None:
    info = dq.DaqInfo(6, 6, 8192, 800.0, np.full(6, 2.4e-6), np.full(6, 4.5e-6))
    back = dq.DaqInfo.decode(info.encode())
    assert (back.n_in, back.n_out, back.fifo_capacity, back.sample_rate) == (6, 6, 8192, 800.0)
    np.testing.assert_array_equal(back.in_lsb, info.in_lsb)


def _stream(n: int) -> list[bytes]:
    return [dq.encode_data(k, k * 1250, 1, 0, k, np.arange(6) * k) for k in range(n)]


def test_corrupt_frame_is_counted_and_skipped() -> None:
    frames = _stream(10)
    bad = bytearray(frames[4])
    bad[len(bad) // 2] ^= 0x5A
    frames[4] = bytes(bad)
    p = dq.FrameParser()
    got = p.feed(b"".join(frames))
    assert [f.seq for f in got] == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    assert p.stats.corrupt >= 1
    tr = dq.SequenceTracker()
    for f in got:
        tr.accept(f.seq)
    assert tr.stats.lost == 1 and tr.stats.duplicate == 0


def test_junk_between_frames_resynchronises() -> None:
    frames = _stream(5)
    junk = b"\x00\xa5\x13\x5a\xa5"          # includes a false start of the sync word
    p = dq.FrameParser()
    got = p.feed(junk + frames[0] + junk + frames[1] + frames[2] + junk)
    got += p.feed(frames[3] + frames[4])
    assert [f.seq for f in got] == [0, 1, 2, 3, 4]
    assert p.stats.resync_bytes >= 2 * len(junk) - 2


def test_duplicates_and_gaps() -> None:
    tr = dq.SequenceTracker()
    for seq in [0, 1, 2, 2, 5, 4, 6, 9]:
        tr.accept(seq)
    assert tr.stats.duplicate == 2          # the second 2, and 4 after 5
    assert tr.stats.lost == 2 + 2           # 3, 4 then 7, 8
    assert tr.stats.received == 6


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=97), min_size=1, max_size=30))
def test_any_chunking_gives_the_same_frames(cuts: list[int]) -> None:
    data = b"".join(_stream(12))
    p = dq.FrameParser()
    got = []
    i = 0
    for c in itertools_cycle(cuts):
        if i >= len(data):
            break
        got += p.feed(data[i:i + c])
        i += c
    assert [f.seq for f in got] == list(range(12))
    assert p.stats.corrupt == 0 and p.stats.resync_bytes == 0


def itertools_cycle(xs: list[int]):  # type: ignore[no-untyped-def]
    while True:
        yield from xs


def test_oversize_length_field_is_not_trusted() -> None:
    good = _stream(2)
    fake = b"\xa5\x5a" + struct.pack("<BHIQ", 1, 60000, 0, 0)
    p = dq.FrameParser()
    got = p.feed(fake + good[0] + good[1])
    assert [f.seq for f in got] == [0, 1] and p.stats.oversize == 1
