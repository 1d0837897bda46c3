"""The parts of the online loop, each on its own (issue 19 item 3): the event gate, the stage
clock, the command channel with its retry policy, the force response; and the composition."""

from __future__ import annotations

import numpy as np
import pytest

from evslip.core import DAVIS240C, make_events
from evslip.detection.fused import FusedWindowDetector
from evslip.errors import ConfigError, GripperError, SourceError
from evslip.runtime.commands import CommandChannel, ForceResponse
from evslip.runtime.event_gate import EventGate
from evslip.runtime.faults import FaultLog
from evslip.runtime.latency import LatencyRecorder
from evslip.runtime.noise_calibration import NoiseCalibration
from evslip.runtime.pipeline import Pipeline
from evslip.runtime.runlog import COMMAND_FAILED, COMMAND_RETRIED, COMMAND_SENT
from evslip.runtime.stage_clock import StageClock
from evslip.runtime.stages import Stage, TaskScript

TASK = TaskScript(sampling_us=300_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0)


def _gate(on_backwards="drop", origin_us=None):
    faults = FaultLog()
    windows = FusedWindowDetector("baseline", 500, origin_us)
    return EventGate(DAVIS240C, None, windows, faults, on_backwards=on_backwards), faults


def test_gate_takes_a_clean_chunk_whole_and_drops_the_rest_with_faults():
    gate, faults = _gate()
    ev, lab = gate.admit(make_events([10, 20, 30], [1, 2, 3], [1, 1, 1], [1, 0, 1]))
    assert ev["t"].tolist() == [10, 20, 30] and lab is None and gate.t_max == 30
    # one event older than t_max, one outside the sensor, one with polarity 5
    bad = make_events([25, 40, 50, 60], [1, 300, 2, 3], [1, 1, 1, 1], [1, 1, 1, 1])
    bad["p"][2] = 5
    ev, _ = gate.admit(bad)
    assert ev["t"].tolist() == [60] and gate.t_max == 60
    assert (gate.dropped_backwards, gate.dropped_invalid, gate.n_events) == (1, 2, 4)
    assert [f.kind for f in faults.faults] == ["backwards", "invalid"]


def test_gate_floor_follows_the_horizon_and_the_policy_error_raises():
    gate, _ = _gate(on_backwards="error")
    gate.close_before(1_000)
    assert gate.floor() == (1_000, False)
    with pytest.raises(SourceError, match="backwards"):
        gate.admit(make_events([999], [1], [1], [1]))
    gate2, _ = _gate(origin_us=5_000)
    ev, _ = gate2.admit(make_events([4_000, 5_000], [1, 1], [1, 1], [1, 1]))
    assert ev["t"].tolist() == [5_000] and gate2.dropped_before_start == 1


def test_gate_refuses_what_is_not_events():
    gate, _ = _gate()
    with pytest.raises(SourceError, match="not events"):
        gate.admit(np.zeros(3))
    with pytest.raises(ConfigError, match="on_backwards"):
        _gate(on_backwards="ignore")


class Sink:
    name = "test"

    def __init__(self, fail: int) -> None:
        self.fail, self.sent = fail, []

    def send(self, force, t_us):
        if self.fail:
            self.fail -= 1
            raise GripperError("down")
        self.sent.append((t_us, force))

    def close(self):
        pass


def _channel(fail: int, retries: int = 2):
    faults = FaultLog()
    return CommandChannel(TASK, Sink(fail), LatencyRecorder(TASK.deadline), faults,
                          retries=retries, clock=None), faults


def test_channel_retries_at_once_then_at_the_next_window_then_every_100():
    ch, faults = _channel(fail=3 * 11 + 1)  # 11 windows of 3 failed attempts, then one more
    out = []
    ch.send(10.0, 10.0, 1_000, 500, out, "slip")
    assert out[-1].status == COMMAND_FAILED and out[-1].attempts == 3 and ch.force_pct is None
    assert ch.pending[-1] == 1_000 + TASK.window_us  # the next window
    t = 1_000
    for _ in range(9):
        t = ch.pending[-1]
        ch.retry_pending(t - 1, out)  # not due yet: nothing sent
        ch.retry_pending(t, out)
    assert out[-1].attempts == 30 and ch.pending[-1] == t + 100 * TASK.window_us
    ch.retry_pending(ch.pending[-1], out)
    assert out[-1].status == COMMAND_FAILED and out[-1].attempts == 33
    assert ch.pending[-1] - t == 2 * 100 * TASK.window_us
    ch.retry_pending(ch.pending[-1], out)
    assert out[-1].status == COMMAND_RETRIED and out[-1].attempts == 35
    assert ch.force_pct == 10.0 and ch.pending is None and ch.sink.sent[-1][1] == 10.0
    assert {f.kind for f in faults.faults} == {"gripper"}


def test_channel_guard_keeps_the_force_invariant():
    ch, faults = _channel(fail=0)
    out = []
    ch.send(20.0, 20.0, 0, 0, out, "grasp")
    assert out[-1].status == COMMAND_SENT and ch.force_pct == 20.0
    assert ch.guard(10.0, 1) is None  # never lower
    assert ch.guard(20.0, 2) is None  # nothing new
    assert ch.guard(95.0, 3) == TASK.max_force_pct  # clipped to the cap
    assert ch.guard(float("nan"), 4) is None
    assert [f.kind for f in faults.faults] == ["safety"] * 3


def test_force_response_holds_the_force_when_the_controller_fails():
    class Broken:
        def decide(self, edge, corner):
            raise RuntimeError("boom")

    from evslip.control import SafetyUnit

    ch, faults = _channel(fail=0)
    safety = SafetyUnit(TASK.min_force_pct, TASK.max_force_pct)
    response = ForceResponse(TASK, Broken(), safety, ch, faults)
    out = []
    response.grasp(0, out)
    response.slip(1_000, 40, 5, out)
    assert [c.reason for c in out] == ["grasp"] and ch.force_pct == TASK.min_force_pct
    assert faults.faults[-1].kind == "controller" and faults.faults[-1].t_us == 1_500


def test_stage_clock_queues_requests_at_window_boundaries():
    task = TaskScript(sampling_us=None, grasp_us=None)
    faults = FaultLog()
    windows = FusedWindowDetector("baseline", 500, 0)
    gate = EventGate(DAVIS240C, None, windows, faults)
    calibration = NoiseCalibration(task, windows, faults, None, 3)
    clock = StageClock(task, windows, gate, calibration, faults)
    assert clock.trigger("SAMPLING", 1_200) == 1_500  # rounded up to a window start
    assert clock.projected_stage() == Stage.SAMPLING and clock.stage == Stage.IDLE
    with pytest.raises(ConfigError, match="not been sampled"):
        clock.trigger("MONITORING")
    with pytest.raises(ConfigError, match="unknown stage"):
        clock.trigger("LUNCH")
    seen = []
    clock.apply_due(1_000, seen.extend)
    assert seen == [] and clock.bound == 1_500
    clock.apply_due(1_500, seen.extend)
    assert [c.stage for c in seen] == [Stage.SAMPLING] and clock.stage == Stage.SAMPLING


def test_the_pipeline_is_the_composition_of_its_parts():
    p = Pipeline(TASK, geometry=DAVIS240C)
    assert p.gate._windows is p.counter and p.stages.machine is p.machine
    assert p.response.channel is p.channel and p.processor.channel is p.channel
    assert p.faults is p._faults.faults and p.commands is p.processor.commands
    p.clock = lambda t_us: 0
    assert p.channel.clock is p.processor.clock is p.clock


def test_a_feature_pipeline_given_no_array_says_so():
    p = Pipeline(TASK, geometry=DAVIS240C)
    with pytest.raises(SourceError, match="a source gave list"):
        p.feed([1, 2, 3])
