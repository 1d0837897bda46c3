"""Operations on event arrays: time slices, concatenation, time windows, polarity, count images.

All functions take structured arrays of :data:`evslip.core.EVENT_DTYPE` (sorted by ``t``)
and, where it makes sense, :class:`evslip.core.EventArray` (the result is then an
``EventArray`` on the same geometry); those that take one array take a recording's path too
(read whole by :func:`~evslip.events.source.as_events`). Nothing is written into the inputs;
results may be views of them.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import overload

import numpy as np

from evslip.core import EVENT_DTYPE, EventArray, SensorGeometry, empty_events
from evslip.events.source import as_events

_POLARITY = {"on": 1, "off": 0, 1: 1, 0: 0}  # True and False hash as 1 and 0


def _array(events: np.ndarray | EventArray) -> np.ndarray:
    arr = events.events if isinstance(events, EventArray) else events
    if not isinstance(arr, np.ndarray) or arr.dtype != EVENT_DTYPE:
        raise TypeError(f"expected an event array of {EVENT_DTYPE} or an EventArray, got "
                        f"{getattr(arr, 'dtype', type(arr).__name__)}")
    return arr


@overload
def slice_time(events: EventArray, t_start_us: int | None = ..., t_end_us: int | None = ...) -> EventArray: ...
@overload
def slice_time(events: np.ndarray, t_start_us: int | None = ..., t_end_us: int | None = ...) -> np.ndarray: ...
def slice_time(events, t_start_us=None, t_end_us=None):
    """Events with ``t_start_us <= t < t_end_us`` (half-open; ``None`` = unbounded), as a view.

    Examples
    --------
    >>> from evslip.core import make_events
    >>> ev = make_events([10, 20, 30, 40], [0] * 4, [0] * 4, [1] * 4)
    >>> slice_time(ev, 20, 40)["t"].tolist()
    [20, 30]
    """
    events = as_events(events)
    if isinstance(events, EventArray):
        return events.slice_time(t_start_us, t_end_us)
    arr = _array(events)
    t = arr["t"]
    i0 = 0 if t_start_us is None else int(np.searchsorted(t, t_start_us, side="left"))
    i1 = arr.shape[0] if t_end_us is None else int(np.searchsorted(t, t_end_us, side="left"))
    return arr[i0:max(i0, i1)]


def concatenate(parts: Iterable[np.ndarray | EventArray]) -> np.ndarray | EventArray:
    """Join chunks in order into one array; they must stay sorted across their boundaries.

    Returns an :class:`EventArray` if the parts are ``EventArray`` (of one geometry), else an
    event array. An empty sequence gives an empty event array.

    Raises
    ------
    ValueError
        A part starts before the previous one ends, or geometries differ.
    """
    parts = list(parts)
    if not parts:
        return empty_events(0)
    arrays = [_array(p) for p in parts]
    last = None
    for i, a in enumerate(arrays):
        if a.shape[0] == 0:
            continue
        if last is not None and int(a["t"][0]) < last:
            raise ValueError(f"part {i} starts at t={int(a['t'][0])} us, before the previous part "
                             f"ends (t={last} us)")
        last = int(a["t"][-1])
    if all(isinstance(p, EventArray) for p in parts):
        return EventArray.concatenate(parts)
    if any(isinstance(p, EventArray) for p in parts):
        raise TypeError("concatenate: mix of EventArray and plain arrays")
    return np.concatenate(arrays) if len(arrays) > 1 else arrays[0]


def select_polarity(events: np.ndarray | EventArray, polarity: int | str) -> np.ndarray | EventArray:
    """Only the ON (``1``/``"on"``) or OFF (``0``/``"off"``) events (a copy).

    >>> from evslip.core import make_events
    >>> select_polarity(make_events([1, 2, 3], [0] * 3, [0] * 3, [1, 0, 1]), "on")["t"].tolist()
    [1, 3]
    """
    if polarity not in _POLARITY:
        raise ValueError(f"polarity must be 1/'on' or 0/'off', got {polarity!r}")
    events = as_events(events)
    arr = _array(events)
    out = arr[arr["p"] == _POLARITY[polarity]]
    if isinstance(events, EventArray):
        return EventArray(out, events.geometry, events.metadata, validate=False)
    return out


@dataclass(frozen=True)
class TimeWindow:
    """The events of one half-open window ``[start_us, end_us)`` (possibly none)."""

    start_us: int
    end_us: int
    events: np.ndarray


class TimeWindowRechunker:
    """Cut a chunked event stream into consecutive windows of ``window_us``, whatever the chunks.

    Windows are half-open, ``[origin_us + k * window_us, origin_us + (k + 1) * window_us)``,
    emitted in order and also when empty (silence matters for slip). A window is complete when
    an event at or after its end arrives, or on :meth:`advance_to` past its end; the state
    (window start and the events of the open window) survives between calls, so the windows
    never depend on how the input is chunked.

    Parameters
    ----------
    window_us:
        Window length in microseconds (> 0).
    origin_us:
        Start of the first window; default: the time of the first event.
    """

    def __init__(self, window_us: int, origin_us: int | None = None) -> None:
        if int(window_us) <= 0:
            raise ValueError(f"window_us must be positive, got {window_us}")
        self.window_us = int(window_us)
        self.origin_us = None if origin_us is None else int(origin_us)
        self._start: int | None = self.origin_us
        self._pending: list[np.ndarray] = []
        self._last_t: int | None = None

    def _emit(self) -> TimeWindow:
        ev = (self._pending[0] if len(self._pending) == 1 else
              np.concatenate(self._pending) if self._pending else empty_events(0))
        window = TimeWindow(self._start, self._start + self.window_us, ev)
        self._pending = []
        self._start += self.window_us
        return window

    def push(self, chunk: np.ndarray) -> list[TimeWindow]:
        """Add a chunk (sorted, after the previous ones); return the windows it completes."""
        chunk = _array(chunk)
        if chunk.shape[0] == 0:
            return []
        t = chunk["t"]
        if (self._last_t is not None and int(t[0]) < self._last_t) or (np.diff(t) < 0).any():
            raise ValueError("TimeWindowRechunker.push: events are not sorted")
        if self._start is None:
            self._start = int(t[0])
            self.origin_us = self._start
        if int(t[0]) < self._start:
            raise ValueError(f"event at t={int(t[0])} us before the window origin {self._start} us")
        self._last_t = int(t[-1])
        out = []
        while chunk.shape[0]:
            end = self._start + self.window_us
            i = int(np.searchsorted(chunk["t"], end, side="left"))
            if i == chunk.shape[0]:
                self._pending.append(chunk)
                break
            if i:
                self._pending.append(chunk[:i])
            chunk = chunk[i:]
            # skip straight over a long silence: the empty windows are still emitted
            out.append(self._emit())
            while int(chunk["t"][0]) >= self._start + self.window_us:
                out.append(self._emit())
        return out

    def advance_to(self, t_us: int) -> list[TimeWindow]:
        """Declare that no event before ``t_us`` will come; return the windows that closes."""
        if self._start is None:
            return []
        if self._last_t is not None and t_us < self._last_t:
            raise ValueError(f"advance_to({t_us}) goes back before the last event ({self._last_t})")
        out = []
        while self._start + self.window_us <= t_us:
            out.append(self._emit())
        return out

    def flush(self) -> list[TimeWindow]:
        """The open window, if it holds any event (it ends after the last event)."""
        if self._start is None or not self._pending:
            return []
        return [self._emit()]


def rechunk_by_time(chunks: Iterable[np.ndarray | EventArray], window_us: int, *,
                    origin_us: int | None = None, include_last: bool = True) -> Iterator[TimeWindow]:
    """Re-cut a stream of chunks into consecutive :class:`TimeWindow` s of ``window_us``.

    ``include_last`` also yields the final, possibly partial window holding the last events.

    Examples
    --------
    >>> from evslip.core import make_events
    >>> ev = make_events([0, 5, 12, 31], [0] * 4, [0] * 4, [1] * 4)
    >>> [(w.start_us, len(w.events)) for w in rechunk_by_time([ev[:1], ev[1:]], 10)]
    [(0, 2), (10, 1), (20, 0), (30, 1)]
    """
    rechunker = TimeWindowRechunker(window_us, origin_us)
    for chunk in chunks:
        yield from rechunker.push(_array(chunk))
    if include_last:
        yield from rechunker.flush()


def event_frame(events: np.ndarray | EventArray, geometry: SensorGeometry | None = None, *,
                polarity: int | str | None = None, signed: bool = False,
                dtype: np.dtype | type = np.int32) -> np.ndarray:
    """Count events per pixel: an image of shape ``(height, width)`` indexed ``[y, x]``.

    Parameters
    ----------
    events:
        Event array or :class:`EventArray` (whose geometry is used when ``geometry`` is None).
    geometry:
        Sensor size.
    polarity:
        Count only ON (``1``/``"on"``) or OFF (``0``/``"off"``) events; default all.
    signed:
        ON counts +1 and OFF counts -1 (``polarity`` must then be None).
    dtype:
        Integer dtype of the image.

    Examples
    --------
    >>> from evslip.core import make_events, SensorGeometry
    >>> ev = make_events([1, 2, 3], [2, 2, 0], [1, 1, 0], [1, 0, 1])
    >>> event_frame(ev, SensorGeometry(3, 2)).tolist()
    [[1, 0, 0], [0, 0, 2]]
    >>> event_frame(ev, SensorGeometry(3, 2), signed=True).tolist()
    [[1, 0, 0], [0, 0, 0]]
    """
    events = as_events(events)
    if geometry is None:
        if not isinstance(events, EventArray):
            raise ValueError("event_frame needs a geometry for a plain event array")
        geometry = events.geometry
    arr = _array(events)
    if signed and polarity is not None:
        raise ValueError("signed=True counts both polarities; leave polarity=None")
    if polarity is not None:
        if polarity not in _POLARITY:
            raise ValueError(f"polarity must be 1/'on' or 0/'off', got {polarity!r}")
        arr = arr[arr["p"] == _POLARITY[polarity]]
    x = arr["x"].astype(np.intp)
    y = arr["y"].astype(np.intp)
    if arr.shape[0] and (x.max() >= geometry.width or y.max() >= geometry.height):
        raise ValueError(f"events outside the {geometry} sensor")
    flat = y * geometry.width + x
    weights = None
    if signed:
        weights = np.where(arr["p"] == 1, 1.0, -1.0)
    counts = np.bincount(flat, weights=weights, minlength=geometry.num_pixels)
    return counts.astype(dtype).reshape(geometry.shape)
