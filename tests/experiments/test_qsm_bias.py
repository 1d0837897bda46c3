"""Q_sm is not biased by the edge that moves (issue 14).

While the marker moves, most corner-labelled events come from its trailing edge and corners:
the centroid of all the corner events of a frame is pulled towards that edge (by up to half the
marker side), the centroid of the marker's corner points is not. Only ``slip_metric`` with its
original arguments is used, so this test runs against the old event-centroid code too, and
fails there.
"""

from __future__ import annotations

import math

import numpy as np

from evslip.core import make_events
from evslip.experiments.slip_metric import slip_metric

SIDE = 40  # px


def _frame(cx, cy, moving_down: bool, t0: int, rng):
    """The tail of a vertical motion of a square: its trailing corners hold 25 corner events
    each, the leading ones 4, the trailing edge a few single events and one clump."""
    h = SIDE / 2
    corners = [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]
    trail = (0, 1) if moving_down else (2, 3)
    ey = corners[trail[0]][1]
    pts = corners + [(cx - h + d, ey) for d in (6, 12, 18, 24, 30, 36)] + [(cx, ey)]
    counts = [25 if i in trail else 4 for i in range(4)] + [2] * 6 + [4]
    x = np.concatenate([np.round(u) + rng.integers(-1, 2, n)
                        for (u, _), n in zip(pts, counts, strict=True)])
    y = np.concatenate([np.round(v) + rng.integers(-1, 2, n)
                        for (_, v), n in zip(pts, counts, strict=True)])
    t = np.sort(rng.integers(t0 + 18_500, t0 + 20_000, x.size))  # the frame's last 1.5 ms
    return t, x.astype(int), y.astype(int)


def test_trailing_edge_excess_biases_the_event_centroid_not_q_sm():
    rng = np.random.default_rng(7)
    # after the grasp the marker slid down and came to rest at (80, 90); before the release it
    # had been pushed up and right to (82, 80): true displacement hypot(2, -10) = 10.2 px
    parts = [_frame(80, 90, True, 0, rng), _frame(82, 80, False, 100_000, rng)]
    t, x, y = (np.concatenate(c) for c in zip(*parts, strict=True))
    o = np.argsort(t, kind="stable")
    ev = make_events(t[o], x[o], y[o], np.ones(t.size, int))
    lab = np.full(t.size, 2, np.int8)
    a, b = (0, 20_000), (100_000, 120_000)
    true_px = math.hypot(2, -10)

    def event_centroid(fr):
        sel = (ev["t"] >= fr[0]) & (ev["t"] < fr[1])
        return float(ev["x"][sel].mean()), float(ev["y"][sel].mean())

    (sx, sy), (fx, fy) = event_centroid(a), event_centroid(b)
    assert sy < 90 - 0.25 * SIDE and fy > 80 + 0.25 * SIDE  # pulled to the trailing edges
    assert abs(math.hypot(fx - sx, fy - sy) - true_px) > 0.15 * SIDE

    m = slip_metric(ev, lab, a, b, mm_per_pixel=0.117)
    assert abs(m.qsm_px - true_px) < 0.5
    assert abs(m.qsm_mm - 0.117 * m.qsm_px) < 1e-12
    # the start centroid is the square's centre (pixel (80, 90) spans 80..81, 90..91)
    assert math.hypot(m.start.x_px - 80.5, m.start.y_px - 90.5) < 0.5
