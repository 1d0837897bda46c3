"""Operations on events: slicing, concatenation, time windows (chunk-invariant), count images."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import DAVIS240C, EventArray, SensorGeometry, make_events
from evslip.events import (
    TimeWindowRechunker,
    concatenate,
    event_frame,
    rechunk_by_time,
    select_polarity,
    slice_time,
)


def _events(n=1000, seed=0, geometry=DAVIS240C):
    rng = np.random.default_rng(seed)
    return make_events(np.cumsum(rng.integers(0, 50, n)), rng.integers(0, geometry.width, n),
                       rng.integers(0, geometry.height, n), rng.integers(0, 2, n))


def test_slice_time_half_open_and_container():
    ev = _events()
    t = ev["t"]
    a, b = int(t[100]), int(t[700])
    part = slice_time(ev, a, b)
    assert part["t"].min() >= a and part["t"].max() < b
    assert len(part) == np.count_nonzero((t >= a) & (t < b))
    assert len(slice_time(ev, b, a)) == 0
    ea = EventArray(ev, DAVIS240C)
    assert isinstance(slice_time(ea, a, b), EventArray)
    np.testing.assert_array_equal(slice_time(ea, a, b).events, part)


def test_concatenate():
    ev = _events()
    parts = np.array_split(ev, 5)
    np.testing.assert_array_equal(concatenate(parts), ev)
    out = concatenate([EventArray(p, DAVIS240C) for p in parts])
    assert isinstance(out, EventArray) and len(out) == len(ev)
    with pytest.raises(ValueError, match="before the previous part ends"):
        concatenate([parts[1], parts[0]])
    assert len(concatenate([])) == 0


def test_select_polarity():
    ev = _events()
    on = select_polarity(ev, "on")
    off = select_polarity(ev, 0)
    assert (on["p"] == 1).all() and (off["p"] == 0).all() and len(on) + len(off) == len(ev)
    with pytest.raises(ValueError):
        select_polarity(ev, -1)


def _naive_windows(ev, window_us, origin):
    """Windows by direct masking: [origin + k w, origin + (k + 1) w) up to the last event."""
    last_k = (int(ev["t"][-1]) - origin) // window_us
    return [(origin + k * window_us,
             ev[(ev["t"] >= origin + k * window_us) & (ev["t"] < origin + (k + 1) * window_us)])
            for k in range(last_k + 1)]


@settings(max_examples=60, deadline=None)
@given(cuts=st.lists(st.integers(0, 1000), max_size=12), window_us=st.integers(100, 5000),
       seed=st.integers(0, 5))
def test_rechunk_by_time_is_chunk_invariant(cuts, window_us, seed):
    ev = _events(seed=seed)
    ev["t"][500:] += 20_000  # a silence: empty windows must appear
    chunks = np.split(ev, sorted(cuts))
    windows = list(rechunk_by_time(chunks, window_us))
    expected = _naive_windows(ev, window_us, int(ev["t"][0]))
    assert [w.start_us for w in windows] == [s for s, _ in expected]
    for w, (_, e) in zip(windows, expected, strict=True):
        assert w.end_us - w.start_us == window_us
        np.testing.assert_array_equal(w.events, e)


def test_rechunker_advance_to_closes_quiet_windows():
    r = TimeWindowRechunker(100, origin_us=0)
    assert [w.start_us for w in r.push(make_events([5, 150], [0, 0], [0, 0], [1, 1]))] == [0]
    closed = r.advance_to(420)
    assert [(w.start_us, len(w.events)) for w in closed] == [(100, 1), (200, 0), (300, 0)]
    with pytest.raises(ValueError):
        r.push(make_events([10], [0], [0], [1]))
    assert r.flush() == []


def test_event_frame_indexing_and_edges():
    g = SensorGeometry(7, 5)
    ev = make_events([1, 2, 3, 4, 5], [6, 6, 0, 6, 3], [4, 4, 0, 0, 2], [1, 0, 1, 1, 0])
    frame = event_frame(ev, g)
    assert frame.shape == (5, 7)
    assert frame[4, 6] == 2 and frame[0, 0] == 1 and frame[0, 6] == 1 and frame[2, 3] == 1
    assert frame.sum() == 5
    assert event_frame(ev, g, polarity="off")[4, 6] == 1
    signed = event_frame(ev, g, signed=True)
    assert signed[4, 6] == 0 and signed[2, 3] == -1
    ea = EventArray(_events(geometry=g), g)
    full = event_frame(ea)
    np.testing.assert_array_equal(full, event_frame(ea, polarity=1) + event_frame(ea, polarity=0))
    with pytest.raises(ValueError, match="outside"):
        event_frame(ev, SensorGeometry(6, 5))


def test_the_one_array_operations_take_a_recording_path(tmp_path):
    """Issue 19 item 4: a path wherever an EventArray is taken (read through as_events)."""
    from evslip.events import as_events, event_frame, select_polarity, slice_time
    from evslip.io import write_events

    ea = EventArray(make_events([1, 2, 3, 4], [0, 1, 2, 1], [0, 0, 1, 1], [1, 0, 1, 1]),
                    SensorGeometry(3, 2))
    path = tmp_path / "ev.h5"  # (evslip's HDF5 keeps the sensor size)
    write_events(path, ea)
    assert as_events(path).events.tolist() == ea.events.tolist()
    assert slice_time(path, 2, 4).events["t"].tolist() == [2, 3]
    assert slice_time(str(path), 2, 4).events["t"].tolist() == [2, 3]
    assert select_polarity(path, "off").events["t"].tolist() == [2]
    assert event_frame(path).tolist() == event_frame(ea).tolist()
