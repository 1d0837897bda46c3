"""The shared event ring of the live view (evslip.viz.event_ring): what the loop writes, the
view process reads back, across wraps; no room until what it read is acknowledged."""

from __future__ import annotations

import os

import numpy as np
import pytest

from evslip.core import EVENT_DTYPE
from evslip.errors import EventFormatError
from evslip.viz import rerun_view as rv
from evslip.viz.event_ring import RingReader, RingWriter, read_segments

pytestmark = pytest.mark.skipif(os.name != "posix", reason="the view process is POSIX-only")


def _chunk(rng, n, t0):
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t"] = t0 + np.arange(n)
    ev["x"], ev["y"] = rng.integers(0, 240, n), rng.integers(0, 180, n)
    ev["p"] = rng.integers(0, 2, n)
    return ev, rng.integers(0, 3, n).astype(np.int8)


def _put(writer, ev, lab) -> bool:
    """What RerunView.tap does with a chunk."""
    if writer.p + len(ev) > writer.end and not writer.room(len(ev)):
        return False
    writer.write_events(ev)
    writer.write_labels(lab)
    writer.p += len(ev)
    return True


@pytest.fixture
def ring():
    writer = RingWriter(4096)
    reader = RingReader(os.dup(writer.fd), os.dup(writer.ack_w), writer.capacity)
    yield writer, reader
    reader.close()
    writer.close()


def test_what_is_written_is_read_back_across_wraps(ring):
    writer, reader = ring
    assert writer.capacity == 4096
    rng = np.random.default_rng(3)
    t0, wraps = 0, 0
    for _ in range(12):  # (12 batches of 2 chunks of 700: 4 laps of the ring)
        sent = []
        for _ in range(2):
            ev, lab = _chunk(rng, 700, t0)
            t0 += 700
            assert _put(writer, ev, lab)
            sent.append((ev, lab))
        segments, end = writer.take()
        wraps += len(segments) - 1
        assert all(0 <= a < b <= writer.capacity for a, b in segments)
        got_ev, got_lab = reader.read(segments, True)
        np.testing.assert_array_equal(np.frombuffer(got_ev, EVENT_DTYPE),
                                      np.concatenate([e for e, _ in sent]))
        np.testing.assert_array_equal(np.frombuffer(got_lab, np.int8),
                                      np.concatenate([lab for _, lab in sent]))
        reader.ack(end)
        writer.poll()
        assert writer.consumed == end == writer.written
    # 5 chunks a lap (the tail after them stays unused), some batches split at the ring's end
    assert writer.lap // writer.capacity == 4 and wraps >= 1


def test_no_room_until_the_view_acknowledges(ring):
    writer, reader = ring
    rng = np.random.default_rng(4)
    put = 0
    while _put(writer, *_chunk(rng, 1000, put)):
        put += 1000
    assert put == 4000  # (the fifth does not fit: nothing was read yet)
    segments, end = writer.take()
    assert segments == [(0, 4000)] and end == 4000
    writer.poll()  # (nothing acknowledged)
    assert not _put(writer, *_chunk(rng, 1000, put))
    reader.ack(2000)  # (half read: the start of the next lap is free)
    writer.poll()
    assert _put(writer, *_chunk(rng, 1000, put))
    assert writer.lap == 4096 and writer.p == 1000
    assert not _put(writer, *_chunk(rng, 1500, put))  # (past what was read)
    assert not writer.room(5000)  # (larger than the ring: never)


def test_an_old_acknowledgement_never_frees_a_new_lap(ring):
    writer, reader = ring
    rng = np.random.default_rng(5)
    for _ in range(4):
        assert _put(writer, *_chunk(rng, 1000, 0))
    _, end = writer.take()
    reader.ack(end)
    writer.poll()
    for _ in range(4):  # (the next lap: 4000 more)
        assert _put(writer, *_chunk(rng, 1000, 0))
    reader.ack(end)  # (again the old position, e.g. a late duplicate)
    writer.poll()
    assert not _put(writer, *_chunk(rng, 1000, 0))


@pytest.mark.parametrize("spec", [None, [[0, 5000]], [[-1, 3]], [[3, 2]], [[0, True]],
                                  [[0, 1, 2]], "0:3", [[0, 10], [5, 20]], [[0, 10], [0, 10]],
                                  [[k, k + 1] for k in range(9)]],
                         ids=["none", "beyond", "negative", "reversed", "bool", "triple",
                              "text", "overlap", "twice", "too-many"])
def test_segments_outside_the_ring_or_overlapping_are_refused(spec):
    """(Overlapping ranges could make the view process copy the ring over and over.)"""
    assert read_segments(spec, 4096) is None
    assert read_segments([[3000, 4096], [0, 1000]], 4096) == [(3000, 4096), (0, 1000)]


@pytest.mark.parametrize("ring", [None, [], "x", {"end": -1}, {"end": 1 << 64}, {"end": 1.5},
                                  {"end": True}])
def test_a_ring_end_that_is_not_a_position_is_none(ring):
    assert rv._ring_end({"ring": ring}) is None
    assert rv._ring_end({"ring": {"end": (1 << 64) - 1}}) == (1 << 64) - 1


def test_a_batch_naming_ranges_outside_the_ring_is_refused(ring):
    _, reader = ring
    header = {"type": "batch", "finish": False, "dropped": 0, "blocks": [], "thresholds": [],
              "commands": [], "ring": {"segments": [[0, 10 ** 9]], "end": 5,
                                       "labelled": True}}
    with pytest.raises(EventFormatError, match="inside the ring"):
        rv._decode_batch(header, [], 1, reader)
    with pytest.raises(EventFormatError, match="not shared"):
        rv._decode_batch(header, [], 1, None)
    header["ring"]["segments"] = [[0, 2]]
    for end in (-1, 1 << 64):  # (an acknowledgement is an unsigned 64-bit count)
        header["ring"]["end"] = end
        with pytest.raises(EventFormatError, match="'end' must be a position"):
            rv._decode_batch(header, [], 1, reader)
    header["ring"]["end"] = 5
    header["ring"]["segments"] = [[0, 2]]
    raw = rv._decode_batch(header, [], 1, reader)
    assert [len(b) for b in raw["events"][0]] == [2 * EVENT_DTYPE.itemsize]


def test_a_strided_chunk_tapped_before_the_start_is_in_the_ring(tmp_path):
    """The ring exists from the view's creation (a tap before ``start`` writes into it), and a
    chunk that is a strided view (an approach without features passes the caller's array on
    as it is) is written as its events, not refused."""
    from evslip.core import SensorGeometry

    rng = np.random.default_rng(6)
    ev, lab = _chunk(rng, 400, 0)
    view = rv.RerunView(rv.Destination(save=str(tmp_path / "v.rrd")), SensorGeometry(240, 180),
                        window_us=500, start=False, ring_events=4096)
    try:
        view.tap(ev[::2], lab[::2])
        view.tap(ev[1::2], None)  # (labelled once: a chunk without labels is flat)
        segments, end = view._ring.take()
        reader = RingReader(os.dup(view._ring.fd), os.dup(view._ring.ack_w),
                            view._ring.capacity)
        got_ev, got_lab = reader.read(segments, True)
        reader.close()
    finally:
        view.close()
    assert end == 400 and view.n_dropped == 0 and view._ring is None  # (closed at close)
    np.testing.assert_array_equal(np.frombuffer(got_ev, EVENT_DTYPE),
                                  np.concatenate([ev[::2], ev[1::2]]))
    np.testing.assert_array_equal(np.frombuffer(got_lab, np.int8),
                                  np.concatenate([lab[::2], np.zeros(200, np.int8)]))
