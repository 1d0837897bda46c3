"""Windows: kernel vs plain twin, chunk invariance, empty windows, bounds, origin, quiet sensor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detection.naive_windows import naive_listed, naive_windows
from evslip.detection.windows import (
    EMPTY_RUN_LISTED,
    WindowCounter,
    WindowCounts,
    check_window,
    count_windows,
)
from evslip.errors import ConfigError, DetectionError


def _rows(w: WindowCounts) -> list[tuple]:
    return list(zip(w.start_us.tolist(), w.raw.tolist(), w.edge.tolist(), w.corner.tolist(),
                    w.on.tolist(), w.off.tolist(), strict=True))


def _random_stream(seed: int, n: int = 400, span_us: int = 20_000):
    rng = np.random.default_rng(seed)
    # Bursts and gaps, so that empty windows and crowded ones both occur.
    t = np.sort(np.concatenate([rng.integers(0, span_us, n // 2),
                                rng.integers(span_us // 3, span_us // 3 + 800, n - n // 2)]))
    labels = rng.integers(0, 3, t.size).astype(np.int8)
    p = rng.integers(0, 2, t.size).astype(np.int8)
    return t.astype(np.int64) + 1_000, labels, p


@pytest.mark.parametrize("window_us,step_us", [(500, None), (500, 100), (1000, 250), (37, None)])
@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_matches_plain_twin(window_us, step_us, seed):
    t, labels, p = _random_stream(seed)
    origin = 900
    wc = WindowCounter(window_us, origin, step_us)
    complete = wc.push(t, labels, p)
    flushed = wc.flush()
    step = step_us or window_us
    expect_complete = naive_windows(t, labels, p, window_us=window_us, step_us=step,
                                    origin_us=origin, horizon_us=int(t[-1]))
    assert _rows(complete) == expect_complete
    expect_all = naive_windows(t, labels, p, window_us=window_us, step_us=step, origin_us=origin,
                               horizon_us=int(t[-1]), flush_until_us=int(t[-1]) + 1)
    assert _rows(WindowCounts.concatenate([complete, flushed])) == expect_all
    if step == window_us:  # tiling windows count every event exactly once
        assert int(complete.raw.sum() + flushed.raw.sum()) == t.size


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), cuts=st.lists(st.integers(0, 400), max_size=8),
       step_div=st.sampled_from([1, 2, 5]), with_labels=st.booleans())
def test_chunk_invariance(seed, cuts, step_div, with_labels):
    t, labels, p = _random_stream(seed)
    labels = labels if with_labels else None
    window = 500
    whole = count_windows(t, labels, p, window_us=window, step_us=window // step_div,
                          origin_us=1_000)
    wc = WindowCounter(window, 1_000, window // step_div)
    parts = []
    bounds = [0, *sorted(cuts), t.size]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        parts.append(wc.push(t[a:b], None if labels is None else labels[a:b], p[a:b]))
    parts.append(wc.flush())
    assert _rows(WindowCounts.concatenate(parts)) == _rows(whole)


def test_every_window_present_even_when_empty_and_half_open():
    t = np.array([0, 499, 500, 2600], dtype=np.int64)  # 1000..2499 silent
    p = np.array([1, 0, 1, 1], dtype=np.int8)
    w = count_windows(t, None, p, window_us=500, origin_us=0)
    assert w.start_us.tolist() == [0, 500, 1000, 1500, 2000, 2500]
    assert w.raw.tolist() == [2, 1, 0, 0, 0, 1]  # 500 belongs to [500, 1000), not [0, 500)
    assert w.on.tolist() == [1, 1, 0, 0, 0, 1] and w.off.tolist() == [1, 0, 0, 0, 0, 0]
    assert np.all(np.diff(w.start_us) == 500)


def test_origin_defaults_to_first_event_and_is_stated():
    t = np.array([1234, 1300, 1800], dtype=np.int64)
    wc = WindowCounter(500)
    out = wc.push(t, None, np.ones(3, dtype=np.int8))
    assert wc.origin_us == 1234
    assert out.start_us.tolist() == [1234]  # [1234, 1734) complete once 1800 was seen
    assert wc.next_start_us == 1734


def test_last_partial_window_is_held_until_complete():
    wc = WindowCounter(500, 0)
    one = np.ones(1, dtype=np.int8)
    assert len(wc.push(np.array([10]), None, one)) == 0
    assert len(wc.push(np.array([499]), None, one)) == 0  # [0, 500) may still get events at 499
    out = wc.push(np.array([500]), None, one)
    assert out.start_us.tolist() == [0] and out.raw.tolist() == [2]


def test_advance_to_closes_windows_of_a_quiet_sensor():
    wc = WindowCounter(500, 0)
    wc.push(np.array([100, 200]), None, np.array([1, 0], dtype=np.int8))
    out = wc.advance_to(2_000)
    assert out.start_us.tolist() == [0, 500, 1000, 1500]
    assert out.raw.tolist() == [2, 0, 0, 0]
    assert len(wc.advance_to(1_000)) == 0  # the past is already done
    out = wc.advance_to(2_499)
    assert len(out) == 0
    assert wc.advance_to(2_500).start_us.tolist() == [2000]
    # Events still allowed at the advanced time, not before it.
    later = wc.push(np.array([2_500, 3_100]), None, np.ones(2, dtype=np.int8))
    assert later.start_us.tolist() == [2500] and later.raw.tolist() == [1]


def test_advance_before_any_event_sets_the_origin():
    wc = WindowCounter(100)
    assert len(wc.advance_to(5_000)) == 0 and wc.origin_us == 5_000
    out = wc.push(np.array([5_050, 5_350]), None, np.ones(2, dtype=np.int8))
    assert out.start_us.tolist() == [5_000, 5_100, 5_200] and out.raw.tolist() == [1, 0, 0]


def test_flush_reports_started_windows_and_ends_the_stream():
    wc = WindowCounter(500, 0, 250)
    wc.push(np.array([100, 600]), None, np.ones(2, dtype=np.int8))
    out = wc.flush()
    # Windows starting before 601 not yet reported: [250, 750) and [500, 1000).
    assert out.start_us.tolist() == [250, 500] and out.raw.tolist() == [1, 1]
    with pytest.raises(DetectionError, match="flushed"):
        wc.push(np.array([700]), None, np.ones(1, dtype=np.int8))
    assert len(WindowCounter(500).flush()) == 0


def test_sliding_windows_count_each_event_in_every_window_holding_it():
    w = count_windows(np.array([0, 260], dtype=np.int64), None, np.ones(2, dtype=np.int8),
                      window_us=500, step_us=250, origin_us=0)
    assert list(zip(w.start_us.tolist(), w.raw.tolist(), strict=True)) == [(0, 2), (250, 1)]


@pytest.mark.parametrize("t,labels,p,match", [
    ([5, 3], None, [1, 1], "before the previous"),
    ([1, 20_000, 30], None, [1, 1, 1], "before the previous|not sorted"),
    ([1, 2], None, [1, 2], "polarity 2"),
    ([1, 2], [0, 3], [1, 1], "label 3"),
    ([1, 2], [0], [1, 1], "labels for 2 events"),
])
def test_bad_input_is_a_detection_error(t, labels, p, match):
    wc = WindowCounter(500, 0)
    lab = None if labels is None else np.array(labels, dtype=np.int8)
    with pytest.raises(DetectionError, match=match):
        wc.push(np.array(t, dtype=np.int64), lab, np.array(p, dtype=np.int8))


def test_time_must_not_go_back_across_chunks_or_before_origin():
    wc = WindowCounter(500, 1_000)
    with pytest.raises(DetectionError, match="before the window origin"):
        wc.push(np.array([999]), None, np.ones(1, dtype=np.int8))
    wc = WindowCounter(500, 0)
    wc.push(np.array([700]), None, np.ones(1, dtype=np.int8))
    with pytest.raises(DetectionError, match="backwards"):
        wc.push(np.array([699]), None, np.ones(1, dtype=np.int8))


@pytest.mark.parametrize("window,step", [(0, None), (-5, None), (500, 300), (500, 600),
                                         (2.5, None), (True, None)])
def test_window_must_divide_sensibly(window, step):
    with pytest.raises(ConfigError):
        check_window(window, step)


def test_large_gap_inside_one_chunk_is_listed_compactly():
    t = np.array([0, 10_000_000], dtype=np.int64)  # 19 999 empty windows between
    w = count_windows(t, None, np.ones(2, dtype=np.int8), window_us=500, origin_us=0)
    assert w.n_windows == 20_001 and w.raw.sum() == 2 and w.raw[0] == 1 and w.raw[-1] == 1
    # the window of each event and the first 64 empty windows of the silence
    assert len(w) == 2 + EMPTY_RUN_LISTED and not w.is_dense
    assert w.start_us[:66].tolist() == [500 * k for k in range(65)] + [10_000_000]
    d = w.dense()
    assert d.is_dense and len(d) == 20_001 and d.raw.tolist() == [1] + [0] * 19_999 + [1]


def test_write_csv(tmp_path):
    w = count_windows(np.array([0, 600]), np.array([1, 2], dtype=np.int8),
                      np.array([1, 0], dtype=np.int8), window_us=500, origin_us=0)
    path = tmp_path / "w.csv"
    w.write_csv(path, {"slip": np.array([0, 1])})
    lines = path.read_text().splitlines()
    assert lines == ["start_us,end_us,raw,edge,corner,on,off,slip", "0,500,1,1,0,1,0,0",
                     "500,1000,1,0,1,0,1,1"]


def test_a_rejected_chunk_leaves_the_counter_unchanged():
    one = np.ones(3, dtype=np.int8)
    wc = WindowCounter(500, 0)
    parts = [wc.push(np.array([10, 20, 30]), None, one)]
    with pytest.raises(DetectionError, match="polarity"):
        wc.push(np.array([40, 600, 700]), None, np.array([1, 1, 5], dtype=np.int8))
    parts += [wc.push(np.array([40, 1200, 1300]), None, one), wc.flush()]
    assert WindowCounts.concatenate(parts).raw.tolist() == [4, 0, 2]
    ref = count_windows(np.array([10, 20, 30, 40, 1200, 1300]), None, np.ones(6, dtype=np.int8),
                        window_us=500, origin_us=0)
    assert ref.raw.tolist() == [4, 0, 2]


# -- issue 15 item 8: memory and time follow the events, never the time they span -----------

def _gappy_stream(seed: int, n: int = 300):
    """Bursts separated by silences of 0 to 40 windows of 100 us (and one of 100 000)."""
    rng = np.random.default_rng(seed)
    gaps = rng.choice([0, 0, 0, 50, 300, 1_000, 4_000], n)
    gaps[n // 2] = 10_000_000
    t = np.cumsum(rng.integers(0, 40, n) + gaps).astype(np.int64) + 1_000
    return t, rng.integers(0, 3, n).astype(np.int8), rng.integers(0, 2, n).astype(np.int8)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), cuts=st.lists(st.integers(0, 300), max_size=8),
       step_div=st.sampled_from([1, 2, 5]), keep=st.sampled_from([1, 2, 3, 7]),
       advance=st.booleans())
def test_compact_listing_matches_the_plain_twin_for_any_chunking(seed, cuts, step_div, keep,
                                                                  advance):
    t, labels, p = _gappy_stream(seed)
    window, step = 100, 100 // step_div
    wc = WindowCounter(window, 1_000, step, empty_run_listed=keep)
    bounds = [0, *sorted(cuts), t.size]
    parts = [wc.push(t[a:b], labels[a:b], p[a:b])
             for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    end = int(t[-1]) + 2_345
    if advance:
        parts.append(wc.advance_to(end))
    parts.append(wc.flush())
    got = WindowCounts.concatenate(parts)
    # the twin only on the windows around events (the 10 s silence has 100 000 windows)
    dense = naive_windows_sparse(t, labels, p, window, step, 1_000,
                                 end if advance else int(t[-1]) + 1)
    assert _rows(got) == naive_listed(dense, keep)
    assert got.first_start_us == 1_000 and got.n_windows == len(dense)
    assert sum(part.n_windows for part in parts) == len(dense)


def naive_windows_sparse(t, labels, p, window, step, origin, flush_until):
    """naive_windows' rows of every window starting before ``flush_until``, brute force over
    the few events each window can hold (a window is empty unless an event lies in it)."""
    rows = []
    k = 0
    ts = t.tolist()
    i0 = 0
    while origin + k * step < flush_until:
        start = origin + k * step
        while i0 < len(ts) and ts[i0] < start:
            i0 += 1
        i1 = i0
        raw = edge = corner = on = 0
        while i1 < len(ts) and ts[i1] < start + window:
            raw += 1
            edge += labels[i1] == 1
            corner += labels[i1] == 2
            on += p[i1] == 1
            i1 += 1
        rows.append((start, raw, int(edge), int(corner), int(on), raw - int(on)))
        k += 1
    return rows


def test_a_clock_jump_costs_no_memory():
    # 10**6 s and 10**12 s between two events: 2e9 and 2e15 windows of 500 us (the dense
    # buffers asked for 74.5 GiB and 71 PiB); listed: the events' windows and 64 empty ones
    for jump_s in (10**6, 10**12):
        t = np.array([0, 100, 600, jump_s * 10**6, jump_s * 10**6 + 1], dtype=np.int64)
        w = count_windows(t, None, np.ones(5, dtype=np.int8), window_us=500, origin_us=0)
        assert w.n_windows == jump_s * 2_000 + 1 and len(w) == 2 + EMPTY_RUN_LISTED + 1
        assert w.raw.tolist()[:2] == [2, 1] and w.raw[-1] == 2 and w.raw.sum() == 5
        assert w.within(0, 10**15).n_windows == min(w.n_windows, 2 * 10**12)
        assert w.count_starts(500) == w.n_windows - 1


def test_views_of_a_compact_listing_stand_for_their_windows():
    t = np.array([0, 10, 5_000, 5_001, 9_990], dtype=np.int64)
    w = count_windows(t, None, np.array([1, 1, 0, 1, 1], np.int8), window_us=10, origin_us=0,
                      empty_run_listed=3)
    assert w.n_windows == 1000 and len(w) == 2 + 3 + 1 + 3 + 1
    d = w.dense()
    for lo, hi in [(0, 10_000), (25, 7_000), (40, 90), (5_000, 5_010), (6_000, 6_005),
                   (-50, 20), (9_995, 20_000)]:
        sub, ref = w.within(lo, hi), d.within(lo, hi)
        assert sub.n_windows == ref.n_windows == len(ref)
        assert _rows(sub.dense()) == _rows(ref)
        assert w.count_starts(lo, hi) == d.count_starts(lo, hi) == int(
            np.count_nonzero((d.start_us >= lo) & (d.start_us < hi)))
    for k in range(len(w) + 1):  # slices split the span exactly
        a, b = w.select(slice(0, k)), w.select(slice(k, None))
        assert a.n_windows + b.n_windows == 1000
        assert _rows(WindowCounts.concatenate([a, b]).dense()) == _rows(d)
    for name in ("raw", "on", "off"):
        for q in (0, 1, 50, 90, 99, 99.9, 100):
            assert w.percentile(name, q) == float(np.percentile(getattr(d, name), q))


@pytest.mark.parametrize("origin,t,match", [
    (0, [2**63 - 1], "too late"),
    (0, [9223372036854775500], "too late"),   # its window [...5500, ...6000): > ...5807
    (0, [0, 9223372036854775499], None),      # window [...5000, ...5500)
    (2**63 - 501, [2**63 - 501, 2**63 - 2], None),  # window [2**63 - 501, 2**63 - 1)
    (-2**62, [-2**62, 0, 2**62], r"more than 9223372036854775807 us"),
])
def test_times_whose_window_does_not_fit_int64_are_refused(origin, t, match):
    wc = WindowCounter(500, origin)
    t = np.array(t, dtype=np.int64)
    if match is None:
        out = WindowCounts.concatenate([wc.push(t, None, np.ones(t.size, np.int8)),
                                        wc.flush()])
        assert out.raw.sum() == t.size and 0 < out.end_us[-1] <= 2**63 - 1
        return
    with pytest.raises(DetectionError, match=match):
        wc.push(t, None, np.ones(t.size, np.int8))
    assert wc.origin_us == origin and len(wc.flush()) == 0  # nothing was counted


def test_times_beyond_int64_are_refused():
    with pytest.raises(DetectionError, match="too late"):
        WindowCounter(500, 0).advance_to(2**63 - 1)
    with pytest.raises(DetectionError, match="outside int64"):
        WindowCounter(500, 0).advance_to(2**63)
    with pytest.raises(DetectionError, match="outside int64"):
        WindowCounter(500, -2**63)
    with pytest.raises(ConfigError, match="longest window"):
        WindowCounter(2**41)


def test_events_in_a_window_reported_already_are_refused():
    # (they were counted at a negative column: into the last bin of the buffer)
    for step, first_open in ((500, 2_000), (250, 1_750)):
        wc = WindowCounter(500, 0, step)
        reported = wc.advance_to(2_000)
        assert reported.next_start_us == wc.next_start_us == first_open
        ok = 2_000  # the first time in no reported window
        with pytest.raises(DetectionError, match="window already reported"):
            wc.push(np.array([ok - 1]), None, np.ones(1, np.int8))
        out = wc.push(np.array([ok, 2_600]), None, np.ones(2, np.int8))
        assert out.start_us[0] == wc.next_start_us - len(out) * step and out.raw[0] == 1
