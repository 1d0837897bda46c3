"""Fault injection: stalled source, time going backwards, failing gripper, failing controller,
Ctrl-C. And the force invariant under random faults."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import DAVIS240C, EVENT_DTYPE, EventArray
from evslip.errors import ControlError, GripperError, SourceError
from evslip.runtime.pipeline import Pipeline
from evslip.runtime.runlog import COMMAND_FAILED, COMMAND_RETRIED, RunLogWriter, read_runlog
from evslip.runtime.runner import LiveSession, run
from evslip.runtime.sinks import CallbackSink
from evslip.runtime.sources import WRENCH_DTYPE, QueueSource, ReplaySource
from evslip.runtime.stages import TaskScript
from runtime.helpers import commands_of, run_replay
from runtime.synthetic import slip_recording

TASK = TaskScript(sampling_us=300_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0,
                  edge_range=(0.0, 60.0), corner_range=(0.0, 10.0))


#: How long a test waits for a live session's state (its thread may wait long for a core on a
#: loaded machine) before it fails: nothing here assumes how fast the threads run.
WAIT_S = 60.0


def wait_for(condition, what: str) -> None:
    """Poll ``condition()`` until it holds; fail after ``WAIT_S`` with ``what``."""
    deadline = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < deadline, f"{what} (waited {WAIT_S:g} s)"
        time.sleep(0.005)


@pytest.fixture(scope="module")
def synthetic():
    return slip_recording(seed=3)


@pytest.fixture(scope="module")
def reference(synthetic):
    return run_replay(synthetic, TASK)


class FlakyGripper:
    """A gripper whose first ``fail`` commands are refused (fault injection)."""

    name = "flaky"

    def __init__(self, fail: int, error: type[Exception] = GripperError) -> None:
        self.fail, self.error = fail, error
        self.calls = 0
        self.accepted: list[float] = []

    def send(self, force_pct: float, t_us: int) -> None:
        self.calls += 1
        if self.calls <= self.fail:
            raise self.error(f"refused command {self.calls}")
        self.accepted.append(force_pct)

    def close(self) -> None:
        pass


def test_stalled_source_closes_windows_on_time_without_false_slip(synthetic):
    ev = synthetic.events
    t0 = int(ev["t"][0])
    p = Pipeline(TASK, geometry=synthetic.geometry)
    p.feed(ev[ev["t"] < t0 + 350_000])        # sampled, monitoring, then the camera stalls
    before = p.n_windows
    step = p.advance_to(t0 + 360_000)          # 10 ms of silence, told by the source's clock
    # the window holding the last events, then 20 silent ones
    assert len(step) == 21 and p.n_windows == before + 21
    assert step.counts.raw[1:].sum() == 0 and not step.slip.any()
    assert step.counts.end_us[-1] == t0 + 360_000  # closed on time
    assert p.episodes == [] and p.open_episode is None


@pytest.mark.parametrize("silence_ms", [40, 250])
def test_a_long_stall_in_a_slip_closes_silent_windows(synthetic, reference, silence_ms):
    # More silent windows than the counting bins hold (64): they once read past the bins and
    # came out with another window's counts or garbage, a spurious slip and a 90 % command.
    ev = synthetic.events
    onset = reference.episodes[0].start_us
    p = Pipeline(TASK, geometry=synthetic.geometry)
    part = ev[ev["t"] < onset + 3_000]  # into the slip, then the camera stalls
    edges = np.searchsorted(part["t"], np.arange(int(part["t"][0]), int(part["t"][-1]) + 1000,
                                                 1000))
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        p.feed(part[a:b])  # 1 ms packets, as a camera driver gives (the bins stay small)
    t_last = p._t_max
    step = p.advance_to(t_last + silence_ms * 1000)
    quiet = step.counts.start_us > t_last
    assert quiet.sum() >= silence_ms * 2 - 1
    for name in ("raw", "edge", "corner", "on", "off"):
        assert getattr(step.counts, name)[quiet].max() == 0, name
    assert not step.slip[quiet][1:].any()  # (the hysteresis may hold one window)
    assert len(p.episodes) == 1 and p.episodes[0].start_us == onset
    assert [c.force_pct for c in p.commands] == [c.force_pct for c in reference.commands][:2]


def test_stalled_live_source_advances_by_the_wall_clock(synthetic):
    ev = synthetic.events
    t0 = int(ev["t"][0])
    src = QueueSource(DAVIS240C, stall_timeout_s=0.02)
    p = Pipeline(TASK, geometry=DAVIS240C)
    steps = []
    session = LiveSession(p, src, on_step=steps.append).start()
    src.put(ev[ev["t"] < t0 + 350_000])
    wait_for(lambda: p.n_windows >= 699, "the data did not close its windows")
    # nothing arrives: a stalled driver; the stall clock closes windows past the data, by the
    # wall clock, however long each step takes to come
    wait_for(lambda: p.n_windows >= 699 + 100 and src.stalls > 0,
             "the stall clock did not close 100 windows past the data")
    with session.lock:
        assert p.n_slip_windows == 0 and p.episodes == []
    summary = session.stop()
    assert summary["slip_windows"] == 0 and session.status == "complete"
    starts = np.concatenate([s.counts.start_us for s in steps])
    raw = np.concatenate([s.counts.raw for s in steps])
    past = starts >= t0 + 350_000
    assert past.sum() >= 100 and raw[past].max() == 0  # empty


def test_stalled_camera_next_to_a_live_ft_stream_still_advances(synthetic):
    # F/T rows keep arriving (every 5 ms) while the camera is silent: the windows must still
    # close by the wall clock, and the F/T rows still reach the pipeline
    ev = synthetic.events
    t0 = int(ev["t"][0])
    src = QueueSource(DAVIS240C, stall_timeout_s=0.02)
    src.put(ev[:100])
    t_last = int(ev["t"][99])
    packets = []
    wrench = np.zeros(1, dtype=WRENCH_DTYPE)
    enough = threading.Event()  # the state the test waits for (set by the iterating side)
    fed = []

    def feed_ft():
        # 40 rows at least, then on until the windows advanced enough (however the threads
        # are scheduled), up to WAIT_S
        deadline = time.monotonic() + WAIT_S
        k = 0
        while (k < 40 or not enough.is_set()) and time.monotonic() < deadline:
            wrench["t"] = t0 + k * 5000
            src.put(QueueSource.NO_EVENTS, wrench.copy())
            k += 1
            time.sleep(0.005)
        fed.append(k)
        src.close()

    producer = threading.Thread(target=feed_ft, daemon=True)
    producer.start()
    for packet in src:
        packets.append(packet)
        if src.stalls >= 4 and packet.until_us is not None and packet.until_us - t_last >= 80_000:
            enough.set()
    producer.join(WAIT_S)
    assert not producer.is_alive() and enough.is_set(), "the stalled camera's windows stopped"
    advances = [pk.until_us for pk in packets if pk.until_us is not None]
    assert src.stalls >= 4 and len(advances) == src.stalls
    assert advances == sorted(advances) and advances[-1] - t_last >= 80_000
    assert sum(pk.wrench is not None and len(pk.wrench) for pk in packets) == fed[0] >= 40


def test_backwards_timestamps_are_dropped_and_reported(synthetic, reference):
    ev = synthetic.events.copy()
    t0 = int(ev["t"][0])
    # four events jump 50 ms back in time in the middle of the monitoring stage
    idx = np.flatnonzero(ev["t"] > t0 + 450_000)[:4]
    injected = ev.copy()
    injected["t"][idx] -= 50_000
    p = Pipeline(TASK, geometry=DAVIS240C)
    for pk in ReplaySource(injected, geometry=DAVIS240C, window_us=500, chunk_size=997):
        p.feed(pk.events, until_us=pk.until_us)
    p.finish()
    assert p.dropped_backwards == 4
    assert [f.kind for f in p.faults].count("backwards") >= 1
    clean = np.delete(ev, idx)
    expected = run_replay(EventArray(clean, DAVIS240C), TASK)
    assert p.episodes == expected.episodes and commands_of(p) == commands_of(expected)
    strict = Pipeline(TASK, geometry=DAVIS240C, on_backwards="error")
    with pytest.raises(SourceError, match="backwards"):
        strict.feed(injected)


def test_events_outside_the_sensor_are_dropped():
    ev = np.zeros(3, dtype=EVENT_DTYPE)
    ev["t"] = [1, 2, 3]
    ev["x"] = [1, 500, 2]
    p = Pipeline(TASK, geometry=DAVIS240C)
    p.feed(ev)
    assert p.dropped_invalid == 1 and p.n_events == 2
    assert p.faults[0].kind == "invalid"


def test_gripper_failure_is_retried(synthetic, reference):
    gripper = FlakyGripper(fail=2)
    p = run_replay(synthetic, TASK, sink=gripper, retries=2)
    grasp = p.commands[0]
    assert grasp.status == COMMAND_RETRIED and grasp.attempts == 3
    assert commands_of(p) == commands_of(reference)
    assert gripper.accepted == [f for _, f in commands_of(reference)]


class DownAfterGrasp(FlakyGripper):
    """Accepts the grasp, then refuses the next ``fail`` commands (a gripper going down)."""

    def send(self, force_pct: float, t_us: int) -> None:
        self.calls += 1
        if 1 < self.calls <= 1 + self.fail:
            raise GripperError("bus off")
        self.accepted.append(force_pct)


def test_gripper_down_holds_the_last_force_and_reports(synthetic, reference, tmp_path):
    # the grasp goes through; the gripper then refuses the slip command 5 times
    gripper = DownAfterGrasp(fail=5)
    log = RunLogWriter(tmp_path / "run.h5", window_us=500)
    p = run_replay(synthetic, TASK, sink=gripper, retries=1, log=log)
    p.close()
    statuses = [c.status for c in p.commands]
    # slip command: 2 attempts fail; the retry in the next window: 2 more; then 1 fails, 1 ok
    assert statuses.count(COMMAND_FAILED) == 2
    slip_force = commands_of(reference)[1][1]
    assert gripper.accepted == [TASK.min_force_pct, slip_force]
    assert p.force_pct == slip_force
    failed = [c for c in p.commands if c.status == COMMAND_FAILED]
    assert failed[0].t_us < failed[1].t_us  # retried in a later window
    got = read_runlog(tmp_path / "run.h5")
    assert [k for _, k, _ in got.fault_list()].count("gripper") == 2
    forces = got.windows["force_pct"]
    monitored = forces[np.isfinite(forces)]
    assert np.all(np.diff(monitored) >= 0)  # held, never lowered, while the gripper was down
    held = got.windows[(got.windows["start_us"] >= failed[0].window_start_us)
                       & (got.windows["end_us"] <= failed[1].t_us)]
    assert np.all(held["force_pct"] == TASK.min_force_pct)


@pytest.mark.parametrize("per_packet, offset_us", [(1, 0), (2, 0), (2, 500), (3, 1000)])
def test_a_long_gripper_outage_is_retried_whatever_the_packet_size(synthetic, reference,
                                                                    per_packet, offset_us):
    # 12 failed windows (past the 10 after which retries thin out to every 100 windows), then
    # the gripper is back: the command must go through however many windows each feed closes
    ev = synthetic.events
    t0 = int(ev["t"][0])
    gripper = DownAfterGrasp(fail=36)  # 12 windows of 3 attempts
    p = Pipeline(TASK, geometry=synthetic.geometry, sink=gripper, retries=2)
    step_us = 500 * per_packet
    edges = list(range(t0 + offset_us, int(ev["t"][-1]) + step_us, step_us))
    for a, b in zip([t0] + edges[:-1], edges, strict=True):
        p.feed(ev[(ev["t"] >= a) & (ev["t"] < b)], until_us=b)
    p.finish()
    slip_force = commands_of(reference)[1][1]
    assert gripper.accepted == [TASK.min_force_pct, slip_force]
    failed = [c.t_us for c in p.commands if not c.sent]
    assert len(failed) == 12 and all(b > a for a, b in zip(failed, failed[1:], strict=False))


def test_gripper_bug_is_handled_like_a_failure(synthetic):
    p = run_replay(synthetic, TASK, sink=FlakyGripper(fail=10**6, error=RuntimeError), retries=0)
    assert p.force_pct is None and all(not c.sent for c in p.commands)
    assert {f.kind for f in p.faults} == {"gripper-bug"}


def test_controller_error_holds_the_force(synthetic, reference):
    class BrokenController:
        def decide(self, edge, corner):
            raise ControlError("inputs out of the universe")

    p = run_replay(synthetic, TASK, controller=BrokenController())
    assert commands_of(p) == commands_of(reference)[:1]     # the grasp only
    assert p.force_pct == TASK.min_force_pct
    assert [f.kind for f in p.faults] == ["controller"]
    assert p.episodes == reference.episodes                 # detection goes on


def test_ctrl_c_stops_cleanly_and_flushes_the_log(synthetic, tmp_path):
    source = ReplaySource(synthetic, window_us=500)

    class Interrupted:
        clock = None

        def __iter__(self):
            for i, pk in enumerate(source):
                if i == 700:
                    raise KeyboardInterrupt
                yield pk

        def close(self):
            source.close()

    log = RunLogWriter(tmp_path / "run.h5", window_us=500, flush_every_s=60)
    p = Pipeline(TASK, geometry=DAVIS240C, log=log)
    report = run(Interrupted(), p)
    assert report.status == "interrupted" and p.closed
    got = read_runlog(tmp_path / "run.h5")
    assert got.status == "interrupted" and got.windows.size == p.n_windows >= 699
    assert got.summary["windows"] == p.n_windows


@settings(max_examples=25, deadline=None)
@given(outputs=st.lists(st.one_of(st.none(), st.floats(0, 150), st.just(float("nan"))),
                        min_size=1, max_size=30),
       failures=st.lists(st.booleans(), min_size=1, max_size=30))
def test_force_never_decreases_nor_exceeds_the_cap(outputs, failures):
    # Baseline approach (no features): quiet and busy windows alternate -> many slip onsets.
    rng = np.random.default_rng(len(outputs))
    n_windows = 40 + 2 * len(outputs)
    parts = []
    for k in range(n_windows):
        n = 1 if k < 40 or k % 2 else 60
        t = k * 500 + np.sort(rng.integers(0, 500, n))
        parts.append(t)
    t = np.concatenate(parts)
    ev = np.zeros(t.size, dtype=EVENT_DTYPE)
    ev["t"] = t
    ev["x"] = rng.integers(0, 240, t.size)
    it = iter(outputs)

    class Scripted:
        def decide(self, edge, corner):
            value = next(it, 50.0)
            if value is not None and value != value:
                raise ControlError("NaN")
            return value

    fails = iter(failures)
    sent = []

    def gripper(force, t_us):
        if next(fails, False):
            raise GripperError("refused")
        sent.append(force)

    task = TaskScript(approach="baseline", sampling_us=20_000, grasp_us=0, min_force_pct=10.0,
                      max_force_pct=70.0)
    p = Pipeline(task, geometry=DAVIS240C, controller=Scripted(), sink=CallbackSink(gripper),
                 retries=0)
    p.feed(ev)
    p.finish()
    assert sent == sorted(sent) and all(f <= 70.0 for f in sent)
    assert all(c.force_pct <= 70.0 for c in p.commands)


def test_ctrl_c_during_the_warm_up_still_closes_everything(tmp_path):
    class CtrlCInWarmup:  # a SIGINT landing while warmup() runs (it calls decide once)
        def decide(self, edge, corner):
            raise KeyboardInterrupt

    closed = []

    class Sink(CallbackSink):
        def close(self):
            closed.append("sink")

    class Source(ReplaySource):
        def close(self):
            closed.append("source")

    ev = slip_recording(seed=2, duration_us=20_000).events
    task = TaskScript(approach="baseline", sampling_us=5000, grasp_us=0)
    log = RunLogWriter(tmp_path / "run.h5", window_us=500)
    p = Pipeline(task, geometry=DAVIS240C, log=log, controller=CtrlCInWarmup(),
                 sink=Sink(lambda force, t: None))
    report = run(Source(EventArray(ev, DAVIS240C), window_us=500), p)
    assert report.status == "interrupted" and p.closed
    assert sorted(closed) == ["sink", "source"]
    assert read_runlog(tmp_path / "run.h5").status == "interrupted"


def test_a_live_session_reports_a_transition_applied_by_a_call_closing_no_window():
    from evslip.runtime.stages import TASK_PRESETS

    seen = []
    src = QueueSource(DAVIS240C, stall_timeout_s=None)
    p = Pipeline(TASK_PRESETS["external"], geometry=DAVIS240C)
    session = LiveSession(p, src, on_step=seen.append).start()
    ev = slip_recording(seed=2, duration_us=20_000).events
    t0 = int(ev["t"][0])
    session.trigger("SAMPLING")
    src.put(ev[ev["t"] < t0 + 4_900])
    wait_for(lambda: p.n_events == int(np.sum(ev["t"] < t0 + 4_900)),
             "the live session did not take the events")
    with session.lock:
        seen.append(p.advance_to(t0 + 5_000))
    session.trigger("GRASPING")
    # only events of the window still open: the grasp is applied, no window closes
    src.put(ev[(ev["t"] >= t0 + 5_000) & (ev["t"] < t0 + 5_400)])
    session.stop()
    reasons = [c.reason for step in seen for c in step.commands]
    assert reasons.count("grasp") == 1
    stages = [c.stage.name for step in seen for c in step.stage_changes]
    assert "GRASPING" in stages and stages[-1] == "DONE"


def test_a_failing_step_callback_does_not_stop_the_live_loop():
    calls = []

    def on_step(step):
        calls.append(len(step))
        if len(calls) <= 3:
            raise RuntimeError("publisher closed")

    ev = slip_recording(seed=2, duration_us=50_000).events
    src = QueueSource(DAVIS240C, stall_timeout_s=None)
    p = Pipeline(TaskScript(approach="baseline", sampling_us=5_000, grasp_us=0),
                 geometry=DAVIS240C)
    session = LiveSession(p, src, on_step=on_step).start()
    for k in range(0, len(ev), 500):
        src.put(ev[k:k + 500])
    session.stop()
    assert session.status == "complete" and session.error is None
    assert session.callback_errors == 3 and "publisher" in str(session.callback_error)
    assert p.n_events == len(ev) and len(calls) > 3
