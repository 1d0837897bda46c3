"""AEDAT4 through the optional ``aedat`` decoder, on files built by hand in aedat4_builder.py."""

from __future__ import annotations

import numpy as np
import pytest
from aedat4_builder import write_aedat4

from evslip.core import DAVIS346, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.io import detect_format, open_events, read_events

pytest.importorskip("aedat", reason="the optional AEDAT4 decoder (evslip[aedat4]) is not installed")


def _events(n: int = 1000, seed: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_events(np.cumsum(rng.integers(0, 40, n)) + 1_600_000_000_000_000,
                       rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n))


def test_read_packets_in_any_chunking(tmp_path):
    ev = _events()
    f = tmp_path / "rec.aedat4"
    write_aedat4(f, [ev[:1], ev[1:400], ev[400:401], ev[401:]], 346, 260)
    assert detect_format(f) == "aedat4"
    ea = read_events(f)
    assert ea.geometry == DAVIS346 and ea.metadata["format"] == "aedat4"
    np.testing.assert_array_equal(ea.events, ev)
    for chunk_size in (1, 7, 399, 5000):
        chunks = list(open_events(f, chunk_size=chunk_size))
        assert max(c.shape[0] for c in chunks) <= chunk_size
        np.testing.assert_array_equal(np.concatenate(chunks), ev)


def test_bad_aedat4(tmp_path):
    ev = _events(50)
    f = tmp_path / "rec.aedat4"
    write_aedat4(f, [ev], 346, 260)
    data = f.read_bytes()
    f.write_bytes(data[:-37])  # cut inside the packet
    with pytest.raises(EventFormatError, match="packet 0 .*truncated") as info:
        read_events(f)
    header_len = int.from_bytes(data[14:18], "little")
    assert info.value.offset == 18 + header_len
    # a description that is not UTF-8 made the Rust decoder abort the process: caught before
    bad = bytearray(data)
    bad[18 + header_len - 40] = 0xDD
    f.write_bytes(bytes(bad))
    with pytest.raises(EventFormatError, match="UTF-8|description"):
        read_events(f)
    # an event vector longer than its packet
    bad = bytearray(data)
    bad[18 + header_len + 8 + 28:18 + header_len + 8 + 32] = (10**6).to_bytes(4, "little")
    f.write_bytes(bytes(bad))
    with pytest.raises(EventFormatError, match="do not fit"):
        read_events(f)
    f.write_bytes(data[:30])  # cut inside the header
    with pytest.raises(EventFormatError, match="AEDAT4"):
        read_events(f)
    write_aedat4(f, [ev[::-1]], 346, 260)
    with pytest.raises(EventFormatError, match="not sorted"):
        read_events(f)
    write_aedat4(f, [ev], 100, 100)
    with pytest.raises(EventFormatError, match="outside the 100x100"):
        read_events(f)
    write_aedat4(f, [ev], 346, 260)
    with pytest.raises(ConfigError, match="stream_id=3"):
        open_events(f, stream_id=3)


def test_event_bytes_the_decoder_does_not_check(tmp_path):
    """Was: an ``on`` byte of 2 read as ON, a negative int16 x as 65533 (the bag reader and
    every other reader refuse such values)."""
    ev = _events(3)
    f = tmp_path / "rec.aedat4"
    write_aedat4(f, [ev], 346, 260)
    data = f.read_bytes()
    first = len(data) - 3 * 16  # the 16-byte events end the file
    for field_at, value, match in ((12, b"\x02", "event 1 has on=2"),
                                   (8, (-3).to_bytes(2, "little", signed=True), "event 1 has x=-3"),
                                   (10, (-1).to_bytes(2, "little", signed=True), "event 1 has y=-1")):
        bad = bytearray(data)
        at = first + 16 + field_at
        bad[at:at + len(value)] = value
        f.write_bytes(bytes(bad))
        with pytest.raises(EventFormatError, match=match) as info:
            read_events(f)
        assert info.value.offset == at


def test_sizes_and_coordinates_at_the_format_limits(tmp_path):
    ev = make_events([1, 2], [32767, 0], [0, 32767], [1, 0])  # int16 in the file
    f = tmp_path / "rec.aedat4"
    write_aedat4(f, [ev], 65535, 65535)  # sizeX, sizeY: uint16
    ea = read_events(f)
    assert ea.geometry.width == 65535
    np.testing.assert_array_equal(ea.events, ev)
    for w in (65536, 0):
        write_aedat4(f, [ev], w, 65535)
        with pytest.raises(EventFormatError, match="no valid sizeX/sizeY"):
            read_events(f)
