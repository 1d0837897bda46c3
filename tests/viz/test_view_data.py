"""The .rrd of real runs holds the expected entities with the expected values, read back with
Rerun's own reader: a closed-loop simulated lift-slip (live view against its run log), its run
log and its simulator folder (counts, thresholds and slip as ``evslip detect``; the truth), and
the real ROS bag ``../shared/data/ros/test_events_1.bag`` against ``evslip detect``'s output."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("rerun")

from evslip.cli.main import main  # noqa: E402
from evslip.runtime.runlog import read_runlog  # noqa: E402
from evslip.viz import rerun_view as rv  # noqa: E402

CHANNELS = ("raw", "edge", "corner")


def _check_counts_against_windows(scalars, start_us, counts, window_us, origin_us):
    t_end = np.asarray(start_us, dtype=np.int64) + window_us - origin_us
    for ch in CHANNELS:
        t, v = scalars[f"counts/{ch}/count"]
        np.testing.assert_array_equal(t, t_end)
        np.testing.assert_array_equal(v, np.asarray(counts[ch], dtype=float))


def _episode_lane(states, entity):
    lane = states.get(entity, [])
    starts = [t for t, s in lane if s]
    ends = [t for t, s in lane if not s]
    return starts, ends


@pytest.fixture(scope="module")
def live_lift_slip(tmp_path_factory):
    """``evslip run sim:lift-slip``'s loop, shortened, with the live view and a run log."""
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.runlog import RunLogWriter
    from evslip.runtime.runner import run
    from evslip.runtime.sinks import SimulatedGripperSink
    from evslip.runtime.sources import SimulationSource
    from evslip.runtime.stages import TaskScript
    from evslip.sim.scenarios import make_scenario
    from evslip.sim.simulation import Simulation

    out = tmp_path_factory.mktemp("live")
    scenario = make_scenario("lift-slip", seed=0, duration_s=1.6, sampling_s=0.5)
    sim = Simulation(scenario, seed=0, scripted_grip=False)
    task = TaskScript(sampling_us=500_000, grasp_us=0, min_force_pct=scenario.grip_percent,
                      max_force_pct=100.0)
    source = SimulationSource(sim, window_us=task.window_us)
    log = RunLogWriter(out / "run.h5", task=task.to_dict(), source=source.metadata,
                       width=source.geometry.width, height=source.geometry.height,
                       window_us=task.window_us)
    pipeline = Pipeline(task, geometry=source.geometry, sink=SimulatedGripperSink(sim), log=log)
    # the view process (as evslip run --view-save); a queue that holds the whole run: the
    # comparison below needs every item (a real run keeps the default and may drop, counted)
    destination = rv.Destination(save=str(out / "live.rrd"), truth=True)
    # (normal priority: on a shared test machine an idle-priority view could starve; the
    # idle policy itself is tested in test_view_unit)
    watched = rv.view_run(pipeline, source, destination, queue_size=1 << 16,
                          low_priority=False)
    report = run(source, watched)
    assert report.status == "complete"
    return out, watched, pipeline


def test_live_view_of_simulated_lift_slip_equals_its_run_log(live_lift_slip):
    out, watched, pipeline = live_lift_slip
    assert watched.view_report == {"dropped": {"events": 0, "windows": 0, "ft": 0, "truth": 0},
                                   "error": None}
    log = read_runlog(out / "run.h5")
    w = log.windows
    sc = rv.read_rrd_scalars(out / "live.rrd")
    _check_counts_against_windows(sc, w["start_us"], w, log.window_us, 0)
    # the force in force after each window, as the run log has it (NaN before the grasp)
    t, force = sc["force/commanded"]
    known = np.isfinite(w["force_pct"])
    np.testing.assert_array_equal(t, w["start_us"][known] + log.window_us)
    np.testing.assert_array_equal(force, w["force_pct"][known])
    # the commands sent, at their times
    t, sent = sc["force/commands"]
    ok = log.commands["status"] != 1
    np.testing.assert_array_equal(t, log.commands["t_us"][ok])
    np.testing.assert_array_equal(sent, log.commands["force_pct"][ok])
    assert sent.max() > pipeline.task.min_force_pct  # the slip raised the grip
    # thresholds: on = Th (1 + S_bias), off = Th, on every monitored window
    th = log.thresholds[-1]
    monitored = w["stage"] == 3
    for ch in CHANNELS:
        t_on, on = sc[f"counts/{ch}/on"]
        np.testing.assert_array_equal(t_on, w["start_us"][monitored] + log.window_us)
        off = max(th[ch], th["floor"])
        np.testing.assert_allclose(on, off * (1 + th["sbias"]))
        np.testing.assert_allclose(sc[f"counts/{ch}/off"][1], off)
    # the slip lane: one StateChange per episode start and end, as the run log's episodes
    states = rv.read_rrd_states(out / "live.rrd")
    starts, ends = _episode_lane(states, "state/slip")
    assert starts == [int(e["start_us"]) for e in log.episodes]
    assert [s for _, s in states["state/stage"]] == ["SAMPLING", "MONITORING", "DONE"][:len(
        states["state/stage"])]
    # the truth: the true slip starts before the detected one, the actual force follows the
    # command upwards, the F/T is there
    true_starts, _ = _episode_lane(states, "state/true_slip")
    assert true_starts and true_starts[0] <= starts[0]
    t_act, actual = sc["force/actual"]
    assert actual[t_act > log.commands["t_us"][ok][-1] + 200_000].min() > sent[0]
    assert {"ft/fx", "ft/fy", "ft/fz", "torque/tx", "torque/ty", "torque/tz",
            "truth/displacement_mm", "latency/processing_us"} <= set(sc)
    # the F/T as the run log has it, forces and torques
    for axis, entity in (("fx", "ft/fx"), ("tz", "torque/tz")):
        t_ft, v_ft = sc[entity]
        np.testing.assert_allclose(v_ft, log.wrench[axis])
    # the event images: one per 20 ms of event time, with features, and the marker's outline
    images = rv.read_rrd_images(out / "live.rrd")
    assert len(images) == 80  # 1.6 s / 20 ms
    assert any((img >= 3).any() for _, img in images)  # edges / corners drawn


def test_view_of_the_run_log_and_of_the_simulator_folder(live_lift_slip, tmp_path):
    out, _, _ = live_lift_slip
    # the run log alone gives the same series as the live view
    assert main(["view", str(out / "run.h5"), "--save", str(tmp_path / "log.rrd")]) == 0
    live, again = rv.read_rrd_scalars(out / "live.rrd"), rv.read_rrd_scalars(tmp_path / "log.rrd")
    for entity in [f"counts/{c}/{k}" for c in CHANNELS for k in ("count", "on", "off")] + [
            "force/commanded", "force/commands", "latency/processing_us"]:
        np.testing.assert_array_equal(again[entity][0], live[entity][0], err_msg=entity)
        np.testing.assert_array_equal(again[entity][1], live[entity][1], err_msg=entity)


@pytest.fixture(scope="module")
def sim_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "lift"
    assert main(["simulate", "lift-slip", "--duration", "1.6", "--sampling-s", "0.5", "--no-bag",
                 "--quiet", "--out", str(out)]) == 0
    return out


def test_view_of_a_simulator_folder_holds_detect_and_truth(sim_folder, tmp_path):
    rrd, js, windows = tmp_path / "sim.rrd", tmp_path / "d.json", tmp_path / "w.csv"
    assert main(["view", str(sim_folder), "--save", str(rrd)]) == 0
    assert main(["detect", str(sim_folder / "events.h5"), "--approach", "feature",
                 "--sampling-s", "0:0.5", "--out", str(js), "--windows", str(windows)]) == 0
    doc = json.loads(js.read_text())
    sc = rv.read_rrd_scalars(rrd)
    _check_detect(sc, rv.read_rrd_states(rrd), doc, windows, origin_us=0)
    truth = json.loads((sim_folder / "truth.json").read_text())
    starts, ends = _episode_lane(rv.read_rrd_states(rrd), "state/true_slip")
    # the true slip lane: the truth's episodes
    assert starts == [e["onset_us"] for e in truth["slip_episodes"]]
    assert ends == [e["end_us"] for e in truth["slip_episodes"] if e["end_us"] is not None]
    t, disp = sc["truth/displacement_mm"]
    assert disp[t < truth["slip_onsets_us"][0]].max() < 0.05
    assert disp[-1] > 1.0  # the fingers slid along the box
    with np.load(sim_folder / "truth.npz") as z:
        rows = z["truth"]
    t, actual = sc["force/actual"]
    np.testing.assert_array_equal(t, rows["t"])
    np.testing.assert_allclose(actual, rows["grip_actual_n"] / 40.0 * 100.0, rtol=1e-6)


def _check_detect(sc, states, doc, windows_csv, origin_us):
    with open(windows_csv, newline="") as fh:
        table = list(csv.DictReader(fh))
    start = np.array([int(r["start_us"]) for r in table], dtype=np.int64)
    counts = {ch: np.array([int(r[ch]) for r in table]) for ch in CHANNELS}
    _check_counts_against_windows(sc, start, counts, doc["window_us"], origin_us)
    monitored = start >= doc["sampling"]["end_us"]
    for ch in CHANNELS:
        t, on = sc[f"counts/{ch}/on"]
        np.testing.assert_array_equal(t, start[monitored] + doc["window_us"] - origin_us)
        np.testing.assert_allclose(on, doc["thresholds"]["on"][ch])
        np.testing.assert_allclose(sc[f"counts/{ch}/off"][1], doc["thresholds"]["off"][ch])
    starts, _ = _episode_lane(states, "state/slip")
    assert starts == [e["start_us"] - origin_us for e in doc["episodes"]]


def test_view_of_the_real_bag_equals_evslip_detect(shared_data, tmp_path):
    bag = shared_data / "ros" / "test_events_1.bag"
    rrd, js, windows = tmp_path / "bag.rrd", tmp_path / "d.json", tmp_path / "w.csv"
    args = ["--approach", "feature", "--sampling-s", "0:0.5"]
    assert main(["view", str(bag), "--save", str(rrd), *args]) == 0
    assert main(["detect", str(bag), *args, "--out", str(js), "--windows", str(windows)]) == 0
    doc = json.loads(js.read_text())
    assert doc["episodes"], "the bag moves after 0.5 s: slip episodes expected"
    sc = rv.read_rrd_scalars(rrd)
    _check_detect(sc, rv.read_rrd_states(rrd), doc, windows, origin_us=doc["origin_us"])
    images = rv.read_rrd_images(rrd)
    assert images and images[0][1].shape == (480, 640)  # the Prophesee sensor's size


def test_view_of_a_recording_streams_it_and_draws_what_the_whole_array_draws(tmp_path):
    """``evslip view FILE`` reads the recording chunk by chunk (twice: the detection, then
    the events with their labels), never whole; its event images equal those of the whole
    array logged at once, pixel for pixel, whatever the chunk size."""
    from evslip.core import EVENT_DTYPE, EventArray, SensorGeometry
    from evslip.detection.pipeline import detect
    from evslip.io import write_events

    rng = np.random.default_rng(11)
    geom = SensorGeometry(64, 48)
    ev = np.zeros(60_000, dtype=EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(0, 1_500_000, ev.size))
    ev["x"], ev["y"] = rng.integers(0, 64, ev.size), rng.integers(0, 48, ev.size)
    ev["p"] = rng.integers(0, 2, ev.size)
    path = tmp_path / "rec.h5"
    write_events(path, EventArray(ev, geom))
    whole = tmp_path / "whole.rrd"
    result = detect(EventArray(ev, geom), approach="feature", sampling=(0.0, 1.0))
    rec = rv.open_recording(save=whole)
    rv.log_detection(rec, EventArray(ev, geom), result)
    rec.disconnect()
    expected = rv.read_rrd_images(whole)
    assert len(expected) == 75  # (1.5 s of 20 ms images)
    for chunk_size in (777, 1 << 20):
        streamed = tmp_path / f"streamed{chunk_size}.rrd"
        rec = rv.open_recording(save=streamed)
        summary = rv.view_path(path, rec, reader_options={"chunk_size": chunk_size})
        rec.disconnect()
        assert summary["windows"] == result.windows.n_windows
        got = rv.read_rrd_images(streamed)
        assert [t for t, _ in got] == [t for t, _ in expected]
        for (_, a), (_, b) in zip(got, expected, strict=True):
            np.testing.assert_array_equal(a, b)
