"""Scenario scripts and the slip ground truth (no physics needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.errors import ConfigError
from evslip.sim.scenarios import (
    SCENARIOS,
    Move,
    Scenario,
    arm_settling_s,
    make_scenario,
    vibration_offsets,
)
from evslip.sim.truth import SlipThresholds, SlipTracker, slip_episodes


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_starts_with_a_quiet_sampling_stage(name):
    sc = make_scenario(name, seed=5)
    assert sc.name == name and sc.seed == 5
    assert sc.phases[0].name == "sampling" and sc.phases[0].start_s == 0.0
    assert sc.phases[0].end_s == pytest.approx(sc.sampling_s) and sc.sampling_s >= 0.5
    for a, b in zip(sc.phases, sc.phases[1:], strict=False):
        assert a.end_s == b.start_s
    assert all(m.start_s >= sc.sampling_s for m in sc.moves)
    pos, vel = sc.arm_offset(sc.sampling_s)
    assert not pos.any() and not vel.any()
    if sc.drop is not None:
        assert sc.drop.time_s > sc.sampling_s
    assert all(m.end_s <= sc.duration_s for m in sc.moves)


def test_scenarios_are_seeded_and_follow_the_paper():
    a, b = make_scenario("load", seed=1), make_scenario("load", seed=1)
    assert a == b
    heights = {make_scenario("load", seed=s).drop.height_m for s in range(20)}
    assert len(heights) == 20 and all(0.04 <= h <= 0.08 for h in heights)
    load = make_scenario("load")
    assert load.scene.weight_mass_kg == 0.2
    assert load.gripper.force_from_percent(load.grip_percent) == pytest.approx(5.0)
    assert load.arm_offset(load.duration_s)[0][2] == pytest.approx(0.5)
    man = make_scenario("manipulation", seed=2)
    assert [p.name for p in man.phases] == ["sampling", "caging", "caging-lift", "lift", "move",
                                             "load", "lower", "release"]
    fast = man.moves[2]
    assert fast.delta_m == (0.45, 0.0, 0.0) and fast.speed_m_s == 1.0
    assert [p for _, p in man.grip_schedule] == [43.0, 63.0, 72.0]
    assert man.duration_s == 10.0
    noise = make_scenario("noise", led=True)
    assert noise.lighting.led is not None
    assert make_scenario("load-noise").lighting.led is not None


def test_sampling_captures_the_static_uncertainty():
    """Paper Sec. IV-B: "Mechanical vibrations and illumination uncertainties in static
    condition are also captured in the sampling process" (issue 14: they started after it)."""
    for name, params in (("noise", {}), ("load-noise", {}), ("manipulation", {"led": True})):
        sc = make_scenario(name, seed=4, **params)
        assert sc.vibration.rms_m > 0 and sc.vibration.start_s < sc.sampling_s, name
        assert sc.lighting.led.start_s < sc.sampling_s, name
        old = make_scenario(name, seed=4, noise_in_sampling=False, **params)
        assert old.vibration.start_s >= old.sampling_s
        assert old.lighting.led.start_s >= old.sampling_s
    # robot actions stay out of sampling
    assert all(m.start_s >= sc.sampling_s for m in sc.moves)


def test_load_test_drops_the_weight_once_the_arm_is_stationed():
    settle = arm_settling_s()
    assert settle == pytest.approx(8 * 1.3 / 12.0)  # 4 / (zeta omega_n) of the 1.3 kg, 12 N s/m arm
    for seed in range(10):
        sc = make_scenario("load", seed=seed)
        ph = {p.name: p for p in sc.phases}
        assert ph["stationed"].start_s == pytest.approx(ph["hold"].start_s + settle)
        assert ph["stationed"].end_s == ph["load"].start_s == sc.drop.time_s
        assert 0.3 <= sc.drop.time_s - ph["stationed"].start_s <= 0.7
        assert sc.drop.time_s + 0.5 <= sc.duration_s


def test_manipulation_lowers_to_surface_contact():
    man = make_scenario("manipulation", seed=2)
    lower = man.moves[3]
    # back to the grasp height, where the box stood on the table: no overtravel
    assert man.arm_offset(lower.end_s + 0.01)[0][2] == pytest.approx(0.0, abs=1e-12)
    old = make_scenario("manipulation", seed=2, lower_overtravel_m=0.02)
    assert old.arm_offset(old.moves[3].end_s + 0.01)[0][2] == pytest.approx(-0.02)
    with pytest.raises(ConfigError):
        make_scenario("manipulation", lower_overtravel_m=-0.01)


def test_bad_scenarios_are_refused():
    with pytest.raises(ConfigError, match="unknown scenario"):
        make_scenario("juggling")
    with pytest.raises(ConfigError):
        make_scenario("load", colour="red")
    with pytest.raises(ConfigError, match="sampling"):
        Scenario("x", 0, "", 2.0, 1.0, 10.0, moves=(Move(0.5, (0, 0, 0.1), 0.2),))
    with pytest.raises(ConfigError, match="overlap"):
        Scenario("x", 0, "", 5.0, 1.0, 10.0,
                 moves=(Move(1.0, (0, 0, 0.1), 0.1), Move(1.5, (0, 0, 0.1), 0.1)))
    with pytest.raises(ConfigError):
        Scenario("x", 0, "", 5.0, 1.0, 120.0)


@given(st.floats(0.01, 0.6), st.floats(0.05, 1.5), st.floats(0.5, 6.0))
@settings(max_examples=50, deadline=None)
def test_move_profile_reaches_its_target_within_its_limits(dist, speed, accel):
    move = Move(1.0, (0.0, 0.0, dist), speed, accel)
    times = np.linspace(0.9, move.end_s + 0.1, 400)
    prog = np.array([move.progress(t) for t in times])
    assert prog[-1, 0] == pytest.approx(dist)
    assert prog[:, 1].max() <= speed + 1e-9
    assert np.all(np.diff(prog[:, 0]) >= -1e-12)
    # speed is the derivative of the distance
    mid = np.gradient(prog[:, 0], times)
    assert np.allclose(mid[5:-5], prog[5:-5, 1], atol=accel * (times[1] - times[0]) * 2)


def test_vibration_has_its_rms_and_starts_when_told():
    sc = make_scenario("noise", seed=3, noise_in_sampling=False)
    f = vibration_offsets(sc.vibration, seed=3)
    assert not f(sc.sampling_s - 0.01)[0].any()
    ts = np.arange(sc.sampling_s + 0.5, sc.sampling_s + 20.5, 0.001)
    xs = np.array([f(t)[0] for t in ts])
    assert xs.std(axis=0) == pytest.approx([sc.vibration.rms_m] * 3, rel=0.35)


def test_slip_tracker_onsets_and_ends():
    th = SlipThresholds(onset_mm_s=1.0, onset_hold_us=2000, end_mm_s=0.5, end_hold_us=5000)
    t = np.arange(0, 100_000, 500)
    v = np.zeros(t.size)
    v[(t >= 10_000) & (t < 11_000)] = 5.0      # too short (1 ms): not a slip
    v[(t >= 20_000) & (t < 40_000)] = 3.0      # a slip 20-40 ms
    v[(t >= 42_000) & (t < 43_000)] = 3.0      # inside the end hold: the same slip
    v[(t >= 60_000)] = 2.0                     # still slipping at the end
    eps = slip_episodes(t, v, th)
    assert [(e.onset_us, e.end_us) for e in eps] == [(20_000, 43_000), (60_000, None)]
    assert eps[0].travel_mm == pytest.approx(3.0 * 0.022, rel=0.05)


@given(st.lists(st.integers(1, 60), min_size=1, max_size=12), st.integers(0, 2**31))
@settings(max_examples=30, deadline=None)
def test_slip_tracker_does_not_depend_on_chunking(cuts, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(0, 200_000, 500)
    v = np.abs(np.cumsum(rng.normal(0, 0.3, t.size)))
    whole = [e.to_dict() for e in slip_episodes(t, v)]
    tracker = SlipTracker()
    i = 0
    for c in cuts * 20:
        for tt, vv in zip(t[i:i + c], v[i:i + c], strict=True):
            tracker.update(int(tt), float(vv))
        i += c
        if i >= t.size:
            break
    for tt, vv in zip(t[i:], v[i:], strict=True):
        tracker.update(int(tt), float(vv))
    assert [e.to_dict() for e in tracker.episodes] == whole
    assert math.isfinite(sum(e["travel_mm"] for e in whole))
