"""The closed-loop simulator: determinism, chunking, events where the slip is, closed loop."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")

from evslip.core import EVENT_DTYPE, check_events  # noqa: E402
from evslip.errors import ConfigError, SimulationError  # noqa: E402
from evslip.sim.scenarios import make_scenario  # noqa: E402
from evslip.sim.simulation import Simulation  # noqa: E402

END_US = 700_000


@pytest.fixture(scope="module")
def scenario():
    # a short lift with too little grip: sampling 0.2 s, then the fingers slide up the box
    return make_scenario("lift-slip", seed=7, sampling_s=0.2, duration_s=1.0)


def _run(scenario, seed, cuts=None):
    sim = Simulation(scenario, seed=seed)
    steps = []
    for t in (cuts or []) + [END_US]:
        steps.append(sim.advance_to(t))
    ev = np.concatenate([s.events for s in steps])
    wr = np.concatenate([s.wrench for s in steps])
    tr = np.concatenate([s.truth_rows for s in steps])
    return sim, ev, wr, tr


@pytest.fixture(scope="module")
def reference(scenario):
    return _run(scenario, seed=11)


def test_same_seed_same_events_byte_for_byte_whatever_the_chunking(scenario, reference):
    _, ev, wr, tr = reference
    cuts = [1, 250, 333_333, 333_334, 410_017, 499_999]
    _, ev2, wr2, tr2 = _run(scenario, seed=11, cuts=cuts)
    assert ev.dtype == EVENT_DTYPE and check_events(ev) is None and len(ev) > 1000
    assert ev.tobytes() == ev2.tobytes()
    assert wr.tobytes() == wr2.tobytes()
    assert tr.tobytes() == tr2.tobytes()
    assert ev["t"].max() <= END_US and wr["t"].max() <= END_US and tr["t"].max() == END_US


def test_another_seed_gives_other_noise(scenario, reference):
    _, ev, _, _ = reference
    sim = Simulation(scenario, seed=12)
    other = sim.advance_to(300_000).events  # sampling + start of the lift: noise only
    mine = ev[ev["t"] <= 300_000]
    assert mine.tobytes() != other.tobytes()


def test_events_appear_when_the_box_slips(scenario, reference):
    sim, ev, _, tr = reference
    onsets = sim.truth_dict()["slip_onsets_us"]
    lift = scenario.moves[0]
    assert onsets and lift.start_s * 1e6 <= onsets[0] < lift.start_s * 1e6 + 60_000
    t0 = onsets[0]
    quiet = np.count_nonzero(ev["t"] < 200_000) / 200.0  # events per ms while sampling
    slip = np.count_nonzero((ev["t"] >= t0) & (ev["t"] < t0 + 20_000)) / 20.0
    assert slip > 50 * max(quiet, 1.0), (quiet, slip)
    # marker moved down in the image (fingers slide up the box): ON on top, OFF below
    burst = ev[(ev["t"] >= t0) & (ev["t"] < t0 + 50_000)]
    on_y = burst["y"][burst["p"] == 1].mean()
    off_y = burst["y"][burst["p"] == 0].mean()
    assert on_y < off_y
    assert tr["y_mm"][-1] > tr["y_mm"][0] + 1.0


def test_advance_and_command_errors(scenario):
    sim = Simulation(scenario, seed=1, vision=False)
    sim.advance_to(10_000)
    with pytest.raises(SimulationError):
        sim.advance_to(5_000)
    with pytest.raises(ConfigError):
        sim.command_grip(150.0)
    with pytest.raises(ConfigError):
        Simulation("juggling")
    sim.command_grip(50.0)
    step = sim.advance_to(200_000)
    assert step.truth_rows["grip_cmd_pct"][-1] == 50.0
    assert step.truth_rows["grip_actual_n"][-1] > 15.0
    assert step.events.size == 0 and sim.camera is None


def test_keyed_led_light_gives_the_events_of_exact_light():
    """The LED field interpolated between 2 ms key frames (the default) against the field
    evaluated at every frame: the same events up to a few in a thousand, same timing."""
    sc = make_scenario("noise", seed=2, duration_s=1.6)
    runs = [Simulation(sc, seed=2, light_period_us=p).advance_to(1_600_000).events
            for p in (0, 2000)]
    exact, keyed = runs
    assert sc.lighting.led.start_s < 1.4 and len(exact) > 2000
    assert abs(len(keyed) - len(exact)) <= 0.002 * len(exact)
    h_exact = np.histogram(exact["t"], bins=16, range=(1_000_000, 1_600_000))[0]
    h_keyed = np.histogram(keyed["t"], bins=16, range=(1_000_000, 1_600_000))[0]
    assert np.abs(h_keyed - h_exact).max() <= 0.02 * h_exact.max() + 5


def test_the_gripper_opens_at_its_microsecond():
    """Script times compare in whole microseconds: 1201000 * 1e-6 < 1.201 in floating point,
    so a float comparison opened the gripper a step (0.5 ms) late."""
    import dataclasses

    release_us = 1_201_000
    assert release_us * 1e-6 < release_us / 1e6  # the case
    sc = dataclasses.replace(make_scenario("noise", seed=1, duration_s=1.5, led=False),
                             release_s=release_us / 1e6)
    sim = Simulation(sc, seed=1, vision=False)
    before = sim.advance_to(release_us).truth_rows
    assert before["grip_actual_n"][-1] > 0
    rows = sim.advance_to(release_us + 500).truth_rows
    assert rows["grip_actual_n"][-1] < 0  # opening in the step starting at release_us
