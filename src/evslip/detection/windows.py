"""Per-window event counts (raw, edge, corner, ON, OFF): the "C_raw, C_edge, C_corner" of Algorithm 2.

Windows are half-open, ``[start, start + window_us)``, at ``start = origin_us + k * step_us``
for ``k = 0, 1, 2, ...``. With the default ``step_us = window_us`` they tile time without
overlap (the paper's 500 us "timestep"); a smaller step that divides the window gives sliding
windows (the paper's "rolling temporal window"). Every window counts, also when it holds no
event: silence is information for slip detection. A long silence is listed compactly, so that
memory and time follow the events and never the time they span (a clock jump of 10^6 s once
asked for 75 GiB): of each run of empty windows the first :data:`EMPTY_RUN_LISTED` are listed
and the rest are left out. :class:`WindowCounts` knows the windows it stands for
(:attr:`~WindowCounts.n_windows`, from ``first_start_us`` to ``next_start_us``); a window it does
not list is empty. For the detectors nothing is lost: an empty window is below every noise
threshold (the floor is > 0), so slip is off after the first one, and stays off.

:class:`WindowCounter` is streaming. A window is *complete*, and reported by :meth:`push` /
:meth:`advance_to`, once the stream is known to have passed its end: after an event at time
``T`` no event before ``T`` can arrive (events are sorted), so every window ending at or before
``T`` is complete; :meth:`advance_to` says the same for a quiet sensor. The window holding the
latest event is kept until then, so the reported windows never depend on how the stream is
chunked. :meth:`flush` ends an offline stream and also reports the started, incomplete windows.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field

import numpy as np

from evslip.detection import _kernels as K
from evslip.errors import ConfigError, DetectionError

#: The paper's window (Section IV, "sampling rate of 500 us").
DEFAULT_WINDOW_US = 500
#: The coarser window of the paper's 10 ms comparison (Fig. "Approaches performance at 10 ms").
PAPER_COARSE_WINDOW_US = 10_000
#: Empty windows listed at the start of each run of them (the rest of the run is left out):
#: 32 ms of silence with 500 us windows. Memory is then at most about (EMPTY_RUN_LISTED + 1 +
#: window/step) windows per event, whatever the time between the events.
EMPTY_RUN_LISTED = 64
#: Longest window (and step) accepted: 2**40 us, 12.7 days.
MAX_WINDOW_US = 1 << 40

INT64_MAX = (1 << 63) - 1
INT64_MIN = -(1 << 63)

_FIELDS = ("raw", "edge", "corner", "on", "off")
_NO_WINDOWS = np.zeros(0, dtype=np.int64)


def check_window(window_us, step_us=None) -> tuple[int, int]:
    """Validate a window length and step; returns ``(window_us, step_us)`` as ints.

    Raises :class:`ConfigError` unless ``window_us`` is a positive integer and ``step_us`` (default
    ``window_us``) a positive integer dividing it: each window is then a whole number of steps,
    which keeps sliding windows exact and cheap.
    """
    for name, value in (("window_us", window_us), ("step_us", step_us)):
        if value is None and name == "step_us":
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ConfigError(f"{name} must be a positive integer number of microseconds, "
                              f"got {value!r}")
        if value > MAX_WINDOW_US:
            raise ConfigError(f"{name}={value} is longer than the longest window accepted, "
                              f"{MAX_WINDOW_US} us (2**40, 12.7 days)")
    window_us = int(window_us)
    step_us = window_us if step_us is None else int(step_us)
    if step_us > window_us or window_us % step_us:
        raise ConfigError(f"step_us={step_us} must divide window_us={window_us} "
                          "(a window is a whole number of steps)")
    return window_us, step_us


@dataclass(frozen=True)
class WindowCounts:
    """Counts of consecutive windows: the windows listed (arrays of equal length, int64) and
    the span they stand for.

    The windows stood for start at ``first_start_us``, ``first_start_us + step_us``, ... up to
    (excluding) ``next_start_us``: :attr:`n_windows` of them. A window of that span that is not
    listed is empty (:class:`WindowCounter` leaves out the end of long runs of empty windows;
    see the module docstring). Built from arrays alone, the span is that of the listed windows,
    all of them consecutive (``first_start_us = start_us[0]``, ``next_start_us = start_us[-1] +
    step_us``).

    Attributes
    ----------
    start_us:
        Window starts (absolute, in the time base of the events); window ``i`` is
        ``[start_us[i], start_us[i] + window_us)``.
    raw, edge, corner:
        Number of events, of events labelled edge (1) and corner (2) in each window.
    on, off:
        Number of ON (p = 1) and OFF (p = 0) events.
    window_us, step_us:
        Window length and the distance between consecutive starts.
    first_start_us, next_start_us:
        Start of the first window stood for and of the window after the last one.
    """

    start_us: np.ndarray
    raw: np.ndarray
    edge: np.ndarray
    corner: np.ndarray
    on: np.ndarray
    off: np.ndarray
    window_us: int = DEFAULT_WINDOW_US
    step_us: int = field(default=None)  # type: ignore[assignment]
    first_start_us: int = field(default=None)  # type: ignore[assignment]
    next_start_us: int = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.step_us is None:
            object.__setattr__(self, "step_us", self.window_us)
        n = np.shape(self.start_us)[0]
        for name in ("start_us", *_FIELDS):
            arr = getattr(self, name)
            if not (isinstance(arr, np.ndarray) and arr.dtype == np.int64):
                arr = np.asarray(arr, dtype=np.int64)
                object.__setattr__(self, name, arr)
            if arr.ndim != 1 or arr.shape[0] != n:
                raise ValueError(f"WindowCounts.{name} has shape {arr.shape}, expected ({n},)")
        if self.first_start_us is None:
            object.__setattr__(self, "first_start_us", int(self.start_us[0]) if n else 0)
        if self.next_start_us is None:
            object.__setattr__(self, "next_start_us", int(self.start_us[-1]) + self.step_us
                               if n else self.first_start_us)

    def __len__(self) -> int:
        """Number of windows listed (see :attr:`n_windows` for the windows stood for)."""
        return int(self.start_us.shape[0])

    @property
    def n_windows(self) -> int:
        """Number of windows stood for, listed or not (those not listed are empty)."""
        return (self.next_start_us - self.first_start_us) // self.step_us

    @property
    def is_dense(self) -> bool:
        """Every window stood for is listed."""
        return self.n_windows == len(self)

    @property
    def end_us(self) -> np.ndarray:
        """Exclusive window ends, ``start_us + window_us``."""
        return self.start_us + self.window_us

    @classmethod
    def empty(cls, window_us: int = DEFAULT_WINDOW_US, step_us: int | None = None,
              at_us: int = 0) -> WindowCounts:
        """No window (a span of length 0 at ``at_us``)."""
        return cls._trusted(_NO_WINDOWS, _NO_WINDOWS, _NO_WINDOWS, _NO_WINDOWS, _NO_WINDOWS,
                            _NO_WINDOWS, int(window_us),
                            int(window_us if step_us is None else step_us), int(at_us),
                            int(at_us))

    @classmethod
    def _trusted(cls, start, raw, edge, corner, on, off, window_us: int, step_us: int,
                 first_start_us: int, next_start_us: int) -> WindowCounts:
        """Build from int64 1-D arrays of one length without the checks (the counters' hot
        path: a counter reports at every push)."""
        obj = object.__new__(cls)
        obj.__dict__.update(start_us=start, raw=raw, edge=edge, corner=corner, on=on, off=off,
                            window_us=window_us, step_us=step_us,
                            first_start_us=first_start_us, next_start_us=next_start_us)
        return obj

    @classmethod
    def concatenate(cls, parts: list[WindowCounts]) -> WindowCounts:
        """Join consecutive window runs of one window length and step."""
        if not parts:
            raise ValueError("concatenate needs at least one WindowCounts")
        w, s = parts[0].window_us, parts[0].step_us
        for part in parts[1:]:
            if (part.window_us, part.step_us) != (w, s):
                raise ValueError("cannot concatenate windows of different length or step")
        cols = {name: np.concatenate([getattr(p, name) for p in parts])
                for name in ("start_us", *_FIELDS)}
        spans = [p for p in parts if p.n_windows > 0 or len(p)] or parts[:1]
        return cls(**cols, window_us=w, step_us=s, first_start_us=spans[0].first_start_us,
                   next_start_us=spans[-1].next_start_us)

    def select(self, index) -> WindowCounts:
        """The windows at ``index`` (slice, mask or integer array).

        A slice ``a:b`` (step 1) of the listed windows stands for the windows from the ``a``-th
        listed one (from ``first_start_us`` when ``a == 0``) to the ``b``-th (``next_start_us``
        when ``b`` is the end), so the slices ``:k`` and ``k:`` split the span exactly. Other
        indices stand for the span from the first selected window to the last.
        """
        cols = {name: getattr(self, name)[index] for name in ("start_us", *_FIELDS)}
        n = len(self)
        if isinstance(index, slice) and index.step in (None, 1):
            a, b, _ = index.indices(n)
            first = self.first_start_us if a == 0 else (int(self.start_us[a]) if a < n
                                                         else self.next_start_us)
            nxt = self.next_start_us if b >= n else int(self.start_us[b])
            if nxt < first:
                nxt = first
            return WindowCounts(**cols, window_us=self.window_us, step_us=self.step_us,
                                first_start_us=first, next_start_us=nxt)
        return WindowCounts(**cols, window_us=self.window_us, step_us=self.step_us)

    def within(self, t_start_us: int, t_end_us: int) -> WindowCounts:
        """The windows lying entirely inside ``[t_start_us, t_end_us)`` (and the span of them
        stood for, listed or not)."""
        lo, hi, step = int(t_start_us), int(t_end_us), self.step_us
        first, n_all = self.first_start_us, self.n_windows
        j0 = max(0, -(-(lo - first) // step))                      # first start >= lo
        j1 = min(n_all, (hi - self.window_us - first) // step + 1)  # starts with end <= hi
        if j1 < j0:
            j1 = j0 = min(j0, n_all)
        a_us, b_us = first + j0 * step, first + j1 * step
        keep = (self.start_us >= a_us) & (self.start_us < b_us)
        cols = {name: getattr(self, name)[keep] for name in ("start_us", *_FIELDS)}
        return WindowCounts(**cols, window_us=self.window_us, step_us=step, first_start_us=a_us,
                            next_start_us=b_us)

    def count_starts(self, t_start_us: int, t_end_us: int | None = None) -> int:
        """Windows stood for (listed or not) starting in ``[t_start_us, t_end_us)``."""
        first, step, n_all = self.first_start_us, self.step_us, self.n_windows
        j0 = min(n_all, max(0, -(-(int(t_start_us) - first) // step)))
        j1 = n_all if t_end_us is None else min(n_all, max(0, -(-(int(t_end_us) - first)
                                                                // step)))
        return max(0, j1 - j0)

    def percentile(self, name: str, q: float) -> float:
        """``np.percentile`` (linear) of a count over every window stood for: the windows not
        listed count as zeros (without making them)."""
        x = getattr(self, name)
        n_all = self.n_windows
        n_zero = n_all - x.shape[0]
        if n_zero <= 0:
            return float(np.percentile(x, q))
        xs = np.sort(x)
        pos = q / 100.0 * (n_all - 1)
        i = int(np.floor(pos))
        frac = pos - i

        def value(k: int) -> float:
            return 0.0 if k < n_zero else float(xs[k - n_zero])

        a, b = value(i), value(min(i + 1, n_all - 1))
        d = b - a
        return b - d * (1.0 - frac) if frac >= 0.5 else a + d * frac  # numpy's lerp

    def dense(self, max_windows: int = 1 << 24) -> WindowCounts:
        """Every window stood for, listed; refused (:class:`DetectionError`) beyond
        ``max_windows`` of them."""
        if self.is_dense:
            return self
        n_all = self.n_windows
        if n_all > max_windows:
            raise DetectionError(f"{n_all} windows of {self.window_us} us would be listed, more "
                                 f"than max_windows={max_windows}")
        start = self.first_start_us + np.arange(n_all, dtype=np.int64) * self.step_us
        pos = (self.start_us - self.first_start_us) // self.step_us
        cols = {}
        for name in _FIELDS:
            col = np.zeros(n_all, dtype=np.int64)
            col[pos] = getattr(self, name)
            cols[name] = col
        return WindowCounts(start, **cols, window_us=self.window_us, step_us=self.step_us,
                            first_start_us=self.first_start_us, next_start_us=self.next_start_us)

    def write_csv(self, path: str | os.PathLike[str], extra: dict[str, np.ndarray] | None = None
                  ) -> None:
        """Write one row per listed window: ``start_us, end_us, raw, edge, corner, on, off``
        (+ ``extra``). A gap between a row's end and the next row's start is empty windows
        (a long silence is listed compactly)."""
        extra = extra or {}
        for name, col in extra.items():
            if len(col) != len(self):
                raise ValueError(f"column {name!r} has {len(col)} rows for {len(self)} windows")
        columns = [self.start_us, self.end_us, *(getattr(self, f) for f in _FIELDS),
                   *(np.asarray(c) for c in extra.values())]
        with open(path, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(["start_us", "end_us", *_FIELDS, *extra])
            for row in zip(*(c.tolist() for c in columns), strict=True):
                writer.writerow([int(v) if isinstance(v, bool) else v for v in row])


class WindowCounter:
    """Streaming per-window counter (see the module docstring for the window rules).

    Parameters
    ----------
    window_us:
        Window length (default 500, the paper's; 10 000 for its 10 ms comparison).
    origin_us:
        Start of window 0. ``None`` (default): the time of the first event pushed (or of the first
        :meth:`advance_to`). Events before the origin are an error.
    step_us:
        Distance between window starts; ``None`` = ``window_us`` (non-overlapping). Must divide
        ``window_us``.
    empty_run_listed:
        Empty windows listed at the start of each run of them (>= 1; default
        :data:`EMPTY_RUN_LISTED`); the rest of a run is left out of the reported
        :class:`WindowCounts` (they stand for it).

    Times: an event's windows must end within int64 microseconds, so times up to
    ``INT64_MAX - window_us`` are accepted (and at most ``INT64_MAX`` us after the origin);
    later ones are a :class:`DetectionError`. Memory and time follow the number of events
    (and of the empty windows listed), never the time between them.

    Examples
    --------
    >>> import numpy as np
    >>> wc = WindowCounter(window_us=10, origin_us=0)
    >>> out = wc.push(np.array([1, 2, 15, 31]), None, np.array([1, 0, 1, 1], dtype=np.int8))
    >>> out.start_us.tolist(), out.raw.tolist(), out.on.tolist()
    ([0, 10, 20], [2, 1, 0], [1, 1, 0])
    >>> wc.flush().raw.tolist()                 # the window [30, 40) was still open
    [1]
    >>> wc = WindowCounter(window_us=10, origin_us=0, empty_run_listed=2)
    >>> out = wc.push(np.array([1, 10**12]), None, np.ones(2, dtype=np.int8))  # 11.6 days apart
    >>> out.start_us.tolist(), out.raw.tolist(), out.n_windows
    ([0, 10, 20], [1, 0, 0], 100000000000)
    """

    def __init__(self, window_us: int = DEFAULT_WINDOW_US, origin_us: int | None = None,
                 step_us: int | None = None, *, empty_run_listed: int = EMPTY_RUN_LISTED) -> None:
        self.window_us, self.step_us = check_window(window_us, step_us)
        self._m = self.window_us // self.step_us  # steps per window
        if isinstance(empty_run_listed, bool) or not isinstance(empty_run_listed,
                                                                (int, np.integer)) \
                or empty_run_listed < 1:
            raise ConfigError(f"empty_run_listed must be an integer >= 1, got "
                              f"{empty_run_listed!r}")
        self.empty_run_listed = int(empty_run_listed)
        #: Latest start of a window (its end must fit int64 microseconds).
        self.start_limit_us = INT64_MAX - self.window_us
        self.origin_us = None if origin_us is None else self._check_time(origin_us, "origin_us")
        if self.origin_us is not None and self.origin_us > self.start_limit_us:
            raise DetectionError(f"origin_us={self.origin_us} is too late: a window starting "
                                 f"there would end after {INT64_MAX} us (int64)")
        self._pidx = np.zeros(0, dtype=np.int64)            # non-empty bins not yet dropped
        self._pcnt = np.zeros((K.N_ROWS, 0), dtype=np.int64)  # and their counts
        self._ibuf = np.empty(64, dtype=np.int64)            # the kernel's output buffers
        self._cbuf = np.empty((K.N_ROWS, 64), dtype=np.int64)
        self._first_bin = 0  # absolute index of the next window to report
        self._run = 0  # empty windows reported in a row just before it
        self._last_t: int | None = None
        self._horizon: int | None = None  # every event with t < horizon has been seen
        self._seen_end: int | None = None  # flush reports windows starting before this
        self._finished = False

    # -- public API -----------------------------------------------------------------------------
    def push(self, t: np.ndarray, labels: np.ndarray | None, p: np.ndarray) -> WindowCounts:
        """Count a chunk of events and return the windows it completed.

        Parameters
        ----------
        t:
            int64 timestamps (us), sorted, not before the previous chunk's last event (nor
            in a window reported already: after :meth:`advance_to`).
        labels:
            int8 feature labels (0 flat, 1 edge, 2 corner) of the same length, or ``None`` when
            no feature detector ran (edge and corner counts are then 0).
        p:
            Polarities, 1 ON / 0 OFF.

        Raises
        ------
        DetectionError
            Unsorted times, events before the origin or in a window reported already,
            times beyond ``INT64_MAX - window_us``, polarities or labels
            out of range, arrays of different lengths, or a push after :meth:`flush`.
        """
        self._check_open()
        t = np.ascontiguousarray(t, dtype=np.int64)
        p = np.ascontiguousarray(p, dtype=np.int8)
        n = t.shape[0]
        if t.ndim != 1 or p.shape != (n,):
            raise DetectionError(f"t and p must be 1-D of equal length, got {t.shape} and {p.shape}")
        if labels is None:
            lab = np.zeros(0, dtype=np.int8)
        else:
            lab = np.ascontiguousarray(labels, dtype=np.int8)
            if lab.shape != (n,):
                raise DetectionError(f"{lab.shape[0]} labels for {n} events")
        if n == 0:
            return self._emit()
        t0 = int(t[0])
        origin = t0 if self.origin_us is None else self.origin_us
        if t0 < origin:
            raise DetectionError(f"event at t={t0} us is before the window origin {origin} us")
        if self._last_t is not None and t0 < self._last_t:
            raise DetectionError(f"timestamps go backwards across chunks: t={t0} us after "
                                 f"t={self._last_t} us")
        if self._first_bin and t0 < origin + (self._first_bin + self._m - 1) * self.step_us:
            raise DetectionError(f"event at t={t0} us falls in a window already reported (the "
                                 f"stream was complete up to {self.next_start_us} us: "
                                 "advance_to)")
        t_prev = t0 if self._last_t is None else self._last_t
        # room for the bins of a sorted chunk (a bin per step it spans, at most one per event);
        # a larger span the kernel measures first (NEED_ROOM), never sized by the span alone
        room = min(n, (int(t[-1]) - t0) // self.step_us + 2)
        if self._ibuf.shape[0] < room <= 1 << 20:
            self._ibuf = np.empty(room, dtype=np.int64)
            self._cbuf = np.empty((K.N_ROWS, room), dtype=np.int64)
        while True:
            status, _, nb = K.sparse_bins(t, lab, p, labels is not None, t_prev, origin,
                                          self.step_us, self.start_limit_us, self._ibuf,
                                          self._cbuf)
            if status != K.NEED_ROOM:
                break
            room = max(int(K.n_bins(t, origin, self.step_us)), 2 * self._ibuf.shape[0])
            self._ibuf = np.empty(room, dtype=np.int64)
            self._cbuf = np.empty((K.N_ROWS, room), dtype=np.int64)
        if status != K.OK:
            raise DetectionError(_first_problem(t, lab if labels is not None else None, p,
                                                t_prev, origin=origin, step_us=self.step_us,
                                                start_limit_us=self.start_limit_us))
        self.origin_us = origin
        idx, cnt = self._ibuf[:nb], self._cbuf[:, :nb]
        if self._pidx.shape[0] and idx[0] == self._pidx[-1]:  # the bin went on
            self._pcnt[:, -1] += cnt[:, 0]
            idx, cnt = idx[1:], cnt[:, 1:]
        if idx.shape[0]:  # (copies: the buffers serve the next chunk)
            self._pidx = np.concatenate([self._pidx, idx])
            self._pcnt = np.concatenate([self._pcnt, cnt], axis=1)
        self._last_t = int(t[-1])
        if self._horizon is None or self._last_t > self._horizon:
            self._horizon = self._last_t
        if self._seen_end is None or self._last_t + 1 > self._seen_end:
            self._seen_end = self._last_t + 1
        return self._emit()

    def push_events(self, events: np.ndarray, labels: np.ndarray | None = None) -> WindowCounts:
        """:meth:`push` on a structured event array (fields ``t`` and ``p``)."""
        return self.push(events["t"], labels, events["p"])

    def advance_to(self, t_us: int) -> WindowCounts:
        """Declare that no event before ``t_us`` will come; return the windows this completes.

        Lets a quiet sensor close its windows (they are reported empty; a long run of them
        compactly, see :class:`WindowCounts`). Going back in time is a no-op. Without an origin
        yet, ``t_us`` becomes the origin. ``t_us`` may be at most ``INT64_MAX - window_us + 1``.
        """
        self._check_open()
        t_us = self._check_time(t_us, "advance_to time")
        if t_us > self.start_limit_us + 1:
            raise DetectionError(f"advance_to({t_us}) is too late: the windows it would open "
                                 f"would end after {INT64_MAX} us (int64); at most "
                                 f"{self.start_limit_us + 1}")
        if self.origin_us is None:
            self.origin_us = t_us
        if self._horizon is None or t_us > self._horizon:
            self._horizon = t_us
        if self._seen_end is None or t_us > self._seen_end:
            self._seen_end = t_us
        return self._emit()

    def flush(self) -> WindowCounts:
        """End the stream: report the remaining windows that have started (possibly incomplete).

        A window "has started" when it begins before the last event's time + 1 us (or before the
        last :meth:`advance_to` time). After a flush the counter accepts nothing more.
        """
        self._check_open()
        self._finished = True
        if self.origin_us is None or self._seen_end is None:
            return WindowCounts.empty(self.window_us, self.step_us)
        last_window = (self._seen_end - self.origin_us - 1) // self.step_us
        return self._report(last_window)

    @property
    def next_start_us(self) -> int | None:
        """Start of the next window to be reported (``None`` before the origin is known)."""
        if self.origin_us is None:
            return None
        return self.origin_us + self._first_bin * self.step_us

    # -- internals ------------------------------------------------------------------------------
    @staticmethod
    def _check_time(value, what: str) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise DetectionError(f"{what} must be an integer number of microseconds, "
                                 f"got {value!r}")
        value = int(value)
        if not INT64_MIN < value <= INT64_MAX:
            raise DetectionError(f"{what}={value} is outside int64 microseconds")
        return value

    def _check_open(self) -> None:
        if self._finished:
            raise DetectionError("this WindowCounter was flushed (or failed); make a new one")

    def _emit(self) -> WindowCounts:
        if self.origin_us is None or self._horizon is None:
            return WindowCounts.empty(self.window_us, self.step_us)
        complete_bins = (self._horizon - self.origin_us) // self.step_us
        return self._report(complete_bins - self._m)

    def _report(self, last_window: int) -> WindowCounts:
        """Report windows ``first_bin .. last_window`` and drop the bins no later window needs."""
        k0 = self._first_bin
        at = self.origin_us + k0 * self.step_us
        if last_window < k0:
            return WindowCounts.empty(self.window_us, self.step_us, at)
        starts, sums, run = K.report_windows(self._pidx, self._pcnt, k0, last_window, self._m,
                                             self._run, self.empty_run_listed, self.origin_us,
                                             self.step_us)
        self._run = int(run)
        self._first_bin = last_window + 1
        keep = int(np.searchsorted(self._pidx, self._first_bin, side="left"))
        if keep:
            self._pidx, self._pcnt = self._pidx[keep:], self._pcnt[:, keep:]
        return WindowCounts._trusted(starts, sums[K.ROW_RAW], sums[K.ROW_EDGE],
                                     sums[K.ROW_CORNER], sums[K.ROW_ON], sums[K.ROW_OFF],
                                     self.window_us, self.step_us, at,
                                     self.origin_us + self._first_bin * self.step_us)


def _first_problem(t: np.ndarray, labels: np.ndarray | None, p: np.ndarray, t_prev: int, *,
                   origin: int | None = None, step_us: int = 1,
                   start_limit_us: int | None = None) -> str:
    """Describe the first bad event of a chunk the kernel rejected (the slow, rare path)."""
    prev = np.concatenate([[t_prev], t[:-1]])
    checks = [(np.flatnonzero(t < prev), "timestamp {t} us is before the previous one (unsorted)"),
              (np.flatnonzero((p != 0) & (p != 1)), "polarity {p} is not 0 or 1")]
    if labels is not None:
        checks.append((np.flatnonzero((labels < 0) | (labels > 2)), "label {label} is not 0, 1 or 2"))
    if origin is not None and origin < 0:
        checks.append((np.flatnonzero(t > origin + INT64_MAX),
                       f"t={{t}} us lies more than {INT64_MAX} us (int64) after the window "
                       f"origin {origin} us"))
    if origin is not None and start_limit_us is not None:
        late = [i for i in np.flatnonzero(t > start_limit_us).tolist()
                if t[i] >= origin and origin + (int(t[i]) - origin) // step_us * step_us
                > start_limit_us]
        checks.append((np.array(late[:1], dtype=np.int64),
                       f"t={{t}} us is too late: its window would end after {INT64_MAX} us "
                       f"(int64); times up to {start_limit_us} us are accepted"))
    found = [(int(idx[0]), msg) for idx, msg in checks if idx.size]
    if not found:  # (cannot happen: the kernel flags only what these checks find)
        return "the chunk was refused (unsorted, out of range or bad polarity / label)"
    i, msg = min(found)
    return f"event {i} of the chunk: " + msg.format(t=int(t[i]), p=int(p[i]),
                                                      label=int(labels[i]) if labels is not None
                                                      else 0)


def count_windows(t: np.ndarray, labels: np.ndarray | None, p: np.ndarray, *,
                  window_us: int = DEFAULT_WINDOW_US, origin_us: int | None = None,
                  step_us: int | None = None, end_us: int | None = None,
                  empty_run_listed: int = EMPTY_RUN_LISTED) -> WindowCounts:
    """All windows of a whole recording in one call (push + optional advance + flush).

    ``end_us`` (exclusive) extends the windows to the end of a recording whose last events
    came earlier; by default the last window is the one holding the last event.
    """
    wc = WindowCounter(window_us, origin_us, step_us, empty_run_listed=empty_run_listed)
    parts = [wc.push(t, labels, p)]
    if end_us is not None:
        parts.append(wc.advance_to(end_us))
    parts.append(wc.flush())
    return WindowCounts.concatenate(parts)
