"""Plain-Python twin of the window counting kernel (tests only; slow and obviously correct)."""

from __future__ import annotations


def naive_windows(t, labels, p, *, window_us, step_us, origin_us, horizon_us, flush_until_us=None):
    """Windows ``[origin + k*step, origin + k*step + window)`` counted by brute force.

    Reported windows: those ending at or before ``horizon_us`` (complete), and, when
    ``flush_until_us`` is given, also those starting before it (the flush of an offline stream).
    Returns a list of tuples ``(start, raw, edge, corner, on, off)``.
    """
    rows = []
    k = 0
    while True:
        start = origin_us + k * step_us
        end = start + window_us
        complete = end <= horizon_us
        flushed = flush_until_us is not None and start < flush_until_us
        if not (complete or flushed):
            break
        raw = edge = corner = on = off = 0
        for i in range(len(t)):
            if start <= t[i] < end:
                raw += 1
                if labels is not None and labels[i] == 1:
                    edge += 1
                if labels is not None and labels[i] == 2:
                    corner += 1
                if p[i] == 1:
                    on += 1
                else:
                    off += 1
        rows.append((start, raw, edge, corner, on, off))
        k += 1
    return rows


def naive_listed(rows, keep_run, run0=0):
    """The rows a compact listing keeps: every non-empty window and the first ``keep_run``
    windows of each run of empty ones (``run0`` empty windows came just before)."""
    out, run = [], run0
    for row in rows:
        if row[1]:
            out.append(row)
            run = 0
        else:
            if run < keep_run:
                out.append(row)
            run += 1
    return out
