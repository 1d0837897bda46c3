"""Counting, slip detection and episode tracking fused into one kernel call per chunk.

:class:`FusedWindowDetector` does, for tiling windows, what :class:`~evslip.detection.windows.\
WindowCounter` + :class:`~evslip.detection.calibration.NoiseSampler` +
:class:`~evslip.detection.detectors.SlipDetector` + :class:`~evslip.detection.episodes.\
EpisodeTracker` do, with the same results for any chunking, but in a single numba call
(:func:`evslip.detection._kernels.fused_windows`) per chunk that writes into preallocated
arrays. It is the hot path of the online loop (:mod:`evslip.runtime`), where a camera gives one
500 us window per call and the per-call cost of four streaming objects (their validation,
small arrays and result dataclasses) would dominate the per-window budget.

Each call says what to do with the windows it closes (``action``): only count them
(``COUNT``), take them as noise samples (``SAMPLE``: the windows ending by ``bound_us``, the
rule of :func:`~evslip.detection.calibration.calibrate`), or judge them (``JUDGE``:
Algorithm 2's hysteresis with :meth:`set_thresholds`). It stops before the first window starting
at or after ``bound_us``, so a caller whose stage changes there can change the action and call
again (:meth:`close`) before that window is judged.

Closed windows are columns of :attr:`FusedWindowDetector.out` (rows ``O_*`` of
:mod:`~evslip.detection._kernels`); the columns of one call are ``out[:, a:b]`` with
``(a, b)`` returned by :meth:`FusedWindowDetector.push`. A full block is replaced by a new one,
never overwritten, so views of earlier calls stay valid.

Examples
--------
>>> import numpy as np
>>> from evslip.detection.calibration import Thresholds
>>> fd = FusedWindowDetector("baseline", window_us=10, origin_us=0)
>>> fd.set_thresholds(Thresholds(2, 0, 0, sbias=0.1))
>>> t = np.array([1, 2, 3, 11, 25, 26, 27, 31])
>>> a, b, _ = fd.push(t, None, np.ones(8, dtype=np.int8), action=JUDGE)
>>> fd.out[K.O_RAW, a:b].tolist(), fd.out[K.O_SLIP, a:b].tolist()
([3, 1, 3], [1, 0, 1])
>>> [(e.start_us, e.end_us, e.incipient_raw) for e in fd.ended()]
[(0, 10, 3)]
>>> fd.open_episode.start_us
20
"""

from __future__ import annotations

import numpy as np

from evslip.detection import _kernels as K
from evslip.detection.calibration import (
    DEFAULT_FLOOR,
    DEFAULT_SBIAS,
    MIN_SAMPLING_WINDOWS,
    NoiseSampler,
    Thresholds,
)
from evslip.detection.detectors import APPROACHES, SlipDecisions
from evslip.detection.episodes import Episode
from evslip.detection.windows import DEFAULT_WINDOW_US, WindowCounts, _first_problem, check_window
from evslip.errors import ConfigError, DetectionError

COUNT, SAMPLE, JUDGE = K.WIN_COUNT, K.WIN_SAMPLE, K.WIN_JUDGE
_NONE = K.F_NONE
_INF = np.iinfo(np.int64).max
_NO_LABELS = np.zeros(0, dtype=np.int8)
_BLOCK = 4096
#: Longest silence accepted, in windows (2**21: 17.5 min of 500 us windows). Every window of a
#: silence is closed and kept (the online loop acts on each), so a clock jump of 10**6 s would
#: ask for 2e9 windows at once (200 GB): it is refused, naming the limit.
MAX_GAP_WINDOWS = 1 << 21


class FusedWindowDetector:
    """Streaming tiling-window counter + slip detector + episode tracker (see the module doc).

    Parameters
    ----------
    approach:
        ``baseline``, ``feature``, ``edge`` or ``corner`` (:mod:`~evslip.detection.detectors`).
    window_us:
        Window length (default 500 us, the paper's).
    origin_us:
        Start of window 0; ``None``: the first event (or the first ``horizon_us``).
    block:
        Columns of each output block.
    max_gap_windows:
        Longest silence accepted (default :data:`MAX_GAP_WINDOWS`): an event or a horizon
        more than ``max_gap_windows * window_us`` after the newest time known before it (the
        previous event, horizon, or the first open window) is a :class:`DetectionError`.

    Times: an event's window must end within int64 microseconds (times up to about
    ``INT64_MAX - window_us``).
    """

    def __init__(self, approach: str, window_us: int = DEFAULT_WINDOW_US,
                 origin_us: int | None = None, *, block: int = _BLOCK,
                 max_gap_windows: int = MAX_GAP_WINDOWS) -> None:
        if approach not in APPROACHES:
            raise ConfigError(f"unknown approach {approach!r}; expected one of "
                              f"{', '.join(APPROACHES)}")
        self.approach = approach
        self.window_us, _ = check_window(window_us)
        if isinstance(max_gap_windows, bool) or not isinstance(max_gap_windows,
                                                               (int, np.integer)) \
                or not 1 <= max_gap_windows <= _INF // self.window_us:
            raise ConfigError(f"max_gap_windows must be a positive integer (windows), got "
                              f"{max_gap_windows!r}")
        self.max_gap_windows = int(max_gap_windows)
        self._max_gap_us = self.max_gap_windows * self.window_us
        self.state = np.zeros(K.F_N_STATE, dtype=np.int64)
        self.state[[K.F_ORIGIN, K.F_LAST_T, K.F_HORIZON]] = _NONE
        if origin_us is not None:
            origin_us = _time(origin_us, "origin_us")
            if origin_us > _INF - self.window_us:
                raise DetectionError(f"origin_us={origin_us} is too late: a window starting "
                                     f"there would end after {_INF} us (int64)")
            self.state[K.F_ORIGIN] = origin_us
        self.state[K.F_APPROACH] = APPROACHES[approach]
        self.thr = np.zeros(6, dtype=np.float64)
        self.thresholds: Thresholds | None = None
        self.bins = np.zeros((K.N_ROWS, 64), dtype=np.int64)
        self._block = int(block)
        self.out = np.zeros((K.O_N_ROWS, self._block), dtype=np.int64)
        self.col = 0  # next free column of `out`
        self.ep_out = np.zeros((self._block // 2 + 2, K.E_N_COLS), dtype=np.int64)
        self.set_thresholds(Thresholds(0, 0, 0))

    # -- state ----------------------------------------------------------------------------------
    @property
    def origin_us(self) -> int | None:
        v = int(self.state[K.F_ORIGIN])
        return None if v == _NONE else v

    @property
    def next_start_us(self) -> int | None:
        """Start of the next window to be closed (``None`` before the origin is known)."""
        origin = self.origin_us
        return None if origin is None else origin + int(self.state[K.F_FIRST]) * self.window_us

    @property
    def slip(self) -> bool:
        """The detector's state (slip on after the last judged window)."""
        return bool(self.state[K.F_SLIP])

    @property
    def n_slip_windows(self) -> int:
        return int(self.state[K.F_N_SLIP])

    @property
    def n_onsets(self) -> int:
        """Episodes that started in the last call."""
        return int(self.state[K.F_N_ONSET])

    def set_thresholds(self, thresholds: Thresholds) -> None:
        """Judge with these thresholds from now on (the slip state is kept; see :meth:`reset`)."""
        if not isinstance(thresholds, Thresholds):
            raise ConfigError(f"thresholds must be a Thresholds, got {type(thresholds).__name__}")
        self.thresholds = thresholds
        self.thr[:3] = thresholds.on_array()
        self.thr[3:] = thresholds.off_array()

    def reset(self) -> None:
        """Slip state off (as :meth:`SlipDetector.reset`); a running episode is not ended."""
        self.state[K.F_SLIP] = 0

    # noise sampling (the NoiseSampler part)
    @property
    def n_sampled(self) -> int:
        return int(self.state[K.F_N_SAMPLED])

    def sampler(self) -> NoiseSampler:
        """The noise samples so far as a :class:`NoiseSampler`."""
        s = NoiseSampler()
        s.n_windows = self.n_sampled
        s._max = self.state[[K.F_MAX_RAW, K.F_MAX_EDGE, K.F_MAX_CORNER]].copy()
        return s

    def reset_sampler(self) -> None:
        self.state[[K.F_MAX_RAW, K.F_MAX_EDGE, K.F_MAX_CORNER, K.F_N_SAMPLED]] = 0

    def sampled_thresholds(self, *, sbias: float = DEFAULT_SBIAS, floor: float = DEFAULT_FLOOR,
                           min_windows: int = MIN_SAMPLING_WINDOWS) -> Thresholds:
        """:meth:`NoiseSampler.thresholds` of the samples so far."""
        return self.sampler().thresholds(sbias=sbias, floor=floor, min_windows=min_windows)

    # episodes (the EpisodeTracker part)
    @property
    def open_episode(self) -> Episode | None:
        """The running episode (its incipient counts are known from its first window on)."""
        st = self.state
        if not st[K.F_EP_OPEN]:
            return None
        return Episode(int(st[K.F_EP_START]), int(st[K.F_EP_LAST]) + self.window_us,
                       *(int(v) for v in st[K.F_EP_INC_RAW:K.F_EP_N + 1]), complete=True)

    def ended(self) -> list[Episode]:
        """The episodes that ended in the last call (complete)."""
        n = int(self.state[K.F_N_EP])
        return [Episode(*(int(v) for v in row), complete=True) for row in self.ep_out[:n]]

    def flush_episode(self) -> list[Episode]:
        """End the running episode, if any, as incomplete (end of stream, end of monitoring)."""
        ep = self.open_episode
        self.state[K.F_EP_OPEN] = 0
        if ep is None:
            return []
        return [Episode(**{**ep.__dict__, "complete": False})]

    # -- feeding --------------------------------------------------------------------------------
    def push(self, t: np.ndarray, labels: np.ndarray | None, p: np.ndarray, *,
             horizon_us: int | None = None, bound_us: int | None = None, action: int = COUNT,
             tag: int = 0) -> tuple[int, int, bool]:
        """Count a chunk of events and close the windows it (and ``horizon_us``) completes.

        Parameters
        ----------
        t, labels, p:
            As :meth:`WindowCounter.push` (``t`` int64 sorted, ``labels`` int8 or ``None``,
            ``p`` int8 0/1); strided views (fields of an event array) are fine.
        horizon_us:
            No event before it will come (a quiet sensor: :meth:`WindowCounter.advance_to`).
        bound_us:
            Stop before the first window starting at or after it (default: no bound).
        action:
            ``COUNT``, ``SAMPLE`` or ``JUDGE``: what to do with the windows closed now.
        tag:
            Written in row ``O_TAG`` of each window closed now (the runtime's stage code).

        Returns
        -------
        (a, b, stopped)
            The windows closed are ``out[:, a:b]``; ``stopped`` says a window is complete but
            starts at or after ``bound_us`` (call :meth:`close` after acting on it).

        Raises
        ------
        DetectionError
            Unsorted times, an event before the origin or in a window already closed, a
            polarity or label out of range (nothing is changed then).
        """
        if t.dtype != np.int64:
            t = np.asarray(t, dtype=np.int64)
        if p.dtype != np.int8:
            p = np.asarray(p, dtype=np.int8)
        if labels is None:
            lab, has = _NO_LABELS, False
        else:
            lab, has = labels, True
            if lab.dtype != np.int8:
                lab = np.asarray(lab, dtype=np.int8)
            if lab.shape != t.shape:
                raise DetectionError(f"{lab.shape[0]} labels for {t.shape[0]} events")
        if t.ndim != 1 or p.shape != t.shape:
            raise DetectionError(f"t and p must be 1-D of equal length, got {t.shape} and {p.shape}")
        return self._run(t, lab, p, has, _horizon(horizon_us), _bound(bound_us), action, tag)

    def close(self, *, horizon_us: int | None = None, bound_us: int | None = None,
              action: int = COUNT, tag: int = 0) -> tuple[int, int, bool]:
        """:meth:`push` without events."""
        return self._run(_EMPTY_T, _NO_LABELS, _NO_LABELS, False, _horizon(horizon_us),
                         _bound(bound_us), action, tag)

    def _run(self, t, lab, p, has, horizon, bound, action, tag) -> tuple[int, int, bool]:
        while True:
            a = self.col
            status, info, n = K.fused_windows(t, lab, p, has, horizon, bound, action, tag,
                                              self.window_us, self._max_gap_us, self.state,
                                              self.thr, self.bins, self.out, a, self.ep_out)
            if status == K.OK or status == K.F_STOPPED:
                self.col = a + n
                return a, a + n, status == K.F_STOPPED
            if status == K.F_NEED_BINS:
                grown = np.zeros((K.N_ROWS, max(int(info), 2 * self.bins.shape[1])),
                                 dtype=np.int64)
                grown[:, :self.bins.shape[1]] = self.bins
                self.bins = grown
            elif status == K.F_NEED_OUT:
                # a new block: views of the old one (earlier results) stay as they are
                size = max(self._block, int(info))
                self.out = np.zeros((K.O_N_ROWS, size), dtype=np.int64)
                self.ep_out = np.zeros((size // 2 + 2, K.E_N_COLS), dtype=np.int64)
                self.col = 0
            else:
                raise DetectionError(self._problem(status, int(info), t, lab if has else None, p,
                                                   horizon))

    def _problem(self, status: int, i: int, t, labels, p, horizon: int = _NONE) -> str:
        if status == K.F_GAP:
            st = self.state
            origin = self.origin_us if self.origin_us is not None else (
                int(t[0]) if len(t) else horizon)
            front = origin + int(st[K.F_FIRST]) * self.window_us
            if st[K.F_HORIZON] != _NONE:
                front = max(front, int(st[K.F_HORIZON]))
            if i < 0:
                what, when = "the horizon", horizon
                ref = max(front, int(t[-1])) if len(t) else front
            else:
                what, when = "an event", int(t[i])
                ref = front if i == 0 else int(t[i - 1])
            limit_s = self._max_gap_us / 1e6
            return (f"{what} at t={when} us comes {when - ref} us ({(when - ref) / 1e6:g} s) "
                    f"after the previous time known ({ref} us): a silence longer than "
                    f"max_gap_windows={self.max_gap_windows} windows of {self.window_us} us "
                    f"({limit_s:g} s) is refused (every window of it would be closed and kept "
                    "at once); a clock jump? split the recording there")
        if status == K.OUT_OF_RANGE:
            origin = self.origin_us if self.origin_us is not None else int(t[0])
            ti = int(t[i])
            if ti - origin > _INF:
                return (f"event at t={ti} us lies more than {_INF} us (int64) after the window "
                        f"origin {origin} us")
            return (f"event at t={ti} us is too late: its window would end after {_INF} us "
                    f"(int64); times up to {_INF - self.window_us} us are accepted")
        if status == K.F_BEFORE_ORIGIN:
            return (f"event at t={int(t[0])} us is before the window origin "
                    f"{self.origin_us} us")
        if status == K.F_LATE:
            return (f"event at t={int(t[0])} us falls in a window already closed (the stream "
                    f"was complete up to {self.next_start_us} us)")
        last = int(self.state[K.F_LAST_T])
        if status == K.UNSORTED and i == 0:
            return f"timestamps go backwards across chunks: t={int(t[0])} us after t={last} us"
        t_prev = int(t[0]) if last == _NONE else last
        return _first_problem(np.asarray(t), None if labels is None else np.asarray(labels),
                              np.asarray(p), t_prev)

    # -- results as the classic objects (for tests and offline use) -----------------------------
    def counts(self, a: int, b: int, out: np.ndarray | None = None) -> WindowCounts:
        """Columns ``a:b`` of ``out`` (default the current block) as :class:`WindowCounts`."""
        o = self.out if out is None else out
        return WindowCounts(o[K.O_START, a:b], o[K.O_RAW, a:b], o[K.O_EDGE, a:b],
                            o[K.O_CORNER, a:b], o[K.O_ON, a:b], o[K.O_OFF, a:b], self.window_us)

    def decisions(self, a: int, b: int, out: np.ndarray | None = None) -> SlipDecisions:
        """Columns ``a:b`` as :class:`SlipDecisions`."""
        o = self.out if out is None else out
        return SlipDecisions(o[K.O_START, a:b].copy(), o[K.O_SLIP, a:b].astype(bool),
                             o[K.O_S_RAW, a:b].copy(), o[K.O_S_EDGE, a:b].copy(),
                             o[K.O_S_CORNER, a:b].copy(), self.window_us, self.window_us)


_EMPTY_T = np.zeros(0, dtype=np.int64)


def _time(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise DetectionError(f"{what} must be an integer number of microseconds, got {value!r}")
    value = int(value)
    if not _NONE < value <= _INF:
        raise DetectionError(f"{what}={value} is outside int64 microseconds")
    return value


def _horizon(horizon_us) -> int:
    return _NONE if horizon_us is None else _time(horizon_us, "horizon_us")


def _bound(bound_us) -> int:
    if bound_us is None:
        return _INF
    if isinstance(bound_us, (int, np.integer)) and not isinstance(bound_us, bool) \
            and int(bound_us) > _INF:
        return _INF  # a bound past int64 time is never reached
    return _time(bound_us, "bound_us")


def warm_up() -> None:
    """Compile (or load from the cache) the fused kernel for contiguous and strided inputs."""
    from evslip.core import EVENT_DTYPE

    ev = np.zeros(4, dtype=EVENT_DTYPE)
    ev["t"] = [0, 1, 2, 3]
    for labels in (None, np.zeros(4, dtype=np.int8)):
        fd = FusedWindowDetector("baseline", window_us=1)
        fd.push(ev["t"], labels, ev["p"], action=JUDGE)
        fd.push(np.array([5], dtype=np.int64), labels if labels is None else labels[:1],
                np.zeros(1, dtype=np.int8), horizon_us=7, bound_us=6, action=SAMPLE)
        fd.close(horizon_us=8)
