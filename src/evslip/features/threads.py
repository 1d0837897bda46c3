"""e-Harris on two threads: the caller labels the head of each chunk, a worker thread the tail.

Each thread keeps its own copy of the e-Harris state and reads every event of the chunk: the
SAE update of an event costs a few nanoseconds, its label ~0.3 us (the age search and the Harris
score), so both copies take every update while the labels are shared out (``_harris_events``
labels only ``lo <= i < hi``). The labels and scores are those of one thread, bit for bit,
however the stream is chunked and wherever a chunk is split (the cells' search starts differ
between the copies, and they only ever change the speed). The split moves a little with every
chunk towards the thread that finished first, so neither waits long for the other.

Hand-shake (``_kernels.harris_two`` / ``harris_worker``): the caller copies the chunk into the
worker's buffer and bumps a posted counter with an atomic store; the worker, spinning on it,
claims the chunk (a compare-and-swap) before it touches anything, labels its share and bumps a
done counter, on which the caller spins after its own share. No lock and no GIL on that path,
so a hand-off costs ~1 us where a thread pool's start costs 25-55 us
(``docs/benchmarks/runtime.md``). A chunk the worker has not claimed by the time the caller
is through its head (the worker was descheduled, or parked) is taken back by the same
compare-and-swap and the caller labels it whole, so the caller never waits for a thread that
is not running. After ``spin_us`` without a chunk the worker parks on a ``threading.Event``,
so it holds a core busy only while a stream is flowing. Small chunks, and chunks that come
while the worker is parked, are labelled by the caller alone (it applies their SAE updates to
the idle worker's copy too) and a parked worker is woken for the next ones. That busy core is
the price: give the loop two cores of its own on the robot (``docs/runtime.md``).

The caller's kernels release the GIL (so that a waking worker gets it at once): a two-thread
detector must be copied, pickled or forked between its calls, by the thread that feeds it,
like any detector used from one thread at a time.
"""

from __future__ import annotations

import atexit
import os
import threading
import time
import weakref

import numpy as np

from evslip.core import EVENT_DTYPE
from evslip.features._kernels import (
    CTRL_AWAKE,
    CTRL_ENTERED,
    CTRL_SHARE,
    CTRL_SLOTS,
    CTRL_STOP,
    TWO_LATE,
    TWO_PARKED,
    first_invalid,
    harris_solo,
    harris_two,
    harris_wait,
    harris_worker,
    spin_rate,
)

#: Events the worker's buffer holds; a larger chunk is labelled in pieces of this size.
CAPACITY = 1 << 16
#: Chunks smaller than this are labelled by the caller alone (sharing costs ~3 us a chunk).
SOLO_EVENTS = 32
#: Spins of the caller waiting for the worker before it checks that the thread is alive.
_WAIT_SPINS = 1 << 22

_spins_per_us: float | None = None
_live: weakref.WeakSet = weakref.WeakSet()


def spins_per_us() -> float:
    """Idle spins of the worker per microsecond on this machine (measured once)."""
    global _spins_per_us
    if _spins_per_us is None:
        ctrl = np.zeros(CTRL_SLOTS, dtype=np.int64)
        spin_rate(ctrl, 10)  # load the kernel
        n = 100_000
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter_ns()
            spin_rate(ctrl, n)
            best = min(best, time.perf_counter_ns() - t0)
        _spins_per_us = max(1.0, n / (best / 1e3))
    return _spins_per_us


def _serve(ctrl, buf, out_labels, out_scores, args, spin_limit, wake) -> None:
    # the worker thread's body; it holds no reference to its HarrisWorker, so that dropping
    # the detector stops it (weakref.finalize below)
    while True:
        if harris_worker(ctrl, buf, out_labels, out_scores, *args, spin_limit) == 1:
            return
        wake.wait()
        wake.clear()


def _stop(ctrl, wake_box, thread_box, join_s: float) -> None:
    ctrl[CTRL_STOP] = 1
    wake_box[0].set()
    thread = thread_box[0]
    if thread is not None and thread is not threading.current_thread():
        thread.join(join_s)


class HarrisWorker:
    """The second thread of a two-thread e-Harris (see the module docstring).

    Parameters
    ----------
    own_args, worker_args:
        The caller's and the worker's state copy, each followed by the detector's parameters,
        in ``harris_kernel``'s order (``arrival, counter, guess, queue_size, ..., has_edge``).
    width, height:
        Sensor size (the chunk check).
    spin_us:
        How long the worker spins for the next chunk before it parks.
    """

    def __init__(self, own_args: tuple, worker_args: tuple, width: int, height: int,
                 spin_us: float) -> None:
        self.ctrl = np.zeros(CTRL_SLOTS, dtype=np.int64)
        self.ctrl[CTRL_SHARE] = 512  # half each to start with
        self.buf = np.zeros(CAPACITY, dtype=EVENT_DTYPE)
        self.out_labels = np.zeros(CAPACITY, dtype=np.int8)
        self.out_scores = np.zeros(CAPACITY)
        self._own_args = own_args
        self._args = worker_args
        self._width, self._height = int(width), int(height)
        self._spin_limit = int(max(1.0, spin_us * spins_per_us()))
        # boxes: the finalizer and the fork hook see the current event and thread
        self._wake = [threading.Event()]
        self._thread: list[threading.Thread | None] = [None]
        self._finalizer = weakref.finalize(self, _stop, self.ctrl, self._wake, self._thread, 1.0)
        _live.add(self)

    @property
    def running(self) -> bool:
        """Whether the worker thread is alive (spinning or parked)."""
        thread = self._thread[0]
        return thread is not None and thread.is_alive()

    def start(self, wait_s: float = 0.0) -> None:
        """Start the worker thread if it is not running (it starts spinning); with ``wait_s``,
        wait up to that long for it to spin (its kernel may load or compile first, holding
        the GIL: better before a stream than in its first windows)."""
        if self.running:
            return
        entered = self.ctrl[CTRL_ENTERED]
        self._start_thread()
        deadline = time.monotonic() + wait_s
        while self.ctrl[CTRL_ENTERED] == entered and time.monotonic() < deadline:
            time.sleep(0.0005)  # (the GIL is free meanwhile: the worker's kernel loads)

    def _start_thread(self) -> None:
        if self.ctrl[CTRL_STOP]:
            raise RuntimeError("this e-Harris worker was closed")
        thread = threading.Thread(
            target=_serve, name="evslip-harris-worker", daemon=True,
            args=(self.ctrl, self.buf, self.out_labels, self.out_scores, self._args,
                  self._spin_limit, self._wake[0]))
        self._thread[0] = thread
        thread.start()

    def close(self) -> None:
        """Stop the worker thread and wait for it (idempotent)."""
        self._finalizer()

    def process(self, events: np.ndarray, t_prev: int, labels: np.ndarray,
                scores: np.ndarray) -> tuple[int, int, int]:
        """Label a chunk on both threads: the ``FeatureDetector._bind`` contract (returns
        ``(bad, reason, last)``; an invalid chunk changes no state)."""
        n = events.shape[0]
        if n > CAPACITY:
            return self._in_pieces(events, t_prev, labels, scores)
        if n < SOLO_EVENTS or self.ctrl[CTRL_AWAKE] != 1:
            # alone, with the SAE updates on the (idle) worker's copy too; a parked worker is
            # woken for the next chunks rather than waited for
            bad, reason, last = harris_solo(events, t_prev, *self._own_args, labels, scores,
                                            self._args[0], self._args[1])
            if n >= SOLO_EVENTS and bad < 0:
                self._rouse()
            return bad, reason, last
        bad, reason, last, outcome = harris_two(events, t_prev, *self._own_args, labels, scores,
                                                self.ctrl, self.buf, self.out_labels,
                                                self.out_scores, self._args[0], self._args[1],
                                                _WAIT_SPINS)
        if outcome == TWO_PARKED:  # (the chunk was taken back: nothing to wait for)
            self._rouse()
        elif outcome == TWO_LATE:
            self._wait_late(labels, scores)
        return bad, reason, last

    def _rouse(self) -> None:
        if self.ctrl[CTRL_STOP]:
            return  # closed (e.g. at exit) while a chunk was labelled: later ones go alone
        if self.running:
            self._wake[0].set()
        else:
            self.start()

    def _wait_late(self, labels, scores) -> None:
        # the worker claimed the chunk and has not finished it after ~0.1 s of spinning; it
        # must finish before anything else touches its buffer or copy (so a Ctrl-C waits too)
        interrupted: BaseException | None = None
        while True:
            try:
                if harris_wait(self.ctrl, labels, scores, self.out_labels, self.out_scores,
                               _WAIT_SPINS):
                    break
                if not self.running:
                    # it may have finished the chunk after the spins ran out and then ended
                    # (closed meanwhile): look once more, now that it is gone
                    if harris_wait(self.ctrl, labels, scores, self.out_labels,
                                   self.out_scores, 0):
                        break
                    raise RuntimeError("the e-Harris worker thread ended in the middle of a "
                                       "chunk; the detector's state is lost (reset() it)")
            except KeyboardInterrupt as exc:
                interrupted = exc
        if interrupted is not None:
            raise interrupted

    def _in_pieces(self, events, t_prev, labels, scores) -> tuple[int, int, int]:
        # checked whole first: a bad event in a later piece must not leave earlier ones done
        bad, reason, last = first_invalid(events, self._width, self._height, t_prev)
        if bad >= 0:
            return bad, reason, last
        for start in range(0, events.shape[0], CAPACITY):
            stop = min(events.shape[0], start + CAPACITY)
            self.process(events[start:stop], t_prev, labels[start:stop], scores[start:stop])
            t_prev = int(events[stop - 1]["t"])
        return bad, reason, last

    def _after_fork(self) -> None:
        # the child has no worker thread; its state copy is as the parent's left it (the
        # parent's worker is idle between two calls), so a fresh thread carries on
        self._wake[0] = threading.Event()
        self._thread[0] = None
        self.ctrl[CTRL_AWAKE] = 0


def _forget_threads_in_child() -> None:
    for worker in list(_live):
        worker._after_fork()


def _stop_all() -> None:
    for worker in list(_live):
        worker.close()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_threads_in_child)
atexit.register(_stop_all)
