"""The online pipeline gives what the offline path gives; stages, triggers, recalibration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import DAVIS240C
from evslip.errors import ConfigError
from evslip.io import read_events
from evslip.runtime.pipeline import Pipeline
from evslip.runtime.runlog import RunLogWriter, read_runlog
from evslip.runtime.stages import TASK_PRESETS, Stage, TaskScript
from runtime.helpers import commands_of, offline_reference, run_replay
from runtime.synthetic import slip_recording

SYN_TASK = TaskScript(sampling_us=300_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0,
                      edge_range=(0.0, 60.0), corner_range=(0.0, 10.0))


@pytest.fixture(scope="module")
def synthetic():
    return slip_recording(seed=3)


def _check_same(pipeline, log_path, res, commands):
    log = read_runlog(log_path)
    w = log.windows
    assert w["start_us"].tolist() == res.windows.start_us.tolist()
    for name in ("raw", "edge", "corner", "on", "off"):
        assert w[name].tolist() == getattr(res.windows, name).tolist(), name
    assert w["slip"].tolist() == res.decisions.slip.tolist()
    assert pipeline.episodes == res.episodes
    assert log.episode_list() == res.episodes
    th = pipeline.thresholds
    assert (th.raw, th.edge, th.corner, th.sbias) == \
        (res.thresholds.raw, res.thresholds.edge, res.thresholds.corner, res.thresholds.sbias)
    assert commands_of(pipeline) == commands
    assert [(int(r["t_us"]), float(r["force_pct"])) for r in log.commands] == \
        commands


@pytest.mark.parametrize("threads", [1, 2])
def test_synthetic_slip_same_as_offline(synthetic, tmp_path, threads):
    res, commands = offline_reference(synthetic, SYN_TASK)
    assert len(res.episodes) == 1 and len(commands) == 2  # the test can fail: a slip is there
    log = RunLogWriter(tmp_path / "run.h5", window_us=500)
    pipeline = run_replay(synthetic, SYN_TASK, log=log, feature_threads=threads)
    assert pipeline.features.threads == threads
    pipeline.close()
    assert pipeline.features._worker is None  # closing the pipeline stops the worker thread
    _check_same(pipeline, tmp_path / "run.h5", res, commands)
    onset = pipeline.commands[1]
    # the force is raised in the window in which the slip was seen
    assert onset.window_start_us == res.episodes[0].start_us
    assert onset.t_us == onset.window_start_us + 500


@pytest.mark.parametrize("threads", [1, 2])
def test_real_recording_same_as_offline(shared_data, tmp_path, threads):
    ea = read_events(shared_data / "davis240c" / "shapes_rotation" / "events.txt")
    task = TaskScript(sampling_us=10_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0)
    res, commands = offline_reference(ea, task)
    assert len(res.episodes) >= 2
    log = RunLogWriter(tmp_path / "run.h5", window_us=500)
    pipeline = run_replay(ea, task, log=log, feature_threads=threads)
    pipeline.close()
    _check_same(pipeline, tmp_path / "run.h5", res, commands)


@settings(max_examples=8, deadline=None)
@given(cuts=st.lists(st.integers(1, 26_000), min_size=1, max_size=12, unique=True),
       advance=st.booleans())
def test_results_do_not_depend_on_chunking(synthetic, cuts, advance):
    ev = synthetic.events
    reference = run_replay(synthetic, SYN_TASK)
    p = Pipeline(SYN_TASK, geometry=synthetic.geometry)
    bounds = [0, *sorted(cuts), ev.size]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        chunk = ev[a:b]
        until = int(chunk["t"][-1]) if advance and chunk.size else None
        p.feed(chunk, until_us=until)
    p.finish()
    assert p.episodes == reference.episodes
    assert commands_of(p) == commands_of(reference)
    assert p.n_windows == reference.n_windows


def test_external_triggers_drive_the_stages(synthetic):
    ev = synthetic.events
    t0 = int(ev["t"][0])
    task = TASK_PRESETS["external"]
    p = Pipeline(task, geometry=synthetic.geometry)
    with pytest.raises(ConfigError, match="not been sampled"):
        p.trigger("MONITORING")
    first = ev[ev["t"] < t0 + 100_000]
    p.feed(first)
    assert p.stage == Stage.IDLE
    t_sampling = p.trigger("SAMPLING")
    assert (t_sampling - t0) % 500 == 0 and t_sampling > int(first["t"][-1])
    p.feed(ev[(ev["t"] >= t0 + 100_000) & (ev["t"] < t0 + 300_000)])
    assert p.stage == Stage.SAMPLING
    t_mon = p.trigger("MONITORING")
    p.feed(ev[ev["t"] >= t0 + 300_000])
    p.finish()
    kinds = [(c.stage, c.reason) for c in p.machine.history]
    assert kinds == [(Stage.SAMPLING, "trigger"), (Stage.GRASPING, "trigger"),
                     (Stage.MONITORING, "trigger"), (Stage.DONE, "end")]
    assert p.machine.history[1].t_us == t_mon
    assert p.commands[0].reason == "grasp" and p.commands[0].force_pct == task.min_force_pct
    assert len(p.episodes) == 1 and p.episodes[0].start_us >= t_mon
    assert p.sampler.n_windows == (t_mon - t_sampling) // 500
    with pytest.raises(Exception, match="finished"):
        p.feed(ev[:1])


def test_recalibration_on_demand_keeps_the_grasp(synthetic):
    ev = synthetic.events
    t0 = int(ev["t"][0])
    p = Pipeline(SYN_TASK, geometry=synthetic.geometry)
    p.feed(ev[ev["t"] < t0 + 350_000])
    assert p.stage == Stage.MONITORING
    first_thresholds = p.thresholds
    t_recal = p.recalibrate(20_000)
    p.feed(ev[ev["t"] >= t0 + 350_000])
    p.finish()
    stages = [(c.stage, c.reason) for c in p.machine.history]
    assert (Stage.SAMPLING, "recalibrate") in stages
    assert stages[-2] == (Stage.MONITORING, "time")
    assert p.machine.history[-2].t_us == t_recal + 20_000
    assert p.thresholds is not first_thresholds
    assert [c.reason for c in p.commands].count("grasp") == 1
    assert len(p.episodes) == 1  # the slip at 400 ms is still caught after re-sampling


def test_force_only_increases_and_respects_the_cap(synthetic):
    task = TaskScript(sampling_us=300_000, grasp_us=0, min_force_pct=5.0, max_force_pct=12.0,
                      edge_range=(0.0, 60.0), corner_range=(0.0, 10.0))
    p = run_replay(synthetic, task)
    forces = [c.force_pct for c in p.commands if c.sent]
    assert forces == sorted(forces) and max(forces) == 12.0  # capped, not the controller's


def test_a_timed_grasp_leaves_with_the_chunk_that_reaches_its_time(synthetic):
    # the grasp is due at the end of sampling: it must go out in the result of the feed whose
    # horizon reaches that time, not one window later (the command's latency would grow by a
    # window); the windows and decisions stay those of the offline path (tests above)
    ev = synthetic.events
    p = Pipeline(SYN_TASK, geometry=synthetic.geometry)
    t0 = int(ev["t"][0])
    due = t0 + SYN_TASK.sampling_us
    before = ev[ev["t"] < due]
    first = p.feed(before, until_us=due)
    assert [c.reason for c in first.commands] == ["grasp"]
    assert [c.stage for c in first.stage_changes][-2:] == [Stage.GRASPING, Stage.MONITORING]
    assert first.stage_changes[-1].t_us == due and p.stage == Stage.MONITORING
    rest = p.feed(ev[ev["t"] >= due])
    assert all(c.reason != "grasp" for c in rest.commands)


def test_a_start_ahead_of_the_stream_is_not_applied_early():
    # the origin comes from start_us, which the stream has not reached: nothing starts, and
    # the end of the stream ends an IDLE task
    import numpy as np

    from evslip.core import DAVIS240C, EVENT_DTYPE

    task = TaskScript(approach="baseline", start_us=1_000_000, sampling_us=20_000, grasp_us=0)
    p = Pipeline(task, geometry=DAVIS240C)
    ev = np.zeros(3, EVENT_DTYPE)
    ev["t"] = [10, 20, 30]
    first = p.feed(ev)
    assert first.stage_changes == [] and p.stage == Stage.IDLE
    last = p.finish()
    assert [(c.previous, c.stage) for c in last.stage_changes] == [(Stage.IDLE, Stage.DONE)]


def test_a_sampling_stage_too_short_to_calibrate_is_refused_up_front():
    from evslip.core import DAVIS240C

    with pytest.raises(ConfigError, match="at least 5"):
        Pipeline(TaskScript(approach="baseline", sampling_us=2000, grasp_us=0),
                 geometry=DAVIS240C)
    Pipeline(TaskScript(approach="baseline", sampling_us=2500, grasp_us=0), geometry=DAVIS240C)


def test_a_trigger_time_the_stream_has_passed_is_refused(synthetic):
    ev = synthetic.events
    t0 = int(ev["t"][0])
    p = Pipeline(SYN_TASK, geometry=synthetic.geometry)
    p.feed(ev[ev["t"] < t0 + 350_000])
    with pytest.raises(ConfigError, match="in the past"):
        p.recalibrate(20_000, t_us=t0 + 100_000)
    with pytest.raises(ConfigError, match="in the past"):
        p.trigger("DONE", t_us=t0 + 100_000)
    later = p.trigger("DONE", t_us=t0 + 400_000)
    assert later >= t0 + 400_000 and p.faults == []


def test_feature_threads_need_the_default_feature_detector():
    from evslip.features import make_detector

    with pytest.raises(ConfigError, match="uses no feature detector"):
        Pipeline(TaskScript(approach="baseline"), geometry=DAVIS240C, feature_threads=2)
    with pytest.raises(ConfigError, match="build the one you give"):
        Pipeline(TaskScript(), geometry=DAVIS240C, feature_threads=2,
                 feature_detector=make_detector("harris"))
    with pytest.raises(ConfigError, match="only the harris detector"):
        Pipeline(TaskScript(detector="arcstar"), geometry=DAVIS240C, feature_threads=2)
    with pytest.raises(ConfigError, match="threads must be 1 or 2"):
        Pipeline(TaskScript(), geometry=DAVIS240C, feature_threads=4)


def test_the_event_tap_sees_every_accepted_event_with_its_label(synthetic):
    seen_t, seen_lab = [], []

    def tap(events, labels):
        seen_t.append(events["t"].copy())
        seen_lab.append(labels.copy())

    tapped = run_replay(synthetic, SYN_TASK, event_tap=tap)
    plain = run_replay(synthetic, SYN_TASK)
    assert commands_of(tapped) == commands_of(plain)  # observing changes nothing
    t = np.concatenate(seen_t)
    assert t.tolist() == synthetic.events["t"].tolist()
    from evslip.features import make_detector

    ref = make_detector(SYN_TASK.detector, preset=SYN_TASK.preset, geometry=synthetic.geometry)
    assert np.concatenate(seen_lab).tolist() == ref.process(synthetic.events)[0].tolist()


def test_the_event_tap_runs_once_the_chunks_windows_are_decided(synthetic):
    """An observer never sits between a chunk and its decisions: when the tap sees a chunk,
    the windows it closed are counted and their commands are sent."""
    from evslip.runtime.sources import ReplaySource

    seen = []
    pipeline = Pipeline(SYN_TASK, geometry=synthetic.geometry,
                        event_tap=lambda ev, lab: seen.append((pipeline.n_windows,
                                                               len(pipeline.commands))))
    sent = 0
    for packet in ReplaySource(synthetic, window_us=SYN_TASK.window_us):
        before = len(seen)
        step = pipeline.feed(packet.events, until_us=packet.until_us)
        sent += len(step.commands)
        if len(seen) > before:
            assert seen[-1] == (pipeline.n_windows, len(pipeline.commands))
    pipeline.finish()
    assert len(seen) > 100 and sent > 0


def test_a_failing_event_tap_is_switched_off_and_the_loop_goes_on(synthetic):
    calls = []

    def tap(events, labels):
        calls.append(len(events))
        raise RuntimeError("viewer gone")

    tapped = run_replay(synthetic, SYN_TASK, event_tap=tap)
    assert len(calls) == 1 and tapped.event_tap is None
    assert [f.kind for f in tapped.faults].count("observer") == 1
    assert commands_of(tapped) == commands_of(run_replay(synthetic, SYN_TASK))
    with pytest.raises(ConfigError, match="event_tap"):
        Pipeline(SYN_TASK, geometry=synthetic.geometry, event_tap=5)


def test_monitoring_asked_right_after_the_grasp_follows_it(synthetic):
    """GRASPING then MONITORING asked back to back while sampling (the grasp not applied
    yet): both take effect at the next boundary; the noise sampled so far is not 'none'."""
    ev = synthetic.events
    t0 = int(ev["t"][0])
    p = Pipeline(TASK_PRESETS["external"], geometry=synthetic.geometry)
    p.trigger("SAMPLING")
    p.feed(ev[ev["t"] < t0 + 300_000])
    assert p.stage == Stage.SAMPLING
    t_grasp = p.trigger("GRASPING")
    t_mon = p.trigger("MONITORING")
    assert t_mon == t_grasp
    p.feed(ev[ev["t"] >= t0 + 300_000])
    p.finish()
    kinds = [(c.stage, c.reason) for c in p.machine.history]
    assert kinds[:3] == [(Stage.SAMPLING, "trigger"), (Stage.GRASPING, "trigger"),
                         (Stage.MONITORING, "trigger")]
    assert p.thresholds is not None and len(p.episodes) == 1
