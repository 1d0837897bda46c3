"""Q_sm (paper Section VI) from the marker's corner points: clusters, frames, tracking, truth.

Synthetic event frames of a square marker: each corner makes a small cluster of corner events;
a moving marker makes many more on its trailing edge (and its trailing corners) than on its
leading one (the bias of the old event centroid: ``test_qsm_bias.py``).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from evslip.core import make_events
from evslip.experiments.slip_metric import (
    QsmParams,
    _components,
    corner_points,
    end_frame,
    match_corners,
    slip_metric,
    start_frame,
    track_marker,
    true_displacement,
)
from evslip.sim.truth import TRUTH_DTYPE

SIDE = 40  # px


def _square(cx: float, cy: float, side: float = SIDE) -> np.ndarray:
    h = side / 2
    return np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])


def _events(points, counts, t0: int, t1: int, rng, size=(240, 180)) -> tuple:
    """``counts[i]`` corner events within 1 px of ``points[i]``, in the last 1.5 ms of
    ``[t0, t1)`` (the end of a motion); events off the sensor are dropped."""
    xs, ys = [], []
    for (u, v), n in zip(points, counts, strict=True):
        xs.append(np.round(u) + rng.integers(-1, 2, n))
        ys.append(np.round(v) + rng.integers(-1, 2, n))
    x = np.concatenate(xs).astype(int)
    y = np.concatenate(ys).astype(int)
    keep = (x >= 0) & (x < size[0]) & (y >= 0) & (y < size[1])
    x, y = x[keep], y[keep]
    t = np.sort(rng.integers(max(t0, t1 - 1_500), t1, x.size))
    return t, x, y


def _moving_frame(cx, cy, vy_sign, t0, rng, t1=None):
    """The tail of a vertical motion: trailing corners and the trailing edge hold most of the
    corner events (``vy_sign`` +1: moving down, the top edge trails)."""
    c = _square(cx, cy)
    trail = [0, 1] if vy_sign > 0 else [2, 3]
    counts = [25 if i in trail else 4 for i in range(4)]
    ey = c[trail[0], 1]
    edge = [(c[0, 0] + dx, ey) for dx in (6, 12, 18, 24, 30, 36)]  # single events along it
    clump = [(c[0, 0] + SIDE / 2, ey)]                              # and one clump mid-edge
    return _events(list(c) + edge + clump, counts + [2] * 6 + [4], t0, t1 or t0 + 20_000, rng)


def _stack(*parts) -> tuple[np.ndarray, np.ndarray]:
    t = np.concatenate([p[0] for p in parts])
    x = np.concatenate([p[1] for p in parts])
    y = np.concatenate([p[2] for p in parts])
    o = np.argsort(t, kind="stable")
    ev = make_events(t[o], x[o], y[o], np.ones(t.size, int))
    return ev, np.full(t.size, 2, np.int8)


def test_corner_points_weight_clusters_not_events():
    rng = np.random.default_rng(1)
    t, x, y = _moving_frame(60, 60, +1, 0, rng)
    ev, lab = _stack((t, x, y))
    cp = corner_points(ev, lab, 0, 20_000)
    assert len(cp) == 4  # the single edge events and the mid-edge clump are no corner points
    assert np.allclose(cp.xy_px.mean(axis=0), [60.5, 60.5], atol=0.5)
    n = sorted(cp.n.tolist())
    assert n[:2] == [4, 4] and n[2] >= 25


def test_a_frame_missing_a_corner_is_rejected():
    rng = np.random.default_rng(2)
    c = _square(80, 80)
    full = _events(c, [6, 6, 6, 6], 0, 20_000, rng)
    three = _events(c[:3], [6, 6, 6], 20_000, 40_000, rng)      # the bottom-left corner unseen
    later = _events(c + [0, -5], [6, 6, 6, 6], 100_000, 120_000, rng)
    ev, lab = _stack(full, three, later)
    m = slip_metric(ev, lab, (20_000, 40_000), (100_000, 120_000), n_corners=4)
    assert m.qsm_mm is None and math.isnan(m.qsm_px) and "3 corner points" in m.reason
    # the search skips the incomplete frame and takes the last complete one before it
    assert start_frame(ev, lab, 0, 60_000, n_corners=4) == (0, 20_000)
    assert start_frame(ev, lab, 20_000, 60_000, n_corners=4) is None
    ok = slip_metric(ev, lab, (0, 20_000), (100_000, 120_000), n_corners=4, mm_per_pixel=0.1)
    assert abs(ok.qsm_px - 5.0) < 0.6 and ok.corners_used == (0, 1, 2, 3)


def test_an_end_frame_missing_a_visible_corner_is_rejected():
    rng = np.random.default_rng(3)
    c = _square(80, 80)
    ev, lab = _stack(_events(c, [6] * 4, 0, 20_000, rng),
                     _events(c + [0, -4], [6] * 4, 60_000, 80_000, rng),
                     _events((c + [0, -6])[:3], [6] * 3, 100_000, 120_000, rng))
    m = slip_metric(ev, lab, (0, 20_000), (100_000, 120_000), sensor_size=(240, 180))
    assert m.qsm_mm is None and "every corner" in m.reason
    assert end_frame(ev, lab, (0, 20_000), 120_000, sensor_size=(240, 180)) == (60_000, 80_000)


def test_a_marker_sliding_out_of_view_is_measured_on_the_corners_left():
    """Start: the whole square; then it slides up 30 px in 2 px steps, so that its top corners
    leave a 80 px high sensor; the side edges meet the border where they look like corners.
    The end frame shows the two bottom corners - exactly where the top ones were at the start,
    so only the tracking tells which corners they are."""
    rng = np.random.default_rng(4)
    size = (100, 80)
    parts = [_events(_square(50, 45, 30), [8] * 4, 0, 20_000, rng, size)]
    for k in range(1, 16):  # one 2 px step per 5 ms
        parts.append(_events(_square(50, 45 - 2 * k, 30), [3] * 4, 20_000 + 5_000 * k,
                             25_000 + 5_000 * k, rng, size))
    end = _square(50, 15, 30)
    border = [(35, 1), (65, 1)]  # the side edges crossing the top border
    parts.append(_events(list(end) + border, [8] * 4 + [6, 6], 200_000, 220_000, rng, size))
    ev, lab = _stack(*parts)
    p = QsmParams()
    fr = end_frame(ev, lab, (0, 20_000), 220_000, sensor_size=size, params=p)
    assert fr == (200_000, 220_000)
    m = slip_metric(ev, lab, (0, 20_000), fr, n_corners=4, sensor_size=size, mm_per_pixel=0.1)
    assert m.corners_used == (2, 3)  # the bottom corners, sorted by y then x at the start
    assert abs(m.qsm_px - 30.0) < 0.5
    assert abs(m.centre_px[1][1] - 15.5) < 0.5
    # matching the two frames without the tracking would see no motion at all
    cp0 = corner_points(ev, lab, 0, 20_000)
    cp1 = corner_points(ev, lab, *fr).inside(size, p.border_px)
    assert np.allclose(cp1.xy_px, cp0.xy_px[:2], atol=1.5)
    assert match_corners(cp1, cp0.xy_px[:2], sensor_size=size) == {0: 0, 1: 1}


def test_tracking_follows_a_square_in_small_steps():
    rng = np.random.default_rng(5)
    parts = [_events(_square(100 + 1.5 * k, 90 + 0.5 * k), [3] * 4, 5_000 * k, 5_000 * k + 4_000,
                     rng) for k in range(40)]
    ev, lab = _stack(*parts)
    c0 = corner_points(ev, lab, 0, 5_000, min_events=2)
    tr = track_marker(ev, lab, c0.xy_px, 0, 200_000)
    assert np.allclose(tr.at(200_000), [1.5 * 39, 0.5 * 39], atol=1.0)
    assert np.allclose(tr.at(0), [0, 0])


def test_frames_are_chosen_around_the_motion():
    rng = np.random.default_rng(6)
    c = _square(90, 90)
    noise = (np.sort(rng.integers(0, 400_000, 30)), rng.integers(0, 240, 30),
             rng.integers(0, 180, 30))
    ev, lab = _stack(_events(c, [5] * 4, 40_000, 60_000, rng),
                     _events(c + [0, 3], [5] * 4, 60_000, 80_000, rng),
                     _events(c + [0, 10], [5] * 4, 300_000, 320_000, rng), noise)
    s = start_frame(ev, lab, 0, 200_000, n_corners=4)
    assert s == (60_000, 80_000)  # the last complete frame before the grasp is established
    assert start_frame(ev, lab, 0, 200_000, n_corners=4, last=False) == (40_000, 60_000)
    assert end_frame(ev, lab, s, 400_000) == (300_000, 320_000)
    m = slip_metric(ev, lab, s, (300_000, 320_000), n_corners=4)
    assert abs(m.qsm_px - 7.0) < 0.3


def test_a_corner_point_is_where_the_corner_came_to_rest():
    """A corner streaking 12 px down over a frame, its events spread evenly over the path:
    the corner point is at the end of the streak, the plain mean halfway."""
    k = np.arange(60)
    t = 20_000 + k * 300                        # 18 ms of motion, then rest
    y = np.round(50 + 12 * k / 59).astype(int)
    ev = make_events(t, np.full(60, 70), y, np.ones(60, int))
    lab = np.full(60, 2, np.int8)
    cp = corner_points(ev, lab, 20_000, 40_000)
    assert len(cp) == 1 and abs(cp.xy_px[0, 1] - 62.5) < 1.0
    mean = corner_points(ev, lab, 20_000, 40_000, params=QsmParams(tail_us=0))
    assert abs(mean.xy_px[0, 1] - 56.5) < 0.5


def test_true_displacement_at_the_frame_ends_or_their_means():
    rows = np.zeros(6, TRUTH_DTYPE)
    rows["t"] = [0, 10, 20, 100, 110, 120]
    rows["x_mm"] = [0.0, 1.0, 9.0, 3.0, 4.0, 9.0]
    rows["y_mm"] = [0.0, 2.0, 9.0, 4.0, 6.0, 9.0]
    end = true_displacement(rows, (0, 20), (100, 120))          # rows at t = 10 and 110
    assert end["start_mm"] == (1.0, 2.0) and end["distance_mm"] == 5.0
    mean = true_displacement(rows, (0, 20), (100, 120), at="mean")
    assert mean["start_mm"] == (0.5, 1.0) and mean["end_mm"] == (3.5, 5.0)
    assert math.isnan(true_displacement(rows, (30, 40), (100, 120))["distance_mm"])
    with pytest.raises(ValueError):
        true_displacement(rows, (0, 20), (100, 120), at="middle")


def test_empty_frames_give_nan():
    ev = make_events([10, 20], [1, 2], [1, 2], [1, 1])
    lab = np.array([1, 1], np.int8)
    assert len(corner_points(ev, lab, 0, 100)) == 0
    m = slip_metric(ev, lab, (0, 50), (50, 100))
    assert m.qsm_mm is None and math.isnan(m.qsm_px) and m.reason
    assert m.to_json()["qsm_px"] is None


def _naive_components(x, y, link):
    """Breadth-first single linkage: the obviously-correct twin of ``_components``."""
    n = len(x)
    lab = [-1] * n
    for s in range(n):
        if lab[s] >= 0:
            continue
        lab[s] = s
        todo = [s]
        while todo:
            i = todo.pop()
            for j in range(n):
                if lab[j] < 0 and max(abs(int(x[i]) - int(x[j])), abs(int(y[i]) - int(y[j]))) <= link:
                    lab[j] = s
                    todo.append(j)
    return lab


@pytest.mark.parametrize("seed", range(6))
def test_components_equal_breadth_first_single_linkage(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 120))
    x = rng.integers(0, 60, n).astype(np.uint16)
    y = rng.integers(0, 40, n).astype(np.uint16)
    link = int(rng.integers(1, 5))
    got = _components(x, y, link)
    want = np.array(_naive_components(x, y, link))
    # same partition: equal labels exactly where the twin's are equal
    assert np.array_equal(got[:, None] == got[None, :], want[:, None] == want[None, :])


def test_marker_corner_count_from_the_scenario():
    from evslip.experiments.suppression import marker_corner_count

    def sc(shape):
        return SimpleNamespace(marker_shape=shape, marker_size_mm=12.0)

    assert marker_corner_count(sc("square")) == 4
    assert marker_corner_count(sc("rectangle")) == 4
    assert marker_corner_count(sc("triangle")) == 3
    assert marker_corner_count(sc("circle")) is None
    assert marker_corner_count(sc("texture")) is None


def test_true_displacement_from_truth_rows():
    rows = np.zeros(4, TRUTH_DTYPE)
    rows["t"] = [0, 10, 100, 110]
    rows["x_mm"] = [1.0, 1.0, 4.0, 4.0]
    rows["y_mm"] = [2.0, 2.0, 6.0, 6.0]
    d = true_displacement(rows, (0, 20), (100, 120))
    assert d["distance_mm"] == 5.0
