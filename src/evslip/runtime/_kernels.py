"""numba kernels of the runtime (each has a plain twin in ``tests/runtime/naive_runtime.py``)."""

from __future__ import annotations

from numba import njit

#: ``check_chunk`` reasons
OK, BACKWARDS, OUTSIDE, BAD_POLARITY = 0, 1, 2, 3


@njit(cache=True)
def check_chunk(events, floor, width, height):  # pragma: no cover - compiled
    """First event of a chunk (a record array of ``EVENT_DTYPE``, read in place: no field
    views) that breaks the runtime's acceptance rules, in one pass.

    An event is accepted when ``t`` is not before ``floor`` nor before the events accepted before
    it, ``x < width``, ``y < height`` and ``p`` is 0 or 1. Returns ``(index, reason, newest)``
    of the first rejected event, or ``(-1, OK, newest)`` with ``newest`` the newest time accepted
    (``floor`` for an empty chunk).
    """
    last = floor
    for i in range(events.shape[0]):
        e = events[i]
        ti = e.t
        if ti < last:
            return i, BACKWARDS, last
        if e.x >= width or e.y >= height:
            return i, OUTSIDE, last
        if e.p != 0 and e.p != 1:
            return i, BAD_POLARITY, last
        last = ti
    return -1, OK, last


@njit(cache=True)
def accept_mask(t, x, y, p, floor, width, height, keep):  # pragma: no cover - compiled
    """Fill ``keep`` (bool) with the events accepted by :func:`check_chunk`'s rules, dropping
    the rejected ones and going on (an event is compared with the newest *accepted* one).
    Returns the newest accepted time (``floor`` when none)."""
    last = floor
    for i in range(t.shape[0]):
        ok = t[i] >= last and x[i] < width and y[i] < height and (p[i] == 0 or p[i] == 1)
        keep[i] = ok
        if ok:
            last = t[i]
    return last
