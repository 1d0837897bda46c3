"""The slip ground truth: box motion relative to the pads while grasped, robust to the plate's
momentary loss of normal force, blind to a released grasp."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")

from evslip.sim.scenarios import Move, Scenario, make_scenario  # noqa: E402
from evslip.sim.simulation import Simulation  # noqa: E402
from evslip.sim.truth import SlipThresholds, SlipTracker, slip_episodes  # noqa: E402

G = 9.81


def test_a_slip_needs_displacement_relative_to_the_pads():
    t = np.arange(0, 60_000, 500)
    # 0-20 ms: 4 um back and forth at 100 Hz (2.5 mm/s peak, above onset_mm_s for runs of
    # 3-4 ms): elastic, not a slip. From 30 ms: 3 mm/s one way, a slip from its first sample.
    x = np.where(t < 20_000, 0.004 * np.sin(2 * np.pi * 100 * t * 1e-6), 0.0)
    x = np.where(t >= 30_000, 3.0 * (t - 30_000) * 1e-6, x)
    v = np.abs(np.gradient(x, t * 1e-6))
    assert max(v[t < 20_000]) > SlipThresholds().onset_mm_s
    # speed only: the distance travelled in a run stands in for the displacement
    assert [e.onset_us for e in slip_episodes(t, v)] == [30_000]
    # with the pose: the net displacement from the run's start
    tracker = SlipTracker()
    for ti, xi, vi in zip(t.tolist(), x.tolist(), v.tolist(), strict=True):
        tracker.update(int(ti), float(vi), (float(xi), 0.0, 0.0))
    assert tracker.onsets_us == [30_000]
    # 12 um back and forth: travels > 10 um per run, yet returns: still not a slip
    x2 = np.where(t < 20_000, 0.012 * np.sin(2 * np.pi * 100 * t * 1e-6), 0.0)
    v2 = np.abs(np.gradient(x2, t * 1e-6))
    tracker = SlipTracker(SlipThresholds(onset_disp_mm=0.025))
    for ti, xi, vi in zip(t.tolist(), x2.tolist(), v2.tolist(), strict=True):
        tracker.update(int(ti), float(vi), (float(xi), 0.0, 0.0))
    assert tracker.onsets_us == []


def _drop(seed: int):
    sc = make_scenario("load", seed=seed, sampling_s=0.2, lift_m=0.1, duration_s=3.0)
    sim = Simulation(sc, seed=seed, vision=False)
    rows = np.concatenate([s.truth_rows for s in sim.iter_steps(chunk_us=500_000)])
    return sc, sim.truth_dict(), rows


def test_a_drop_slip_is_one_episode_through_the_plate_chatter():
    sc, truth, rows = _drop(seed=1)  # 200 g from 7.8 cm at 5 N per contact
    impact_us = (sc.drop.time_s + math.sqrt(2 * sc.drop.height_m / G)) * 1e6
    episodes = [e for e in truth["slip_episodes"] if e["onset_us"] >= sc.drop.time_s * 1e6]
    assert len(episodes) == 1, episodes
    ep = episodes[0]
    # the onset is the first step the weight touches the box (within the 0.5 ms step)
    assert -500 <= ep["onset_us"] - impact_us < 2_000, (ep["onset_us"], impact_us)
    slipping = rows["slipping"]
    # the camera plate loses its normal force for steps at a time while the box slides on
    dips = slipping & (rows["normal_cam_n"] < 0.05)
    assert dips.sum() >= 5
    # the episode accounts for the whole motion relative to the pads
    before = rows[rows["t"] < ep["onset_us"]][-1]
    after = rows[rows["t"] >= ep["end_us"]][0]
    moved = math.hypot(after["x_mm"] - before["x_mm"], after["y_mm"] - before["y_mm"])
    assert moved > 5.0
    assert ep["travel_mm"] == pytest.approx(moved, rel=0.03)
    assert rows["grasped"][slipping].all()
    assert {"onset_mm_s", "onset_hold_us", "end_mm_s", "end_hold_us", "speed", "onset_disp_mm",
            "contact_gap_mm"} <= set(truth["slip_threshold"])


def test_a_released_grasp_is_not_slip():
    # box on the table at 16 N per contact, pressed down 5 mm by the arm's spring (friction
    # holds the fingers up); the gripper opens at 0.8 s and the arm then rises 5 cm
    sc = Scenario(name="release", seed=0, description="press, release, rise", duration_s=1.4,
                  sampling_s=0.2, grip_percent=40.0, release_s=0.8,
                  moves=(Move(0.3, (0.0, 0.0, -0.005), 0.1, 2.0),
                         Move(1.0, (0.0, 0.0, 0.05), 0.2, 2.0)))
    sim = Simulation(sc, seed=0, vision=False)
    rows = np.concatenate([s.truth_rows for s in sim.iter_steps(chunk_us=200_000)])
    t = rows["t"]
    released = 800_000  # the opening force acts from the step starting at release_s
    assert rows["grasped"][t < 800_000].all()
    assert not rows["grasped"][t > released].any()
    # Released, the fingers drop to the arm's set point along the box while still within
    # 0.5 mm of its face (and with no normal force): relative motion, but not slip.
    opening = (t > released) & (t < released + 4_000)
    assert (rows["gap_mm"][opening] < 0.5).all()
    assert np.ptp(rows["y_mm"][opening]) > 0.02
    assert (np.hypot(rows["vx_mm_s"], rows["vy_mm_s"])[opening][1:] > 1.0).all()
    rise = (t > 1_000_000) & (t < 1_200_000)
    assert np.ptp(rows["y_mm"][rise]) > 10.0  # the plates move on past the box face
    assert sim.truth_dict()["slip_episodes"] == []
    assert not rows["slipping"].any()
