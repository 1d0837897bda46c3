"""The F/T onset method on the simulator's own ``load`` trials (issue 4 item 5 / issue 6).

A ``load`` trial grasps, lifts, holds and then drops a 200 g weight on the box. The grasp /
lift / stop change the tangential load too; the F/T method must re-arm after each and report the
drop-induced slip as the trial's onset, within the detection tolerance of the simulator's truth.
"""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")

from evslip.core import EventArray  # noqa: E402
from evslip.detection.groundtruth import onsets_from_wrench  # noqa: E402
from evslip.detection.metrics import Tolerance  # noqa: E402
from evslip.detection.pipeline import detect  # noqa: E402
from evslip.sim.scenarios import make_scenario  # noqa: E402
from evslip.sim.simulation import Simulation  # noqa: E402

TOL = Tolerance()
SAMPLING_S = (0.05, 0.95)  # inside the scenario's motion-free sampling phase (0-1 s)


def until_after_drop(seed: int, after_s: float) -> float:
    """Simulated seconds to run a load trial: its drop (seeded) plus ``after_s``."""
    return make_scenario("load", seed=seed).drop.time_s + after_s


def drop_onset(truth: dict) -> int:
    return [t for t in truth["slip_onsets_us"] if t >= truth["drop_us"]][0]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_ft_onset_is_the_drop_slip_not_the_lift(seed):
    sim = Simulation("load", seed=seed, vision=False)
    res = sim.run_open_loop(until_after_drop(seed, 0.3))
    onset = drop_onset(res.truth)
    force = onsets_from_wrench(res.wrench, (50_000, 950_000))
    assert force.onsets_us.size >= 2, force.onsets_us  # the lift is a load change as well
    assert -TOL.before_us <= force.slip_onset_us - onset <= TOL.after_us, (force.onsets_us, onset)
    # an abrupt drop, measured within a few ms (the F/T samples at 1 kHz)
    assert abs(force.slip_onset_us - onset) <= 3_000, (force.slip_onset_us, onset)
    assert force.onsets_us[-1] == force.slip_onset_us


def test_detect_classifies_a_simulated_load_trial_tp():
    sim = Simulation("load", seed=3)
    res = sim.run_open_loop(until_after_drop(3, 0.2))
    onset = drop_onset(res.truth)
    result = detect(EventArray(res.events, res.geometry), approach="feature",
                    sampling=SAMPLING_S, wrench=res.wrench)
    assert abs(result.force.slip_onset_us - onset) <= 3_000, (result.force.onsets_us, onset)
    assert result.trial.label == "TP", (result.trial, [e.start_us for e in result.episodes], onset)
    assert result.to_json()["ft"]["slip_onset_us"] == result.force.slip_onset_us
