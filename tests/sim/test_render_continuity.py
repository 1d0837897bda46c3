"""Slow marker motion gives a slow, spread-out event rate: no render burst (issue 14).

The marker is driven at a constant speed through :class:`VisionPipeline` (the simulator's
camera side) at the physics step of 500 us, with a noise-free DVS. The events per 500 us
window are compared with what the pixel model predicts from the brightness change: a pixel
fires one event per contrast threshold its log intensity travels, so a window is expected to
hold ``lambda = sum over pixels of |d lin_log(L)| / threshold``, the log-intensity change of
the edge pixels in that window over their (ON or OFF) threshold.

Criterion (``docs/sim.md``, "Rendering schedule"): every window holds at most
``BURST_FACTOR * lambda_max + BURST_SLACK`` events. The factor covers the fluctuation of a
sum of many pixels' threshold crossings about its mean (each crossing is a whole event; at
10 events per window the largest of 1000 windows of a Poisson count is about 2.2 times the
mean); the slack covers the few coincident crossings of a window whose mean is far below one
event (1 um/s: 0.01 per window). A schedule that holds sub-threshold motion back and renders
it at once puts the events of the whole held shift into one window: at 1 um/s a 0.05 px
hold gives about 10^4 times the mean.
"""

from __future__ import annotations

import numpy as np
import pytest

from evslip.sim.camera import PinholeCamera
from evslip.sim.dvs import get_dvs_params
from evslip.sim.marker import MarkerRenderer
from evslip.sim.scenarios import Scenario

try:
    from evslip.sim.vision import VisionPipeline
except ImportError:  # before the camera side had its own module
    from evslip.sim.simulation import VisionPipeline

STEP_US = 500          # the simulator's physics step; also the counting window
BURST_FACTOR = 3.0
BURST_SLACK = 4
# Noise-free pixels (v2e 'clean': no shot noise, no hot pixels, no jitter, no refractory
# period); a negligible leak (one event per 30 years) only puts every pixel at a random
# point of its cycle, as in a sensor that has been running: otherwise every pixel would
# start exactly at its memorised level and the counts would be biased by the rounding.
PARAMS = get_dvs_params("clean", leak_rate_hz=1e-9)


def _scenario(shape: str) -> Scenario:
    return Scenario(name="creep", seed=0, description="marker drifting at constant speed",
                    duration_s=10.0, sampling_s=0.0, grip_percent=50.0, marker_shape=shape,
                    marker_size_mm=12.0)


def _pose(t_us: int, speed_mm_s: float):
    # along a direction off the pixel axes, the marker tilted: its edge pixels sit at
    # all coverages, so the pixel model's own prediction is a smooth rate
    d = speed_mm_s * t_us * 1e-6
    return (0.31 + 0.8 * d, -0.17 + 0.6 * d, 0.23)


def _drive(shape: str, speed_mm_s: float, steps: int):
    """Counts per window, and the predicted mean count per window (``chunk`` windows each)."""
    sc = _scenario(shape)
    vp = VisionPipeline(sc, noise=PARAMS, seed=5)
    vp.start(_pose(0, speed_mm_s), 0)
    events = []
    for k in range(1, steps + 1):
        t0, t1 = (k - 1) * STEP_US, k * STEP_US
        ev = vp.step(t0, _pose(t0, speed_mm_s), t1, _pose(t1, speed_mm_s))
        if ev.size:
            events.append(ev)
    ev = np.concatenate(events)
    counts = np.bincount((ev["t"] - 1) // STEP_US, minlength=steps)[:steps]
    return counts, int(np.count_nonzero(ev["p"] == 1)), vp


def _predicted(shape: str, speed_mm_s: float, steps: int, vp, chunk: int):
    """Mean events per window, chunk by chunk (sum over pixels of |d ln L| / threshold), and
    the ON part of the whole run."""
    cam = PinholeCamera()
    renderer = MarkerRenderer(cam, shape, size_mm=12.0)
    light = float(vp.illumination.at(0.0))
    knee = PARAMS.knee_lux
    th_on, th_off = vp.dvs.thresholds

    def log_l(t_us):
        lum = renderer.render(*_pose(t_us, speed_mm_s)).astype(np.float64) * light
        return np.where(lum >= knee, np.log(np.maximum(lum, knee)),
                        np.log(knee) + (lum - knee) / knee)

    prev = log_l(0)
    lam, on = [], 0.0
    for c in range(steps // chunk):
        cur = log_l((c + 1) * chunk * STEP_US)
        d = cur - prev
        on += (np.maximum(d, 0) / th_on).sum()
        lam.append((np.maximum(d, 0) / th_on + np.maximum(-d, 0) / th_off).sum() / chunk)
        prev = cur
    return np.repeat(lam, chunk), on


@pytest.mark.parametrize("shape,speed_mm_s,steps,chunk", [
    ("square", 1e-3, 16_000, 1000),   # 1 um/s for 8 s (static creep): 0.07 px in all
    ("square", 1.0, 1_000, 10),       # 1 mm/s for 0.5 s: 4.3 px, 0.004 px per step
    ("texture", 1.0, 1_000, 10),      # the 6 x 6 checkerboard: edges inside the marker too
])
def test_slow_drift_gives_a_spread_out_event_rate(shape, speed_mm_s, steps, chunk):
    counts, n_on, vp = _drive(shape, speed_mm_s, steps)
    lam, on = _predicted(shape, speed_mm_s, steps, vp, chunk)
    bound = BURST_FACTOR * lam.max() + BURST_SLACK
    print(f"{shape} {speed_mm_s} mm/s: max {counts.max()} events per window, predicted "
          f"mean {lam.mean():.3f} (max {lam.max():.3f}), bound {bound:.1f}; ON {n_on} vs "
          f"predicted {on:.1f}; all {counts.sum()} vs {lam.sum():.1f}")
    assert counts.max() <= bound, (counts.max(), lam.max())
    # The events do arrive, as many as the brightness change predicts. Checked on the ON
    # side: from the stationary leak state (level uniform in [0, th_on) below the input) the
    # expected ON count is exactly the rise over th_on, while the first OFF event needs a
    # fall of th_off plus that level (1.5 thresholds on average).
    assert abs(n_on - on) <= 0.1 * on + 5, (n_on, on)


def test_static_pose_is_not_rendered_and_a_moved_one_only_in_its_box():
    vp = VisionPipeline(_scenario("square"), noise=PARAMS, seed=5)
    pose = _pose(0, 0.0)
    vp.start(pose, 0)
    for k in range(1, 11):
        vp.step((k - 1) * STEP_US, pose, k * STEP_US, pose)
    assert vp.frames_rendered == 1 and vp.frames_processed == 11
    moved = (pose[0] + 1e-7, pose[1], pose[2])  # 1e-6 px
    vp.step(10 * STEP_US, pose, 11 * STEP_US, moved)
    assert vp.frames_rendered == 2 and vp.frames_processed == 12
    y0, y1, x0, x1 = vp.renderer.dirty_bbox
    assert (y1 - y0) * (x1 - x0) < 0.5 * vp.geometry.num_pixels  # the marker's box


def test_render_eps_px_is_deprecated_and_ignored():
    pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")
    from evslip.sim.simulation import Simulation

    sc = Scenario(name="creep", seed=0, description="d", duration_s=1.0, sampling_s=0.0,
                  grip_percent=50.0)
    with pytest.warns(DeprecationWarning, match="render_eps_px"):
        Simulation(sc, seed=1, vision=False, render_eps_px=0.05)
