"""The fused kernel (count + detect + episodes in one call) against its plain twin and against
the chain WindowCounter -> SlipDetector -> EpisodeTracker, for any chunking."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detection.naive_fused import NaiveFused, Refused
from evslip.detection import _kernels as K
from evslip.detection.calibration import Thresholds
from evslip.detection.detectors import SlipDetector
from evslip.detection.episodes import EpisodeTracker
from evslip.detection.fused import COUNT, JUDGE, SAMPLE, FusedWindowDetector
from evslip.detection.windows import WindowCounter
from evslip.errors import ConfigError, DetectionError

ACTIONS = {"count": COUNT, "sample": SAMPLE, "judge": JUDGE}


def _stream(seed, n=3000, span_us=40_000):  # 1999 events
    rng = np.random.default_rng(seed)
    # noise, plus bursts dense enough to slip
    t = np.concatenate([rng.integers(0, span_us, n // 3)] +
                       [rng.integers(s, s + 1500, n // 9) for s in (5000, 17_000, 30_000)])
    t = np.sort(t).astype(np.int64) + 700
    return t, rng.integers(0, 3, t.size).astype(np.int8), rng.integers(0, 2, t.size).astype(np.int8)


def _rows(fd, a, b):
    o = fd.out
    return [{"start": int(o[K.O_START, c]), "raw": int(o[K.O_RAW, c]),
             "edge": int(o[K.O_EDGE, c]), "corner": int(o[K.O_CORNER, c]),
             "on": int(o[K.O_ON, c]), "off": int(o[K.O_OFF, c]),
             "slip": bool(o[K.O_SLIP, c]), "onset": bool(o[K.O_ONSET, c])} for c in range(a, b)]


def _episodes(eps):
    return [(e.start_us, e.end_us, e.incipient_raw, e.incipient_edge, e.incipient_corner,
             e.peak_raw, e.peak_edge, e.peak_corner, e.total_raw, e.total_edge, e.total_corner,
             e.n_windows) for e in eps]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 3), approach=st.sampled_from(["baseline", "feature", "edge", "corner"]),
       cuts=st.lists(st.integers(1, 1998), max_size=15, unique=True),
       plan=st.lists(st.tuples(st.sampled_from(list(ACTIONS)), st.integers(0, 8_000),
                               st.booleans()), min_size=1, max_size=16),
       labelled=st.booleans(), window_us=st.sampled_from([500, 333]))
def test_kernel_matches_plain_twin(seed, approach, cuts, plan, labelled, window_us):
    t, labels, p = _stream(seed)
    labels = labels if labelled else None
    th = Thresholds(12, 3, 2, sbias=0.1)
    fd = FusedWindowDetector(approach, window_us=window_us)
    fd.set_thresholds(th)
    naive = NaiveFused(approach, window_us, on=tuple(th.on_array()), off=tuple(th.off_array()))
    bounds = [0, *sorted(cuts), t.size]
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        action, bound_off, advance = plan[k % len(plan)]
        bound = int(t[a]) + bound_off
        # a quiet sensor declared up to the next event (or past the end)
        nxt = int(t[b]) if b < t.size else int(t[-1]) + 2 * window_us
        horizon = nxt if advance else None
        lab = None if labels is None else labels[a:b]
        c0, c1, stopped = fd.push(t[a:b], lab, p[a:b], horizon_us=horizon, bound_us=bound,
                                  action=ACTIONS[action], tag=k)
        expect, expect_stopped = naive.push(t[a:b], lab, p[a:b], horizon, bound, action)
        assert _rows(fd, c0, c1) == expect
        assert stopped == expect_stopped
        assert (fd.out[K.O_TAG, c0:c1] == k).all()
        assert _episodes(fd.ended()) == naive.ended
        if stopped:  # what a caller does at a stage change: go on with another action
            c0, c1, stopped = fd.close(action=COUNT)
            expect, _ = naive.push([], None, [], None)
            assert _rows(fd, c0, c1) == expect and not stopped
            assert _episodes(fd.ended()) == naive.ended
        assert fd.n_sampled == naive.n_sampled
        assert fd.sampler()._max.tolist() == naive.maxima
        assert fd.slip == naive.slip


@pytest.mark.parametrize("approach", ["baseline", "feature"])
@pytest.mark.parametrize("chunk", [1, 7, 200, 5000])
def test_same_as_the_chain_of_streaming_objects(approach, chunk):
    t, labels, p = _stream(5, n=6000)
    th = Thresholds(40, 15, 15, sbias=0.1)  # noise ~25 events per window, bursts ~220
    counter, det, tracker = WindowCounter(500), SlipDetector(approach, th), EpisodeTracker()
    counts = counter.push(t, labels, p)
    dec = det.update(counts)
    expect_eps = tracker.update(dec)
    fd = FusedWindowDetector(approach, window_us=500)
    fd.set_thresholds(th)
    got_rows, got_eps = [], []
    for a in range(0, t.size, chunk):
        c0, c1, _ = fd.push(t[a:a + chunk], labels[a:a + chunk], p[a:a + chunk], action=JUDGE)
        got_rows.append((fd.counts(c0, c1), fd.decisions(c0, c1)))
        got_eps += fd.ended()
    for name in ("start_us", "raw", "edge", "corner", "on", "off"):
        assert np.concatenate([getattr(c, name) for c, _ in got_rows]).tolist() == \
            getattr(counts, name).tolist()
    for name in ("slip", "s_raw", "s_edge", "s_corner"):
        assert np.concatenate([getattr(d, name) for _, d in got_rows]).tolist() == \
            getattr(dec, name).tolist()
    assert len(expect_eps) >= 2  # the test can fail: there are episodes
    assert got_eps == expect_eps
    assert fd.open_episode == tracker.open
    assert fd.flush_episode() == tracker.flush() and fd.open_episode is None


def test_sampling_gives_calibrate_thresholds():
    t, labels, p = _stream(1)
    counts = WindowCounter(500, 0).push(t, labels, p)
    fd = FusedWindowDetector("feature", window_us=500, origin_us=0)
    bound = 20_000
    fd.push(t, labels, p, bound_us=bound, action=SAMPLE)
    inside = counts.within(0, bound)
    th = fd.sampled_thresholds(sbias=0.2)
    assert (th.raw, th.edge, th.corner) == (inside.raw.max(), inside.edge.max(),
                                            inside.corner.max())
    assert fd.n_sampled == len(inside) == 40 and th.sbias == 0.2


def test_blocks_are_replaced_not_overwritten():
    fd = FusedWindowDetector("baseline", window_us=10, origin_us=0, block=8)
    first = fd.push(np.array([1, 2, 3, 55]), None, np.ones(4, dtype=np.int8))
    block = fd.out
    view = block[K.O_RAW, first[0]:first[1]]
    assert view.tolist() == [3, 0, 0, 0, 0]
    a, b, _ = fd.push(np.array([60, 200]), None, np.ones(2, dtype=np.int8))
    assert fd.out is not block and (a, b) == (0, 15)
    assert view.tolist() == [3, 0, 0, 0, 0]
    assert fd.out[K.O_RAW, a:b].tolist() == [1, 1] + [0] * 13


def test_bad_input_raises_and_changes_nothing():
    fd = FusedWindowDetector("baseline", window_us=10, origin_us=100)
    with pytest.raises(DetectionError, match="before the window origin"):
        fd.push(np.array([99, 120]), None, np.ones(2, dtype=np.int8))
    fd.push(np.array([100, 125]), None, np.ones(2, dtype=np.int8))
    state = fd.state.copy()
    with pytest.raises(DetectionError, match="not sorted|before the previous"):
        fd.push(np.array([126, 125]), None, np.ones(2, dtype=np.int8))
    with pytest.raises(DetectionError, match="backwards across chunks"):
        fd.push(np.array([124]), None, np.ones(1, dtype=np.int8))
    with pytest.raises(DetectionError, match="polarity 3"):
        fd.push(np.array([126, 127]), None, np.array([1, 3], dtype=np.int8))
    with pytest.raises(DetectionError, match="label 5"):
        fd.push(np.array([126]), np.array([5]), np.ones(1, dtype=np.int8))
    assert (fd.state == state).all()
    fd.close(horizon_us=150)
    with pytest.raises(DetectionError, match="already closed"):
        fd.push(np.array([139]), None, np.ones(1, dtype=np.int8))
    with pytest.raises(ConfigError):
        FusedWindowDetector("nope")


@pytest.mark.parametrize("approach", ["baseline", "feature"])
@pytest.mark.parametrize("jump_windows", [63, 64, 65, 200, 5000])
def test_a_quiet_stretch_longer_than_the_bins_closes_empty_windows(approach, jump_windows):
    # A horizon far past the newest event (a stalled sensor: advance_to) closes more windows
    # than the bins hold; those windows saw no event. (They read past the bins once: the next
    # row's counts, then memory past the array, and gave a spurious slip with garbage counts.)
    t, labels, p = _stream(2)
    th = Thresholds(12, 3, 2, sbias=0.1)
    fd = FusedWindowDetector(approach, window_us=500)
    fd.set_thresholds(th)
    naive = NaiveFused(approach, 500, on=tuple(th.on_array()), off=tuple(th.off_array()))
    half = t.size // 2
    for a, b, horizon in ((0, half, None), (half, t.size, int(t[-1]) + jump_windows * 500),
                          (t.size, t.size, int(t[-1]) + (jump_windows + 70) * 500)):
        c0, c1, _ = fd.push(t[a:b], labels[a:b], p[a:b], horizon_us=horizon, action=JUDGE)
        expect, _ = naive.push(t[a:b], labels[a:b], p[a:b], horizon, 2**62, "judge")
        assert _rows(fd, c0, c1) == expect
        assert _episodes(fd.ended()) == naive.ended
    quiet = fd.out[:, fd.col - jump_windows:fd.col]
    assert quiet[K.O_RAW].max() == 0 and not quiet[K.O_SLIP][5:].any()


# -- issue 15 item 8: a silence is closed window by window, so its length is bounded ----------

@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 50), approach=st.sampled_from(["baseline", "feature"]),
       cuts=st.lists(st.integers(1, 299), max_size=10, unique=True),
       max_gap=st.sampled_from([1, 3, 8, 40]),
       horizons=st.lists(st.integers(-200, 6_000), min_size=1, max_size=8))
def test_gap_refusals_match_the_plain_twin(seed, approach, cuts, max_gap, horizons):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.choice([0, 3, 40, 400, 1_500, 4_000], 300)).astype(np.int64) + 700
    labels = rng.integers(0, 3, t.size).astype(np.int8)
    p = rng.integers(0, 2, t.size).astype(np.int8)
    th = Thresholds(2, 1, 0, sbias=0.1)
    fd = FusedWindowDetector(approach, window_us=100, max_gap_windows=max_gap)
    fd.set_thresholds(th)
    naive = NaiveFused(approach, 100, on=tuple(th.on_array()), off=tuple(th.off_array()),
                       max_gap_windows=max_gap)
    bounds = [0, *sorted(cuts), t.size]
    n_refused = 0
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        horizon = int(t[b - 1]) + horizons[k % len(horizons)]
        if b < t.size:  # a quiet sensor: up to the next event at most
            horizon = min(horizon, int(t[b]))
        try:
            naive.check(t[a:b], horizon)
        except Refused as exc:
            before = fd.state.copy()
            with pytest.raises(DetectionError, match="max_gap_windows" if exc.kind == "gap"
                               else "int64"):
                fd.push(t[a:b], labels[a:b], p[a:b], horizon_us=horizon, action=JUDGE)
            assert (fd.state == before).all()  # refused: nothing changed
            n_refused += 1
            horizon = None
            try:  # the same events without the horizon may be fine
                naive.check(t[a:b], None)
            except Refused:
                continue
        c0, c1, _ = fd.push(t[a:b], labels[a:b], p[a:b], horizon_us=horizon, action=JUDGE)
        expect, _ = naive.push(t[a:b], labels[a:b], p[a:b], horizon, 2**62, "judge")
        assert _rows(fd, c0, c1) == expect
        assert _episodes(fd.ended()) == naive.ended


def test_a_clock_jump_is_refused_naming_the_limit():
    fd = FusedWindowDetector("baseline", window_us=500)
    fd.push(np.array([0, 100, 700]), None, np.ones(3, dtype=np.int8))
    state = fd.state.copy()
    # 10**6 s later: 2e9 windows to close at once (192 GB of output); refused, nothing made
    with pytest.raises(DetectionError, match=r"1e\+06 s\).*max_gap_windows=2097152 windows of "
                                             r"500 us \(1048.58 s\)"):
        fd.push(np.array([10**12]), None, np.ones(1, dtype=np.int8))
    with pytest.raises(DetectionError, match="the horizon at t=1000000000000"):
        fd.close(horizon_us=10**12)
    assert (fd.state == state).all() and fd.out.shape[1] == 4096
    # at the limit it is fine
    a, b, _ = fd.push(np.array([700 + 2**21 * 500]), None, np.ones(1, dtype=np.int8))
    assert b - a == 2**21
    with pytest.raises(DetectionError, match="too late"):
        FusedWindowDetector("baseline", window_us=500).push(np.array([2**63 - 10]), None,
                                                            np.ones(1, np.int8))
    with pytest.raises(DetectionError, match="outside int64"):
        fd.close(horizon_us=2**63)
    with pytest.raises(DetectionError, match="too late"):
        FusedWindowDetector("baseline", window_us=500, origin_us=2**63 - 100)
    assert fd.close(bound_us=2**64)[2] is False  # a bound past int64 time is never reached
