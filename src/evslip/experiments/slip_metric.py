"""The slip metric Q_sm of the paper (Section VI), from the marker's corner points.

The paper: "Two event-based frames are captured that holds the movement of the marker after the
initial grasp and completion of manipulation task. In both event frames, the centroid of the
marker ``M^c = (sum x_i / n, sum y_i / n)`` is computed from a set of ``n`` detected corner
points", and ``Q_sm = d(M_s^c, M_f^c)``, the Euclidean distance between the centroid after the
initial grasp and the one before the release. Reported in pixels and, through the camera model's
``mm_per_pixel``, in millimetres.

What is chosen, and why
-----------------------
*A corner point is a cluster of corner events, not an event.* The centroid of all the corner
events of a frame is biased by up to half the marker side: the marker is seen only while it
moves, and then most corner-labelled events come from whichever edge moves (one end frame of the
suppression experiment held 52 corner events, all on the trailing edge, 6 mm from the true
centre). Here the corner events of a frame are clustered (single linkage, :func:`corner_points`)
and each cluster of at least ``min_events`` events that does not lie on the line between two
others (a clump along a moving edge; the marker is convex) is one corner point, weighted equally
whatever its number of events: the edge that moves no longer pulls the centroid.

*A corner point is where its corner was when the frame's motion ended.* The marker makes events
only while it moves, so the frames "that hold the movement of the marker" are the ends of
motions (the adjustment after the grasp, the last slip before the release), and the pose to
measure is the one the marker came to rest in. A corner point sits at the mean of its cluster's
events within ``tail_us`` of the cluster's latest event, not at the mean over the frame (that is
the corner's position weighted by its event rate over a motion of up to 13 px per 20 ms frame
here). The truth beside it (:func:`true_displacement`) is the marker's position at the end of
each frame.

*A frame is accepted only when every corner that can be seen is seen.* The start frame must
show all ``n_corners`` corner points of the marker (the count comes from the marker's shape,
e.g. 4 for a square; nothing else of the shape is used): the last such frame before the grasp
is established. The marker may slide partly out of the image (a 12 mm marker is 103 of the
sensor's 180 px rows: a slip of 1 mm from an off-centre grasp takes two corners out), so the
end frame must show every corner whose position, predicted from the start frame, lies inside
the sensor (and at least one): the last such frame before the release.

*Both centroids are taken over the same corner points.* The prediction comes from a rigid
translation of the start frame's corner points tracked through the corner events in between
(:func:`track_marker`, steps of ``track_us``: the marker moves far less than the corner spacing
per step, so each corner keeps its identity even when the marker travels more than half its
side, where nearest-corner matching of the two frames alone is ambiguous). The tracking only
labels the end frame's corner points; Q_sm itself is the distance between the centroid of the
matched corner points in the start frame and that of the same corner points in the end frame,
the paper's ``M^c`` over those points. With every corner seen in both frames this is exactly
the paper's centroid with one weight per corner point; with a subset it is the displacement of
a rigid point set, i.e. of the marker centre, as long as the marker does not rotate (an error of
``theta * r``: ``r`` the distance of the subset's centroid from the marker centre).

Limits: a motion after the end frame that makes no frame with every visible corner (a slow
creep: few corner events) is not measured; a corner point is located to a fraction of a pixel
(its last ``tail_us`` of events still move, and e-Harris fires about 1 px inside the marker's
corners - the same offset in both frames, it cancels); rotation is not modelled.

Coordinates are continuous image coordinates: the event at pixel ``(x, y)`` sits at
``(x + 0.5, y + 0.5)``, as :meth:`evslip.sim.camera.PinholeCamera.project` has it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from evslip.errors import ConfigError

CORNER_LABEL = 2  # evslip.features.CORNER; kept literal so this module needs no detector


@dataclass(frozen=True)
class QsmParams:
    """Parameters of the corner-point Q_sm (see the module docstring).

    frame_us:
        Length of an event frame (the paper does not state it).
    link_px:
        Single-linkage distance (Chebyshev, px) of the corner-event clustering.
    min_events:
        Corner events a cluster needs to be a corner point of a frame.
    track_us, track_px, track_min_events:
        Step, search radius and cluster size of :func:`track_marker`: a corner point of a step
        within ``track_px`` of a predicted corner moves the marker; the marker must move less
        than ``track_px`` per step (15 px per 5 ms: 0.35 m/s at 0.117 mm/px).
    match_px:
        Distance within which an end-frame corner point matches a predicted corner.
    border_px:
        Corner points and predicted corners nearer the sensor's border are neither required nor
        used (e-Harris scores no event within its radius of the border, and the marker's edges
        crossing the border look like corners).
    tail_us:
        A corner point is the mean of its cluster's events within ``tail_us`` of the cluster's
        latest one: where the corner came to rest (0: the mean over the whole frame).
    """

    frame_us: int = 20_000
    link_px: int = 3
    min_events: int = 3
    track_us: int = 5_000
    track_px: float = 15.0
    track_min_events: int = 2
    match_px: float = 10.0
    border_px: int = 8
    tail_us: int = 2_000

    def __post_init__(self) -> None:
        if self.frame_us <= 0 or self.track_us <= 0:
            raise ConfigError("frame_us and track_us must be > 0")
        if self.link_px < 1 or self.min_events < 1 or self.track_min_events < 1:
            raise ConfigError("link_px, min_events and track_min_events must be >= 1")
        if not (self.track_px > 0 and self.match_px > 0 and self.border_px >= 0
                and self.tail_us >= 0):
            raise ConfigError("track_px and match_px must be > 0, border_px and tail_us >= 0")


DEFAULT_PARAMS = QsmParams()


@dataclass(frozen=True)
class CornerPoints:
    """The corner points of one event frame ``[t_start_us, t_end_us)``.

    ``xy_px`` (k, 2): cluster means in continuous image coordinates; ``n`` (k,): events per
    cluster. Sorted by y, then x.
    """

    xy_px: np.ndarray
    n: np.ndarray
    t_start_us: int
    t_end_us: int

    def __len__(self) -> int:
        return int(self.n.size)

    def inside(self, sensor_size: tuple[int, int] | None, border_px: float) -> CornerPoints:
        """The points at least ``border_px`` from the border of a ``(width, height)`` sensor."""
        if sensor_size is None or len(self) == 0:
            return self
        keep = _inside(self.xy_px, sensor_size, border_px)
        return CornerPoints(self.xy_px[keep], self.n[keep], self.t_start_us, self.t_end_us)


def _inside(xy: np.ndarray, sensor_size: tuple[int, int] | None, border_px: float) -> np.ndarray:
    if sensor_size is None:
        return np.ones(len(xy), bool)
    w, h = sensor_size
    b = float(border_px)
    return (xy[:, 0] >= b) & (xy[:, 0] <= w - b) & (xy[:, 1] >= b) & (xy[:, 1] <= h - b)


def _components(x: np.ndarray, y: np.ndarray, link: int) -> np.ndarray:
    """Single-linkage component of each integer point (Chebyshev distance <= ``link``).

    Min-label propagation on the occupancy image of the points' bounding box (memory bounded by
    the box, not by the number of events), with pointer jumping; returns a label per point.
    """
    x0, y0 = int(x.min()), int(y.min())
    w, h = int(x.max()) - x0 + 1, int(y.max()) - y0 + 1
    flat = (y.astype(np.int64) - y0) * w + (x.astype(np.int64) - x0)
    big = w * h
    lab = np.full(big, big, np.int64)
    lab[flat] = flat
    lab = lab.reshape(h, w)
    occ = lab < big
    while True:
        m = lab.copy()
        for d in range(1, min(link, w - 1) + 1):  # min over the row window ...
            np.minimum(m[:, d:], lab[:, :-d], out=m[:, d:])
            np.minimum(m[:, :-d], lab[:, d:], out=m[:, :-d])
        new = m.copy()
        for d in range(1, min(link, h - 1) + 1):  # ... then over the column window
            np.minimum(new[d:], m[:-d], out=new[d:])
            np.minimum(new[:-d], m[d:], out=new[:-d])
        new[~occ] = big
        f = new.reshape(-1)
        on = f < big
        f[on] = f[f[on]]  # pointer jumping: a label is the index of an occupied pixel
        if np.array_equal(new, lab):
            return lab.reshape(-1)[flat]
        lab = new


def corner_points(events: np.ndarray, labels: np.ndarray, t_start_us: int, t_end_us: int, *,
                  params: QsmParams = DEFAULT_PARAMS, min_events: int | None = None,
                  label: int = CORNER_LABEL) -> CornerPoints:
    """The corner points of the frame ``[t_start_us, t_end_us)``: clusters of the events with
    ``labels == label`` (single linkage at ``params.link_px``) holding at least ``min_events``
    (default ``params.min_events``) events and not between two other clusters, each at the mean
    of its events within ``params.tail_us`` of its latest one (all of them with ``tail_us=0``).

    >>> from evslip.core import make_events
    >>> ev = make_events([0, 1, 2, 3, 4, 5, 6], [10, 11, 10, 50, 51, 50, 90],
    ...                  [10, 10, 11, 20, 20, 21, 90], [1] * 7)
    >>> cp = corner_points(ev, np.full(7, 2, np.int8), 0, 10)
    >>> cp.xy_px.round(2).tolist(), cp.n.tolist()     # the lone event is no corner point
    ([[10.83, 10.83], [50.83, 20.83]], [3, 3])
    """
    if labels.shape[0] != events.shape[0]:
        raise ValueError(f"{labels.shape[0]} labels for {events.shape[0]} events")
    k_min = params.min_events if min_events is None else int(min_events)
    i0, i1 = np.searchsorted(events["t"], [t_start_us, t_end_us], side="left")
    sel = labels[i0:i1] == label
    x = events["x"][i0:i1][sel]
    y = events["y"][i0:i1][sel]
    empty = CornerPoints(np.zeros((0, 2)), np.zeros(0, np.int64), int(t_start_us), int(t_end_us))
    if x.size == 0:
        return empty
    comp = _components(x, y, int(params.link_px))
    _, inv, counts = np.unique(comp, return_inverse=True, return_counts=True)
    w = np.ones(x.size)
    if params.tail_us > 0:  # only the cluster's events within tail_us of its latest one
        tt = events["t"][i0:i1][sel]
        last = np.full(counts.size, np.iinfo(np.int64).min)
        np.maximum.at(last, inv, tt)
        w = (tt >= last[inv] - params.tail_us).astype(np.float64)
    sw = np.bincount(inv, weights=w)
    sx = np.bincount(inv, weights=w * x)
    sy = np.bincount(inv, weights=w * y)
    keep = counts >= k_min
    if not np.any(keep):
        return empty
    n = counts[keep]
    xy = np.stack([sx[keep] / sw[keep], sy[keep] / sw[keep]], axis=1) + 0.5
    vertex = ~_between(xy, float(params.link_px))
    xy, n = xy[vertex], n[vertex]
    order = np.lexsort((xy[:, 0], xy[:, 1]))
    return CornerPoints(xy[order], n[order].astype(np.int64), int(t_start_us), int(t_end_us))


def _between(xy: np.ndarray, tol: float) -> np.ndarray:
    """Which points lie on the segment between two other points (within ``tol`` px of it,
    strictly between its ends): clumps of corner events along a moving edge, not vertices of a
    convex marker."""
    k = len(xy)
    out = np.zeros(k, bool)
    if k < 3:
        return out
    for i in range(k - 1):  # segments (i, j > i) against every point p
        a = xy[i]
        ab = xy[i + 1:] - a                        # (m, 2)
        ap = xy[None, :, :] - a                    # (1, k, 2)
        L2 = (ab ** 2).sum(axis=1)[:, None]        # (m, 1)
        u = (ap * ab[:, None, :]).sum(axis=2) / np.where(L2 > 0, L2, 1.0)
        cross = ab[:, None, 0] * ap[..., 1] - ab[:, None, 1] * ap[..., 0]
        dist = np.abs(cross) / np.sqrt(np.where(L2 > 0, L2, 1.0))
        seg_len = np.sqrt(L2)
        # strictly between the ends: more than tol from both of them along the segment
        inner = (u * seg_len > tol) & ((1.0 - u) * seg_len > tol) & (dist <= tol)
        out |= inner.any(axis=0)
    return out


@dataclass(frozen=True)
class MarkerTrack:
    """Translation of the marker's corner points since the start frame, step by step.

    ``t_us[i]``: end of step ``i`` (``t_us[0]``: where the tracking starts); ``shift_px[i]``:
    the translation after it.
    """

    t_us: np.ndarray
    shift_px: np.ndarray

    def at(self, t_us: int) -> np.ndarray:
        """The translation after the last step ending at or before ``t_us``."""
        i = int(np.searchsorted(self.t_us, t_us, side="right")) - 1
        return self.shift_px[max(i, 0)].copy()


def track_marker(events: np.ndarray, labels: np.ndarray, template_px: np.ndarray,
                 t_from_us: int, t_to_us: int, *, params: QsmParams = DEFAULT_PARAMS,
                 label: int = CORNER_LABEL) -> MarkerTrack:
    """Follow the rigid translation of the corner points ``template_px`` (k, 2) from
    ``t_from_us`` to ``t_to_us``.

    Per ``track_us`` step holding corner events: its corner points (clusters of at least
    ``track_min_events``) within ``track_px`` of their nearest predicted corner move the marker by
    their mean offset, weighted by their events. Steps without a match leave it where it is (a
    marker at rest makes no events).
    """
    template = np.asarray(template_px, dtype=np.float64).reshape(-1, 2)
    shift = np.zeros(2)
    ts, shifts = [int(t_from_us)], [shift.copy()]
    t = events["t"]
    i0, i1 = np.searchsorted(t, [t_from_us, t_to_us], side="left")
    tc = t[i0:i1][labels[i0:i1] == label]
    step = int(params.track_us)
    for k in np.unique((tc - int(t_from_us)) // step):
        a = int(t_from_us) + int(k) * step
        b = min(a + step, int(t_to_us))
        q = corner_points(events, labels, a, b, params=params,
                          min_events=params.track_min_events, label=label)
        if len(q) == 0 or template.size == 0:
            continue
        pred = template + shift
        d = np.hypot(q.xy_px[:, None, 0] - pred[None, :, 0], q.xy_px[:, None, 1] - pred[None, :, 1])
        j = d.argmin(axis=1)
        ok = d[np.arange(len(q)), j] <= params.track_px
        if not np.any(ok):
            continue
        w = q.n[ok].astype(np.float64)
        shift = shift + ((q.xy_px[ok] - pred[j[ok]]) * w[:, None]).sum(axis=0) / w.sum()
        ts.append(b)
        shifts.append(shift.copy())
    return MarkerTrack(np.asarray(ts, np.int64), np.asarray(shifts, np.float64))


def match_corners(points: CornerPoints, predicted_px: np.ndarray, *,
                  sensor_size: tuple[int, int] | None = None,
                  params: QsmParams = DEFAULT_PARAMS) -> dict[int, int] | None:
    """Map each predicted corner inside the sensor to its corner point: ``{corner: point}``.

    ``None`` unless every predicted corner at least ``border_px`` inside the sensor has a
    distinct corner point within ``match_px`` (and at least one does).
    """
    pred = np.asarray(predicted_px, dtype=np.float64).reshape(-1, 2)
    expected = np.flatnonzero(_inside(pred, sensor_size, params.border_px))
    if expected.size == 0 or len(points) == 0:
        return None
    d = np.hypot(points.xy_px[:, None, 0] - pred[None, :, 0],
                 points.xy_px[:, None, 1] - pred[None, :, 1])
    out: dict[int, int] = {}
    for j in expected:
        i = int(d[:, j].argmin())
        if d[i, j] > params.match_px or i in out.values():
            return None
        out[int(j)] = i
    return out


@dataclass(frozen=True)
class Centroid:
    """Centroid of the corner points used in one event frame ``[t_start_us, t_end_us)``.

    ``n``: corner events in those points; ``corners``: the points, ``[x_px, y_px, events]``.
    """

    x_px: float
    y_px: float
    n: int
    t_start_us: int
    t_end_us: int
    corners: list = field(default_factory=list)


@dataclass(frozen=True)
class SlipMetric:
    """Q_sm between two frames; NaN (``qsm_mm`` None) with a ``reason`` when undefined.

    ``corners_used``: indices (into the start frame's corner points) of the corners both
    centroids are taken over; ``n_corners``: the start frame's corner points; ``centre_px``: the marker centre in each frame (start: centroid
    of all its corner points; end: that plus the measured displacement).
    """

    start: Centroid
    end: Centroid
    qsm_px: float
    qsm_mm: float | None
    corners_used: tuple[int, ...] = ()
    n_corners: int = 0
    centre_px: tuple[tuple[float, float], tuple[float, float]] | None = None
    reason: str | None = None

    def to_json(self) -> dict:
        out = {
            "qsm_px": None if math.isnan(self.qsm_px) else self.qsm_px,
            "qsm_mm": self.qsm_mm,
            "start": self.start.__dict__,
            "end": self.end.__dict__,
            "corners_used": list(self.corners_used),
            "centre_px": None if self.centre_px is None else [list(c) for c in self.centre_px],
        }
        if self.reason is not None:
            out["reason"] = self.reason
        return out


def _centroid(points: CornerPoints, idx) -> Centroid:
    idx = list(idx)
    if not idx:
        return Centroid(math.nan, math.nan, 0, points.t_start_us, points.t_end_us)
    xy = points.xy_px[idx]
    c = xy.mean(axis=0)
    return Centroid(float(c[0]), float(c[1]), int(points.n[idx].sum()), points.t_start_us,
                    points.t_end_us, [[round(float(p[0]), 3), round(float(p[1]), 3), int(k)]
                                      for p, k in zip(xy, points.n[idx], strict=True)])


def slip_metric(events: np.ndarray, labels: np.ndarray, start_frame_us: tuple[int, int],
                end_frame_us: tuple[int, int], *, mm_per_pixel: float | None = None,
                n_corners: int | None = None, sensor_size: tuple[int, int] | None = None,
                params: QsmParams = DEFAULT_PARAMS) -> SlipMetric:
    """Q_sm between the frame after the initial grasp and the frame before release.

    The start frame's corner points (all ``n_corners`` of them when given; those within
    ``border_px`` of the border of the ``(width, height)`` sensor, when given, are dropped) are
    tracked to the end frame, whose corner points are matched to them
    (:func:`match_corners`); Q_sm is the distance between the centroids of the matched corner
    points in the two frames. Undefined (NaN px, ``qsm_mm`` None, a ``reason``) when the start
    frame does not show all corners or the end frame does not show every corner expected inside
    the sensor.

    Examples
    --------
    Four corners of a square, and the same square 3 px right and 4 px down:

    >>> from evslip.core import make_events
    >>> sq = [(10, 10), (30, 10), (30, 30), (10, 30)]
    >>> pts = [(x, y) for x, y in sq for _ in range(3)] + [(x + 3, y + 4) for x, y in sq
    ...                                                     for _ in range(3)]
    >>> t = [0] * 12 + [100] * 12
    >>> ev = make_events(t, [p[0] for p in pts], [p[1] for p in pts], [1] * 24)
    >>> m = slip_metric(ev, np.full(24, 2, np.int8), (0, 50), (100, 150), mm_per_pixel=0.1,
    ...                 n_corners=4)
    >>> round(m.qsm_px, 3), round(m.qsm_mm, 3), m.corners_used
    (5.0, 0.5, (0, 1, 2, 3))
    """
    a = corner_points(events, labels, *start_frame_us, params=params).inside(
        sensor_size, params.border_px)
    b = corner_points(events, labels, *end_frame_us, params=params)

    def undefined(reason: str) -> SlipMetric:
        return SlipMetric(_centroid(a, range(len(a))), _centroid(b, range(len(b))), math.nan,
                          None, (), len(a), None, reason)

    if len(a) == 0 or (n_corners is not None and len(a) != n_corners):
        return undefined(f"the start frame shows {len(a)} corner points, not "
                         f"{n_corners if n_corners is not None else 'at least one'}")
    track = track_marker(events, labels, a.xy_px, start_frame_us[0], end_frame_us[1],
                         params=params)
    match = match_corners(b, a.xy_px + track.at(end_frame_us[1]), sensor_size=sensor_size,
                          params=params)
    if match is None:
        return undefined("the end frame does not show every corner expected inside the sensor")
    used = tuple(sorted(match))
    s, f = _centroid(a, used), _centroid(b, [match[j] for j in used])
    dx, dy = f.x_px - s.x_px, f.y_px - s.y_px
    d = math.hypot(dx, dy)
    c0 = a.xy_px.mean(axis=0)
    centre = ((float(c0[0]), float(c0[1])), (float(c0[0] + dx), float(c0[1] + dy)))
    return SlipMetric(s, f, d, None if mm_per_pixel is None else d * mm_per_pixel, used, len(a),
                      centre)


def _tiles(t_from_us: int, t_to_us: int, frame_us: int, last: bool, t_corner: np.ndarray):
    """The ``frame_us`` tiles of ``[t_from, t_to)`` holding a corner event, latest first
    (``last``: tiled back from ``t_to``) or earliest first (tiled on from ``t_from``)."""
    n = (int(t_to_us) - int(t_from_us)) // int(frame_us)
    if n < 1 or t_corner.size == 0:
        return
    if last:
        k = np.unique((int(t_to_us) - 1 - t_corner) // frame_us)
        for i in k[k < n]:
            yield (int(t_to_us - (i + 1) * frame_us), int(t_to_us - i * frame_us))
    else:
        k = np.unique((t_corner - int(t_from_us)) // frame_us)
        for i in k[k < n]:
            yield (int(t_from_us + i * frame_us), int(t_from_us + (i + 1) * frame_us))


def _corner_times(events, labels, t_from_us, t_to_us, label=CORNER_LABEL):
    t = events["t"]
    i0, i1 = np.searchsorted(t, [t_from_us, t_to_us], side="left")
    return t[i0:i1][labels[i0:i1] == label]


def start_frame(events: np.ndarray, labels: np.ndarray, t_from_us: int, t_to_us: int, *,
                n_corners: int, sensor_size: tuple[int, int] | None = None, last: bool = True,
                params: QsmParams = DEFAULT_PARAMS) -> tuple[int, int] | None:
    """The last (``last=False``: first) ``frame_us`` frame of ``[t_from_us, t_to_us)`` showing
    exactly ``n_corners`` corner points away from the border; ``None`` if there is none.

    Frames tile the interval back from ``t_to_us`` (``last``) or on from ``t_from_us``.
    """
    tc = _corner_times(events, labels, t_from_us, t_to_us)
    for fr in _tiles(t_from_us, t_to_us, params.frame_us, last, tc):
        cp = corner_points(events, labels, *fr, params=params).inside(sensor_size,
                                                                      params.border_px)
        if len(cp) == n_corners:
            return fr
    return None


def end_frame(events: np.ndarray, labels: np.ndarray, start_frame_us: tuple[int, int],
              t_to_us: int, *, sensor_size: tuple[int, int] | None = None,
              params: QsmParams = DEFAULT_PARAMS) -> tuple[int, int] | None:
    """The last ``frame_us`` frame between the end of ``start_frame_us`` and ``t_to_us`` (tiled
    back from ``t_to_us``) that shows every corner of the start frame expected inside the
    sensor (:func:`match_corners`, positions tracked by :func:`track_marker`)."""
    a = corner_points(events, labels, *start_frame_us, params=params).inside(
        sensor_size, params.border_px)
    if len(a) == 0:
        return None
    track = track_marker(events, labels, a.xy_px, start_frame_us[0], t_to_us, params=params)
    t_from = int(start_frame_us[1])
    tc = _corner_times(events, labels, t_from, t_to_us)
    for fr in _tiles(t_from, t_to_us, params.frame_us, True, tc):
        cp = corner_points(events, labels, *fr, params=params)
        if match_corners(cp, a.xy_px + track.at(fr[1]), sensor_size=sensor_size,
                         params=params) is not None:
            return fr
    return None


def true_displacement(truth_rows: np.ndarray, start_frame_us: tuple[int, int],
                      end_frame_us: tuple[int, int], *, at: str = "end") -> dict:
    """The simulator's marker position in each frame and the distance between them.

    ``at="end"``: the position at the end of each frame (the last truth row before it), where
    :func:`corner_points` places the corners; ``at="mean"``: the mean over the frame.
    ``truth_rows`` are ``evslip.sim.truth.TRUTH_DTYPE`` rows (``t``, ``x_mm``, ``y_mm``).
    """
    if at not in ("end", "mean"):
        raise ConfigError(f"at must be 'end' or 'mean', not {at!r}")
    t = truth_rows["t"]

    def pos(frame):
        if at == "end":
            i = int(np.searchsorted(t, frame[1], side="left")) - 1
            if i < 0 or t[i] < frame[0]:
                return (math.nan, math.nan)
            return (float(truth_rows["x_mm"][i]), float(truth_rows["y_mm"][i]))
        sel = (t >= frame[0]) & (t < frame[1])
        if not np.any(sel):
            return (math.nan, math.nan)
        return (float(truth_rows["x_mm"][sel].mean()), float(truth_rows["y_mm"][sel].mean()))

    a, b = pos(start_frame_us), pos(end_frame_us)
    return {"start_mm": a, "end_mm": b, "at": at,
            "distance_mm": math.hypot(b[0] - a[0], b[1] - a[1])}
