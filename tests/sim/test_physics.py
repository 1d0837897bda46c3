"""Physics of the grasp scene: the friction threshold, dropped weights, grip, F/T, gripper."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")

from evslip.errors import ConfigError  # noqa: E402
from evslip.sim.ft import FT_PRESETS, FTParams, FTSensor  # noqa: E402
from evslip.sim.gripper import GripperParams, GripperState  # noqa: E402
from evslip.sim.scenarios import make_scenario  # noqa: E402
from evslip.sim.scene import Scene, SceneParams, scene_xml  # noqa: E402
from evslip.sim.simulation import Simulation  # noqa: E402

G = 9.81


def _min_jerk(t: float, duration: float) -> float:
    s = min(max(t / duration, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def hold_slip_mm(params: SceneParams, ratio: float) -> float:
    """Grip at 3x the critical force, lift 5 cm gently, lower the force to ``ratio`` times the
    critical force ``m g / (2 mu)`` over 0.2 s, then return the box's slip (mm) relative to
    the finger over the next 0.3 s."""
    scene = Scene(params)
    critical = params.box_mass_kg * G / (2 * params.friction_mu)
    dt = scene.timestep_s
    rel = []
    for i in range(round(1.0 / dt)):
        t = i * dt
        scene.set_arm_target(np.array([0.0, 0.0, 0.05 * _min_jerk(t - 0.02, 0.4)]), np.zeros(3))
        frac = min(max((t - 0.5) / 0.2, 0.0), 1.0)
        scene.set_grip_force(critical * (3.0 + (ratio - 3.0) * frac))
        scene.step()
        d = scene.data
        rel.append(d.xpos[scene.body_box, 2] - d.xpos[scene.body_finger_cam, 2])
    rel = np.asarray(rel)
    return float((rel[round(0.7 / dt)] - rel[-1]) * 1e3)


@pytest.mark.parametrize("mu, mass", [(0.7, 0.2), (0.4, 0.5)])
def test_box_holds_exactly_when_friction_carries_the_load(mu, mass):
    # a well-damped arm, so the lift's vibration is gone when the force is lowered
    params = SceneParams(friction_mu=mu, box_mass_kg=mass, arm_damping_ns_m=80.0)
    held = hold_slip_mm(params, 1.02)
    slipped = hold_slip_mm(params, 0.98)
    assert abs(held) < 0.01, f"2 mu F = 1.02 m g should hold, slipped {held:.4f} mm"
    # 2 % too little force: the box accelerates at about 0.02 g, ~9 mm in 0.3 s
    assert slipped > 2.0, f"2 mu F = 0.98 m g should slip, moved {slipped:.4f} mm"


def test_scene_uses_elliptic_cones_and_a_fine_timestep():
    xml = scene_xml()
    assert 'cone="elliptic"' in xml
    scene = Scene()
    assert scene.model.opt.timestep <= 0.0005
    with pytest.raises(ConfigError):
        SceneParams(timestep_s=0.001)


def _drop_trial(grip_percent: float):
    # 3 s: room for the drop after the arm has settled (scenarios.arm_settling_s)
    sc = make_scenario("load", seed=3, sampling_s=0.2, lift_m=0.1, duration_s=3.0,
                       grip_percent=grip_percent)
    sim = Simulation(sc, seed=3, vision=False)
    rows = np.concatenate([s.truth_rows for s in sim.iter_steps(chunk_us=250_000)])
    return sc, sim.truth_dict(), rows


def _momentum_slip_mm(sc, grip_percent: float) -> float:
    """Slip of a box hit by the falling weight, if the impact were instantaneous: box and
    weight share the weight's momentum, then Coulomb friction ``2 mu F`` stops them both."""
    p = sc.scene
    m_w, m_b = p.weight_mass_kg, p.box_mass_kg
    v = m_w * math.sqrt(2 * G * sc.drop.height_m) / (m_w + m_b)
    decel = (2 * p.friction_mu * sc.gripper.force_from_percent(grip_percent)) / (m_w + m_b) - G
    return v * v / (2 * decel) * 1e3


def test_dropped_weight_makes_the_box_slip_as_momentum_and_friction_say():
    for grip in (12.5, 60.0):  # the paper's 5 N per contact, and 24 N
        sc, truth, rows = _drop_trial(grip)
        impact_us = (sc.drop.time_s + math.sqrt(2 * sc.drop.height_m / G)) * 1e6
        first = [t for t in truth["slip_onsets_us"] if t >= sc.drop.time_s * 1e6]
        assert first and abs(first[0] - impact_us) < 2_000, (grip, first, impact_us)
        after = rows["t"] > sc.drop.time_s * 1e6
        travel = rows["y_mm"][after].max() - rows["y_mm"][after][0]
        # The stiff impact (a few ms) hands the box the shared momentum before friction can
        # act, so the estimate is an upper bound; friction during the impact takes 15-35 %.
        bound = _momentum_slip_mm(sc, grip)
        assert 0.6 * bound < travel < bound, (grip, travel, bound)
        if grip == 60.0:
            ep = [e for e in truth["slip_episodes"] if e["onset_us"] >= sc.drop.time_s * 1e6]
            assert len(ep) == 1 and ep[0]["end_us"] - ep[0]["onset_us"] < 20_000, ep


def test_raising_the_grip_stops_a_slip_in_closed_loop():
    sc = make_scenario("lift-slip", seed=2, sampling_s=0.2, duration_s=1.5)
    lift = sc.moves[0]
    sim = Simulation(sc, seed=2, vision=False)
    sim.advance_to(round((lift.start_s + 0.08) * 1e6))
    assert sim.tracker.slipping, "3 % grip should slip while lifting"
    command_us = sim.t_us
    sim.command_grip(40.0)
    sim.advance_to(round(sc.duration_s * 1e6))
    episodes = sim.truth_dict()["slip_episodes"]
    assert episodes and episodes[-1]["end_us"] is not None
    assert episodes[-1]["end_us"] - command_us < 150_000
    # the box is lifted with the gripper instead of staying on the table
    assert sim.scene.data.xpos[sim.scene.body_box, 2] > 0.05


def test_gripper_lag_and_rate_limit():
    params = GripperParams(max_force_n=40.0, lag_s=0.05, rate_limit_n_s=150.0, delay_s=0.01)
    assert params.force_from_percent(12.5) == pytest.approx(5.0)
    state = GripperState(params, 12.5)
    state.command(75.0, 0.0)
    dt = 0.0005
    forces = []
    for i in range(2000):
        forces.append(state.step(i * dt, dt))
    forces = np.asarray(forces)
    assert forces[round(0.0095 / dt)] == pytest.approx(5.0)  # still the latency
    rate = np.diff(forces) / dt
    assert rate.max() <= 150.0 + 1e-9 and rate.max() > 140.0  # the limit binds
    assert forces[-1] == pytest.approx(30.0, abs=1e-3)
    t_90 = np.argmax(forces >= 5 + 0.9 * 25) * dt
    assert 0.15 < t_90 < 0.3
    for bad in (-1.0, 101.0, float("nan"), "x"):
        with pytest.raises(ConfigError):
            state.command(bad, 0.0)


def test_ft_sensor_quantises_and_has_its_noise():
    params = FTParams()
    assert params.force_resolution_n == pytest.approx(0.318e-3 * G, rel=0.01)  # 0.318 gf
    sensor = FTSensor(params, seed=4)
    readings = np.array([sensor.measure(np.array([0.0, 5.0, -1.0]), np.zeros(3))
                         for _ in range(2000)])
    counts = readings[:, :3] / params.force_resolution_n
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    # sensor frame: fz = grip normal force (world +y), fy = load carried (world -z)
    assert readings[:, 2].mean() == pytest.approx(5.0, abs=1e-3)
    assert readings[:, 1].mean() == pytest.approx(1.0, abs=1e-3)
    assert readings[:, 2].std() == pytest.approx(params.force_resolution_n, rel=0.15)
    ideal = FTSensor(FT_PRESETS["ideal"]).measure(np.array([0.0, 50.0, 0.0]), np.zeros(3))
    assert ideal[2] == pytest.approx(50.0)
    assert FTSensor(params).measure(np.array([0.0, 50.0, 0.0]), np.zeros(3))[2] == 17.0


def test_simulated_ft_reads_the_grip_and_the_load():
    sc = make_scenario("noise", seed=1, duration_s=0.6, sampling_s=0.6)
    sim = Simulation(replace(sc, ft=FT_PRESETS["ideal"]), seed=1, vision=False)
    step = sim.advance_to(500_000)
    w = step.wrench
    assert len(w) == 501  # 1 kHz, t = 0 .. 500 ms
    assert np.all(np.diff(w["t"]) == 1000)
    assert w["fz"].mean() == pytest.approx(5.0, abs=0.05)
    half_weight = sc.scene.box_mass_kg * G / 2
    assert w["fy"].mean() == pytest.approx(half_weight, rel=0.05)
