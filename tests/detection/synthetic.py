"""A synthetic finger-camera recording for the detection tests (built here, no simulator needed).

A dark square marker on a bright plate, seen by a DAVIS 240C: sensor noise only until
``onset_us``, then the marker slides down (the object slipping under gravity) at ``speed_px_ms``
until ``stop_us``, then noise only again. Events come from a per-pixel log-intensity model with
contrast threshold ``contrast``: a pixel fires each time its log intensity has moved by one
threshold since its last event (paper Eq. 1). Pixel intensity uses the exact area coverage of the
square, so sub-pixel motion produces events at the right moments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evslip.core import DAVIS240C, EventArray, make_events


@dataclass(frozen=True)
class MarkerRecording:
    """Parameters of the recording; times in microseconds from ``t0_us``."""

    t0_us: int = 1_000_000
    duration_us: int = 180_000
    onset_us: int = 120_000
    stop_us: int = 150_000
    speed_px_ms: float = 4.0
    side_px: float = 30.0
    x_px: float = 100.3
    y_px: float = 60.6
    contrast: float = 0.4
    noise_eps: float = 20_000.0  # background activity of the whole sensor, events/s
    dt_us: int = 20
    seed: int = 7


def _coverage_1d(lo: float, hi: float, n: int) -> np.ndarray:
    """Overlap of [lo, hi) with each pixel [i, i + 1)."""
    i = np.arange(n, dtype=np.float64)
    return np.clip(np.minimum(hi, i + 1) - np.maximum(lo, i), 0.0, 1.0)


def _log_image(cfg: MarkerRecording, y_top: float, rows: slice, cols: slice) -> np.ndarray:
    """Log intensity of the region ``[rows, cols]`` (the only pixels the marker ever covers)."""
    g = DAVIS240C
    cov = np.outer(_coverage_1d(y_top, y_top + cfg.side_px, g.height)[rows],
                   _coverage_1d(cfg.x_px, cfg.x_px + cfg.side_px, g.width)[cols])
    return np.log(1.0 - 0.85 * cov)  # plate 1.0, marker 0.15


def make_recording(cfg: MarkerRecording = MarkerRecording()) -> EventArray:
    rng = np.random.default_rng(cfg.seed)
    g = DAVIS240C
    parts_t, parts_x, parts_y, parts_p = [], [], [], []

    # Marker motion, stepped every dt_us, events jittered inside their step.
    travel = cfg.speed_px_ms * (cfg.stop_us - cfg.onset_us) / 1000.0
    rows = slice(max(0, int(cfg.y_px) - 1), min(g.height, int(cfg.y_px + cfg.side_px + travel) + 2))
    cols = slice(max(0, int(cfg.x_px) - 1), min(g.width, int(cfg.x_px + cfg.side_px) + 2))
    ref = _log_image(cfg, cfg.y_px, rows, cols)
    for t in range(cfg.onset_us + cfg.dt_us, cfg.stop_us + 1, cfg.dt_us):
        y_top = cfg.y_px + cfg.speed_px_ms * (t - cfg.onset_us) / 1000.0
        diff = _log_image(cfg, y_top, rows, cols) - ref
        n = np.floor(np.abs(diff) / cfg.contrast).astype(np.int64)
        ys, xs = np.nonzero(n)
        if ys.size == 0:
            continue
        counts = n[ys, xs]
        sign = np.sign(diff[ys, xs])
        ref[ys, xs] += sign * counts * cfg.contrast
        rep = np.repeat(np.arange(ys.size), counts)
        parts_t.append(t - cfg.dt_us + rng.integers(1, cfg.dt_us + 1, rep.size))
        parts_x.append(xs[rep] + cols.start)
        parts_y.append(ys[rep] + rows.start)
        parts_p.append((sign[rep] > 0).astype(np.int8))

    n_noise = rng.poisson(cfg.noise_eps * cfg.duration_us * 1e-6)
    parts_t.append(rng.integers(1, cfg.duration_us, n_noise))
    parts_x.append(rng.integers(0, g.width, n_noise))
    parts_y.append(rng.integers(0, g.height, n_noise))
    parts_p.append(rng.integers(0, 2, n_noise).astype(np.int8))
    # One event at t = 0 pins the window origin to t0_us.
    parts_t.append(np.array([0]))
    parts_x.append(np.array([0]))
    parts_y.append(np.array([0]))
    parts_p.append(np.array([1], dtype=np.int8))

    t = np.concatenate(parts_t).astype(np.int64) + cfg.t0_us
    x, y, p = (np.concatenate(a) for a in (parts_x, parts_y, parts_p))
    order = np.argsort(t, kind="stable")
    return EventArray(make_events(t[order], x[order], y[order], p[order]), g,
                      {"path": "synthetic-marker"})


def noise_recording(*, burst_at_us: int | None = None, burst_n: int = 300, seed: int = 0,
                    duration_us: int = 2_000_000, rate_per_s: float = 4000.0,
                    sampling_us: int | None = None,
                    sampling_rate_per_s: float | None = None) -> EventArray:
    """Uniform noise over the sensor (Poisson in time), optionally with ``burst_n`` events at
    ``burst_at_us`` and another rate over ``[0, sampling_us)``: a quiet or a not-quiet
    sampling interval (the sampling-quietness checks)."""
    rng = np.random.default_rng(seed)
    split = 0 if sampling_us is None else int(sampling_us)
    first_rate = rate_per_s if sampling_rate_per_s is None else sampling_rate_per_s
    t = [rng.integers(0, split, rng.poisson(first_rate * split * 1e-6)) if split else
         np.zeros(0, np.int64),
         rng.integers(split, duration_us, rng.poisson(rate_per_s * (duration_us - split) * 1e-6))]
    if burst_at_us is not None:
        t.append(np.full(burst_n, burst_at_us))
    t = np.sort(np.concatenate(t))
    ev = make_events(t, rng.integers(0, 240, t.size), rng.integers(0, 180, t.size),
                     rng.integers(0, 2, t.size))
    return EventArray(ev, DAVIS240C)
