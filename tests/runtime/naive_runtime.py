"""Plain Python twins of :mod:`evslip.runtime._kernels` (used only by the tests)."""

from __future__ import annotations


def naive_check_chunk(events, floor, width, height):
    newest = floor
    for i, (t, x, y, p) in enumerate(events.tolist()):
        if t < newest:
            return i, 1, newest
        if x >= width or y >= height:
            return i, 2, newest
        if p not in (0, 1):
            return i, 3, newest
        newest = t
    return -1, 0, newest


def naive_accept_mask(t, x, y, p, floor, width, height):
    keep, newest = [], floor
    for i in range(len(t)):
        ok = t[i] >= newest and x[i] < width and y[i] < height and p[i] in (0, 1)
        keep.append(ok)
        if ok:
            newest = t[i]
    return keep, newest
