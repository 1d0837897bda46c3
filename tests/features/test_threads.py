"""e-Harris on two threads: the same labels and scores as one thread, whatever happens to the
worker (parking, resets, copies, a fork, a bad chunk, a chunk larger than its buffer).

Nothing here assumes how the threads are scheduled (the machine may be loaded): a test that
must see the worker in some state (spinning, parked, done with a chunk, ended) waits for that
state explicitly, up to ``WAIT_S``, then asserts the results.
"""

from __future__ import annotations

import copy
import gc
import multiprocessing
import pickle
import threading
import time
import types

import numpy as np
import pytest
from numba import njit

from evslip.core import SensorGeometry
from evslip.errors import ConfigError, EventFormatError
from evslip.features import HARRIS_PRESETS, HarrisDetector, make_detector
from evslip.features import threads as threads_mod
from evslip.features._kernels import (
    CTRL_AWAKE,
    CTRL_CLAIM,
    CTRL_DONE,
    CTRL_ENTERED,
    CTRL_POSTED,
    CTRL_SHARE,
    CTRL_SIZE,
    CTRL_SPLIT,
    SHARE_MAX,
    SHARE_MIN,
)
from evslip.features._sync import atomic_cas, atomic_load, atomic_store, cpu_relax
from evslip.features.threads import SOLO_EVENTS

from .helpers import load_sequence, random_stream

GEOMETRY = SensorGeometry(40, 30)
#: How long a test waits for a state of the worker thread (it may first have to load or compile
#: its kernel, and on a loaded machine wait for a core) before it fails.
WAIT_S = 120.0


def wait_for(condition, what: str, timeout_s: float = WAIT_S) -> None:
    """Poll ``condition()`` until it holds; fail after ``timeout_s`` with ``what``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} (waited {timeout_s:g} s)"
        time.sleep(0.0002)


def chunks_of(events, rng, max_size=300):
    out, i = [], 0
    while i < len(events):
        n = int(rng.integers(0, max_size + 1))
        out.append(events[i:i + n])
        i += n
    return out


def run_chunks(det, chunks):
    parts = [det.process(c) for c in chunks]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def assert_identical(a, b):
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])  # bit for bit (NaN where no score)


def spinning(det):
    """``det`` with its worker thread started and spinning (its kernel may first compile):
    chunks of 32+ events are then shared, not labelled by the caller alone."""
    det.start()
    deadline = time.monotonic() + WAIT_S
    while det._worker.ctrl[CTRL_AWAKE] != 1:
        assert time.monotonic() < deadline, "the worker did not start"
        det._worker._wake[0].set()  # (it may have spun and parked since)
        time.sleep(0.0002)
    return det


def shared_run(make, chunks, one):
    """Label ``chunks`` with a fresh detector ``make()``, its worker spinning before each chunk,
    and check the labels and scores against ``one``; again, with a fresh detector, until the
    worker has labelled the tail of at least one chunk (a worker without a core does not: the
    caller takes its chunks back), so that the shared path is the one tested. Returns the
    detector."""
    deadline = time.monotonic() + WAIT_S
    while True:
        det = make()
        parts = []
        for c in chunks:
            parts.append(spinning(det).process(c))
        assert_identical((np.concatenate([p[0] for p in parts]),
                          np.concatenate([p[1] for p in parts])), one)
        if det._worker.ctrl[CTRL_DONE] >= 1:  # (the number of the last chunk it labelled)
            return det
        det.close()
        assert time.monotonic() < deadline, "the worker never labelled a chunk"


@pytest.fixture
def stream():
    return random_stream(np.random.default_rng(7), 20_000, 40, 30)


@pytest.mark.parametrize("preset", ["paper", "rpg"])
def test_two_threads_label_as_one(stream, preset):
    one = HarrisDetector(HARRIS_PRESETS[preset], GEOMETRY).process(stream)
    assert (~np.isnan(one[1])).sum() > 5000 and (one[0] == 2).any()
    assert (one[0] == 1).any() == (preset == "paper")  # rpg has no edge class
    # the same labels and scores, with chunks shared with the worker (it labelled some)
    det = shared_run(lambda: HarrisDetector(HARRIS_PRESETS[preset], GEOMETRY, threads=2),
                     chunks_of(stream, np.random.default_rng(1)), one)
    # both copies took every event; the split moved, within its bounds
    np.testing.assert_array_equal(det.state["arrival"], det.state["arrival_1"])
    np.testing.assert_array_equal(det.state["counter"], det.state["counter_1"])
    assert det._worker.ctrl[CTRL_POSTED] >= det._worker.ctrl[CTRL_DONE] >= 1
    assert SHARE_MIN <= det._worker.ctrl[CTRL_SHARE] <= SHARE_MAX
    det.close()


def test_real_sequence_in_window_chunks(shared_data):
    events = load_sequence(shared_data, "shapes_rotation", 60_000)
    one = HarrisDetector().process(events)
    det = spinning(HarrisDetector(threads=2))
    edges = np.searchsorted(events["t"], np.arange(events["t"][0], events["t"][-1] + 500, 500))
    two = run_chunks(det, [events[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True)] + [events[:0]])
    assert_identical(two, one)
    det.close()


def test_parked_worker_is_woken(stream):
    one = HarrisDetector(geometry=GEOMETRY).process(stream)
    det = HarrisDetector(geometry=GEOMETRY, threads=2, spin_us=1.0)
    chunks = chunks_of(stream, np.random.default_rng(2), 2000)
    parts, parked, entries = [], 0, 0
    for c in chunks:
        w = det._worker
        if entries:
            # the chunk before woke it (or started it): wait until it has entered its loop
            # once more and parked again (it spins ~1 us), then this chunk finds it parked
            wait_for(lambda w=w, k=entries: w.ctrl[CTRL_ENTERED] == k and w.ctrl[CTRL_AWAKE] == 0,
                     f"the worker was not woken for chunk {len(parts)}, or did not park")
            parked += 1
        parts.append(det.process(c))
        entries += len(c) >= SOLO_EVENTS  # (a smaller chunk wakes nothing)
    w = det._worker
    wait_for(lambda: w.ctrl[CTRL_ENTERED] == entries and w.ctrl[CTRL_AWAKE] == 0,
             "the worker was not woken after the last chunk, or did not park")
    first = next(i for i, c in enumerate(chunks) if len(c) >= SOLO_EVENTS)  # (starts it)
    assert parked >= 5 and parked == len(chunks) - first - 1  # every chunk after that one
    assert w.ctrl[CTRL_POSTED] == 0  # every chunk found it parked: labelled alone
    assert_identical((np.concatenate([p[0] for p in parts]),
                      np.concatenate([p[1] for p in parts])), one)
    np.testing.assert_array_equal(det.state["arrival"], det.state["arrival_1"])
    det.close()


def test_small_chunks_and_a_parked_worker_go_alone(stream):
    det = HarrisDetector(geometry=GEOMETRY, threads=2, spin_us=1.0)
    det.process(stream[:31])  # too small to share: the worker is not even started
    assert det._worker is not None and not det._worker.running
    det.process(stream[31:2000])  # the worker is not spinning: alone, and the worker started
    assert det._worker.running
    np.testing.assert_array_equal(det.state["arrival"], det.state["arrival_1"])
    det.close()


def test_a_chunk_the_worker_does_not_claim_is_taken_back(stream):
    one = HarrisDetector(geometry=GEOMETRY).process(stream)
    det = HarrisDetector(geometry=GEOMETRY, threads=2)
    parts = [det.process(stream[:5])]  # too small to share: the worker is not started
    worker = det._worker
    assert not worker.running
    worker.ctrl[CTRL_AWAKE] = 1  # looks like a spinning worker that never gets a core
    for a in range(5, 8000, 1000):
        parts.append(det.process(stream[a:a + 1000]))
    assert worker.ctrl[CTRL_POSTED] == 8 and worker.ctrl[CTRL_DONE] == 0  # posted, taken back
    assert worker.ctrl[CTRL_CLAIM] == 0 and not worker.running
    np.testing.assert_array_equal(det.state["arrival"], det.state["arrival_1"])
    spinning(det)  # now a real worker (whether it claims the next chunks depends on its core)
    parts += [det.process(stream[a:a + 1000]) for a in range(8005, len(stream), 1000)]
    assert_identical((np.concatenate([p[0] for p in parts]),
                      np.concatenate([p[1] for p in parts])), one)
    det.close()


@njit
def _post(ctrl, buf, events, split):
    # what harris_two does before it labels the head, without ever taking the chunk back
    for i in range(events.shape[0]):
        buf[i] = events[i]
    posted = ctrl[CTRL_POSTED] + 1
    ctrl[CTRL_SIZE] = events.shape[0]
    ctrl[CTRL_SPLIT] = split
    ctrl[CTRL_CLAIM] = posted
    atomic_store(ctrl, CTRL_POSTED, posted)
    return posted


@njit
def _take_back(ctrl, posted):
    # what harris_two does with a chunk the worker has not claimed
    return atomic_cas(ctrl, CTRL_CLAIM, posted, 0)


def test_the_worker_claims_and_labels_a_posted_chunk(stream):
    ref = HarrisDetector(geometry=GEOMETRY)
    ref.process(stream[:5])
    chunk = stream[5:3005]
    labels, scores = ref.process(chunk)
    det = HarrisDetector(geometry=GEOMETRY, threads=2)
    det.process(stream[:5])  # (alone: too small)
    w = det._worker
    _post(np.zeros(8, dtype=np.int64), w.buf.copy(), chunk[:1], 0)  # (compiled first)
    _take_back(np.zeros(8, dtype=np.int64), 1)
    deadline = time.monotonic() + WAIT_S
    while True:
        spinning(det)
        posted = _post(w.ctrl, w.buf, chunk, 1000)
        # whenever it gets a core the worker claims it, unless it parked first (its spin may
        # end before it sees the chunk; a woken worker skips what was posted before): then the
        # chunk is taken back untouched, as the caller does, and posted again
        wait_for(lambda k=posted: w.ctrl[CTRL_CLAIM] != k or w.ctrl[CTRL_AWAKE] != 1,
                 "the spinning worker did not claim the chunk")
        if w.ctrl[CTRL_CLAIM] == -posted or not _take_back(w.ctrl, posted):
            break  # claimed
        assert time.monotonic() < deadline, "the worker never claimed a posted chunk"
    wait_for(lambda: w.ctrl[CTRL_DONE] == posted, "the worker did not label its chunk")
    assert w.ctrl[CTRL_CLAIM] == -posted
    np.testing.assert_array_equal(w.out_labels[1000:3000], labels[1000:])
    np.testing.assert_array_equal(w.out_scores[1000:3000], scores[1000:])
    for k in ("arrival", "counter"):  # its copy took the whole chunk, once
        np.testing.assert_array_equal(det.state[f"{k}_1"], ref.state[k])
    det.close()


def test_chunk_larger_than_the_buffer(stream, monkeypatch):
    monkeypatch.setattr(threads_mod, "CAPACITY", 777)
    one = HarrisDetector(geometry=GEOMETRY).process(stream)
    det = spinning(HarrisDetector(geometry=GEOMETRY, threads=2))
    assert_identical(run_chunks(det, [stream[:5000], stream[5000:]]), one)
    assert det._worker.buf.shape[0] == 777
    det.close()


def test_bad_chunk_changes_nothing(stream, monkeypatch):
    det = spinning(HarrisDetector(geometry=GEOMETRY, threads=2))
    det.process(stream[:3000])
    before = {k: v.copy() for k, v in det.state.items()}
    bad = stream[3000:4000].copy()
    bad["x"][500] = 40  # outside the sensor
    with pytest.raises(EventFormatError, match="event 500"):
        det.process(bad)
    monkeypatch.setattr(threads_mod, "CAPACITY", 300)  # a new worker: pieces of 300
    det.reset()
    spinning(det).process(stream[:3000])
    with pytest.raises(EventFormatError, match="event 500"):
        det.process(bad)  # the bad event is in the second piece: no piece was labelled
    for k, v in det.state.items():
        if not k.startswith("guess"):
            np.testing.assert_array_equal(v, before[k])
    rest = det.process(stream[3000:])
    assert_identical(rest, tuple(a[3000:] for a in HarrisDetector(geometry=GEOMETRY)
                                 .process(stream)))
    det.close()


def test_reset_copy_pickle(stream):
    one = HarrisDetector(geometry=GEOMETRY).process(stream)
    det = HarrisDetector(geometry=GEOMETRY, threads=2)
    det.process(stream[:100])
    det.reset()
    first = det.process(stream[:8000])
    clone = copy.deepcopy(det)
    revived = pickle.loads(pickle.dumps(det))
    assert clone._worker is None and clone.threads == 2 and "threads=2" in repr(clone)
    for d in (det, clone, revived):
        rest = spinning(d).process(stream[8000:])
        assert_identical((np.concatenate([first[0], rest[0]]),
                          np.concatenate([first[1], rest[1]])), one)
    assert clone._worker is not det._worker
    for d in (det, clone, revived):
        d.close()


def test_close_and_garbage_collection_stop_the_thread(stream):
    det = HarrisDetector(geometry=GEOMETRY, threads=2)
    det.start()
    worker = det._worker
    thread = worker._thread[0]
    assert thread.is_alive() and worker.running
    det.close()  # (it waits up to 1 s; the thread may need longer to get a core and end)
    thread.join(WAIT_S)
    assert not thread.is_alive() and det._worker is None and worker.ctrl[CTRL_AWAKE] == 0
    det.process(stream[:100])  # a later chunk starts a new worker
    thread = det._worker._thread[0]
    assert thread.is_alive()
    del det, worker
    gc.collect()
    thread.join(WAIT_S)
    assert not thread.is_alive()


def _label_in_child(det, events, queue):
    assert not det._worker.running  # the parent's thread is not in the child
    queue.put(run_chunks(spinning(det), [events[:5000], events[5000:]]))


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="no fork")
def test_forked_child_gets_its_own_worker(stream):
    one = HarrisDetector(geometry=GEOMETRY).process(stream)
    det = spinning(HarrisDetector(geometry=GEOMETRY, threads=2))
    det.process(stream[:10_000])
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_label_in_child, args=(det, stream[10_000:], queue))
    child.start()
    labels, scores = queue.get(timeout=WAIT_S)
    child.join(WAIT_S)
    assert child.exitcode == 0
    assert_identical((labels, scores), tuple(a[10_000:] for a in one))
    assert_identical(det.process(stream[10_000:]), tuple(a[10_000:] for a in one))
    det.close()


def test_start_returns_once_the_worker_runs_even_with_a_tiny_spin(monkeypatch):
    # the worker parks ~1 us after it enters: start() must wait for its entry, not for AWAKE
    # (which it would hardly ever see, so it would wait its whole 120 s). Seen without a clock:
    # start() polls (sleeps) while the worker has not entered, and stops polling once it has
    # (one more poll may race with the entry)
    det = HarrisDetector(threads=2, spin_us=1.0)
    polls_after_entry = []

    def sleep(seconds):
        if det._worker.ctrl[CTRL_ENTERED] >= 1:
            polls_after_entry.append(seconds)
            assert len(polls_after_entry) <= 1, "start() polls on after the worker entered"
        time.sleep(seconds)

    monkeypatch.setattr(threads_mod, "time", types.SimpleNamespace(
        sleep=sleep, monotonic=time.monotonic, perf_counter_ns=time.perf_counter_ns))
    det.start()
    assert det._worker.ctrl[CTRL_ENTERED] >= 1  # it returned because the worker entered
    det.close()


def test_closed_from_another_thread_mid_stream(stream):
    # e.g. atexit closing the worker while a daemon thread still feeds the detector: the chunks
    # go on alone, labelled as by one thread
    one = HarrisDetector(geometry=GEOMETRY).process(stream)
    det = HarrisDetector(geometry=GEOMETRY, threads=2, spin_us=1.0)
    det.start()
    parts = [det.process(stream[:2000])]
    worker = det._worker
    thread = worker._thread[0]
    closer = threading.Thread(target=worker.close)
    closer.start()
    for a in range(2000, 10_000, 2000):  # while it closes (wherever the close falls)
        parts.append(det.process(stream[a:a + 2000]))
    closer.join(WAIT_S)
    thread.join(WAIT_S)  # (close waits up to 1 s for it)
    assert not closer.is_alive() and not thread.is_alive()
    assert not worker.running and worker.ctrl[CTRL_AWAKE] == 0
    posted = worker.ctrl[CTRL_POSTED]
    for a in range(10_000, len(stream), 2000):  # closed: alone, and no new thread
        parts.append(det.process(stream[a:a + 2000]))
    assert det._worker is worker and not worker.running and worker._thread[0] is thread
    assert worker.ctrl[CTRL_POSTED] == posted
    assert_identical((np.concatenate([p[0] for p in parts]),
                      np.concatenate([p[1] for p in parts])), one)
    np.testing.assert_array_equal(det.state["arrival"], det.state["arrival_1"])


def test_a_chunk_the_worker_finished_just_before_it_ended_is_not_lost(monkeypatch):
    # the caller's spins ran out while the worker (without a core) still labelled its share;
    # it then finished, saw a close and ended before the caller looked at the thread: the
    # chunk is done, its labels are taken, nothing is lost (an interleaving, played here)
    det = HarrisDetector(geometry=GEOMETRY, threads=2)
    det.process(random_stream(np.random.default_rng(3), 5, 40, 30))  # (the worker, no thread)
    w = det._worker
    assert not w.running
    n, split = 100, 40
    w.ctrl[CTRL_POSTED], w.ctrl[CTRL_DONE], w.ctrl[CTRL_SPLIT], w.ctrl[CTRL_SIZE] = 3, 2, split, n
    w.out_labels[split:n], w.out_scores[split:n] = 2, 1.5
    spin = threads_mod.harris_wait

    def spins_run_out_just_before_done(ctrl, labels, scores, out_labels, out_scores, spins):
        if spins:
            ctrl[CTRL_DONE] = ctrl[CTRL_POSTED]  # (the worker's store, just too late)
            return False
        return spin(ctrl, labels, scores, out_labels, out_scores, spins)

    monkeypatch.setattr(threads_mod, "harris_wait", spins_run_out_just_before_done)
    labels, scores = np.zeros(n, dtype=np.int8), np.full(n, np.nan)
    w._wait_late(labels, scores)
    assert (labels[split:] == 2).all() and (scores[split:] == 1.5).all()
    assert (labels[:split] == 0).all() and np.isnan(scores[:split]).all()
    monkeypatch.setattr(threads_mod, "harris_wait", spin)
    w.ctrl[CTRL_POSTED] = 4  # a chunk it never finished: that is an error
    with pytest.raises(RuntimeError, match="ended in the middle of a chunk"):
        w._wait_late(labels, scores)
    det.close()


def test_reset_stops_the_old_worker(stream):
    det = spinning(HarrisDetector(geometry=GEOMETRY, threads=2))
    thread = det._worker._thread[0]
    det.reset()
    thread.join(WAIT_S)  # (reset waits up to 1 s for it)
    assert not thread.is_alive() and det._worker is None


@pytest.mark.parametrize("bad", [0, 3, True, 2.0, "2"])
def test_threads_must_be_one_or_two(bad):
    with pytest.raises(ConfigError, match="threads must be 1 or 2"):
        HarrisDetector(threads=bad)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), 2e6, True])
def test_spin_us_checked(bad):
    with pytest.raises(ConfigError, match="spin_us"):
        HarrisDetector(threads=2, spin_us=bad)


def test_make_detector_threads():
    assert make_detector("harris", threads=2).threads == 2
    assert make_detector("harris").threads == 1
    with pytest.raises(ConfigError, match="only the harris detector"):
        make_detector("arcstar", threads=2)


def test_one_event_chunks_and_the_spare(stream):
    one = HarrisDetector(geometry=GEOMETRY).process(stream[:3000])
    det = HarrisDetector(geometry=GEOMETRY, threads=2)
    assert_identical(run_chunks(det, [stream[i:i + 1] for i in range(3000)]), one)
    spare = det.spare()
    assert spare.threads == 2 and spare.spin_us == det.spin_us and spare._worker is None
    det.close()


# -- the atomics under the hand-shake --------------------------------------------------------
@njit(nogil=True)
def _ping_pong(ctrl, me, rounds):
    # two threads take turns: each waits for its turn in ctrl[0], bumps ctrl[1], passes on
    for _ in range(rounds):
        while atomic_load(ctrl, 0) != me:
            cpu_relax()
        ctrl[1] += 1  # a plain store, published by the atomic store after it
        atomic_store(ctrl, 0, 1 - me)
    return 0


def test_atomics_hand_over_between_threads():
    ctrl = np.zeros(2, dtype=np.int64)
    _ping_pong(ctrl, 0, 0)  # compile
    other = threading.Thread(target=_ping_pong, args=(ctrl, 1, 20_000))
    other.start()
    _ping_pong(ctrl, 0, 20_000)
    other.join(WAIT_S)  # (its last turn)
    assert not other.is_alive()
    assert ctrl[1] == 40_000 and ctrl[0] == 0


@pytest.mark.parametrize("threads", [1, 2])
def test_label_is_process_without_the_checks(stream, threads):
    one = HarrisDetector(geometry=GEOMETRY).process(stream)[0]
    det = HarrisDetector(geometry=GEOMETRY, threads=threads)
    got = []
    for c in chunks_of(stream, np.random.default_rng(4), 3000):  # grows the reused buffer
        got.append(det.label(c).copy())
    np.testing.assert_array_equal(np.concatenate(got), one)
    bad = stream[:10].copy()
    with pytest.raises(EventFormatError, match="event 0"):
        det.label(bad)  # older than the stream's last event
    det.close()


@pytest.mark.parametrize("name", ["fast", "arcstar"])
def test_label_of_the_circle_detectors(stream, name):
    # their kernels write corners only: the reused labels must be cleared between chunks
    one = make_detector(name, geometry=GEOMETRY).process(stream)[0]
    assert (one == 2).sum() > 20
    det = make_detector(name, geometry=GEOMETRY)
    got = [det.label(c).copy() for c in chunks_of(stream, np.random.default_rng(5), 500)]
    np.testing.assert_array_equal(np.concatenate(got), one)
