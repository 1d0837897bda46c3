"""evslip-ros against a real ROS 1 master: a simulated slip in, slip and grip out.

Simulates a short ``lift-slip`` trial with evslip's own simulator (MuJoCo physics, the marker
seen through the finger, the DAVIS 240C pixel model; seeded, made inside the test run, nothing
stored): 0.25 s of quiet sampling, then the arm lifts the box with a 3 % grip, too little, and
the fingers slide along it. Starts ``roscore`` on 127.0.0.1 on a free port, the node (this
venv's Python; it finds Debian's rospy itself) with the ``external`` task, and a player under
the system Python that drives the stages through the node's ``~start_sampling`` / ``~grasp`` /
``~start_monitoring`` services, publishes the simulated events as ``dvs_msgs/EventArray`` and
the simulated F/T samples as ``geometry_msgs/WrenchStamped`` (on the node's ``~wrench_topic``,
in time order with the events) and records what the node publishes. The node's slip onset
must be the window in which the in-process pipeline sees the slip start on the same events,
and hold the simulator's ground-truth slip onset or follow it by at most 30 ms; its run log
must hold every F/T sample sent. Every process started here is stopped by its PID in
``finally``. Skipped, with the reason, when ROS 1 (with ``geometry_msgs``) or the simulator
(``mujoco``) is not installed.

Nothing is assumed about speed (the machine may be loaded; the node may lag behind the
player's real-time pace): the player calls a stage once the node has caught up with what was
published, so each call takes effect at the window boundary after the last event published;
the node's stall clock is set far above any scheduling delay, so that it never fires while
data flows (it would close windows early and drop the events after them); every wait is for a
state, with a generous timeout; the assertions are on results (windows, episodes, commands,
the F/T samples), against the in-process pipeline on the same events.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tests.ros.test_ros1_tools import start_roscore

from evslip.core import EventArray
from evslip.io.rosbag_writer import serialize_event_array
from evslip.runtime.pipeline import Pipeline
from evslip.runtime.runlog import RunLogWriter, read_runlog
from evslip.runtime.stages import TaskScript

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
SYSTEM_PYTHON = "/usr/bin/python3"
MSGDEFS = REPO / "src" / "evslip" / "runtime" / "ros1_msgs.py"

pytestmark = pytest.mark.ros


def _ros_missing() -> str | None:
    if shutil.which("roscore") is None:
        return "roscore not found (Debian: apt-get install ros-core)"
    if not os.path.exists(SYSTEM_PYTHON):
        return f"{SYSTEM_PYTHON} not found"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", _PROBE], capture_output=True, text=True,
                           timeout=30)
    if probe.returncode:
        missing = probe.stdout.strip() or "rospy"
        return (f"Debian's {missing} is not importable by the system Python (apt-get install "
                "python3-rospy python3-genpy python3-std-msgs python3-geometry-msgs)")
    return None


#: Prints the first module the player needs that the system Python cannot import.
_PROBE = """
import importlib, sys
for name in ("rospy", "genpy", "std_msgs.msg", "geometry_msgs.msg"):
    try:
        importlib.import_module(name)
    except ImportError:
        print(name)
        sys.exit(1)
"""


def _stop(proc: subprocess.Popen | None, timeout: float = 60.0) -> None:
    """SIGINT (clean ROS shutdown), then SIGKILL; by PID (and the group we created for it)."""
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout)
        return
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the session started for it: its own children
    except ProcessLookupError:
        pass
    proc.wait(5)


#: The simulated trial: ``lift-slip`` shortened to a 0.25 s sampling stage and 0.5 s in all
#: (the scenario's own ``sampling_s`` / ``duration_s`` parameters; the physics is untouched).
#: Seed 3 starts the lift 126 ms after sampling, so the box slips from ~0.40 s: a quiet
#: sampling stage, a grasp and ~100 ms of slip, simulated in ~1.5 s (warm numba cache).
SCENARIO = {"name": "lift-slip", "seed": 3, "sampling_s": 0.25, "duration_s": 0.5}
#: The detector needs edges *and* corners (the paper's approach): in this trial the first
#: corners come ~20 ms after the marker starts to move, so that is the slack allowed after
#: the ground-truth onset.
ONSET_SLACK_US = 30_000
#: The node's ``~stall_timeout_s``: silence after which its stall clock advances time. Far
#: above any gap between two messages while data flows (a descheduled player or node, the
#: player waiting for the node to catch up before a stage call), so that it only fires after
#: the data; then it closes the silent windows (``STALL_TIMEOUT_S`` worth at once).
STALL_TIMEOUT_S = 2.0
#: Generous bounds for processes on a loaded machine (failures, not expectations).
START_TIMEOUT_S = 120.0
PLAYER_TIMEOUT_S = 180.0


@pytest.fixture(scope="module")
def simulated():
    """``(events as an EventArray, the simulator's ground truth, the scenario, the F/T
    samples)``."""
    reason = _ros_missing()
    if reason:
        pytest.skip(reason)
    pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")
    from evslip.sim.scenarios import make_scenario
    from evslip.sim.simulation import Simulation

    params = dict(SCENARIO)
    scenario = make_scenario(params.pop("name"), **params)
    # as `evslip simulate` does: open loop, the DAVIS 240C noise preset
    result = Simulation(scenario, seed=scenario.seed).run_open_loop()
    ea = EventArray(result.events, result.geometry,
                    {"format": "simulated", "scenario": scenario.name, "seed": scenario.seed})
    return ea, result.truth, scenario, result.wrench


def _outputs(folder: Path) -> str:
    text = []
    for name in ("node.out", "player.out"):
        path = folder / name
        if path.exists():
            text.append(f"--- {name}:\n" + path.read_text(errors="replace")[-3000:])
    return "\n".join(text)


#: Every stage waits for the node's services (the node runs with ``_task:=external``); the
#: grasp force is the trial's 3 % grip.
TASK = TaskScript(name="external", sampling_us=None, grasp_us=None, min_force_pct=3.0,
                  max_force_pct=90.0)
#: The player calls ``~grasp`` when the trial's sampling stage ends, ``~start_monitoring``
#: this much later (event time), well before the lift.
MONITOR_AFTER_GRASP_US = 30_000
_EFFECTIVE = re.compile(r"^(\w+) from t = (\d+) us$")
#: Silent windows (after the last event's) the player waits for before ``~stop``.
SILENT_WINDOWS = 100
#: Where the player publishes the F/T samples (the node's ``~wrench_topic``).
WRENCH_TOPIC = "/ft"
#: One F/T sample as the player reads it: ``<q6d`` (time in us, forces in N, torques in N m).
WRENCH_ROW = np.dtype([("t", "<i8"), ("fx", "<f8"), ("fy", "<f8"), ("fz", "<f8"),
                       ("tx", "<f8"), ("ty", "<f8"), ("tz", "<f8")])


def _expected(ea: EventArray, calls: list, log_path: Path) -> Pipeline:
    """The same task in-process, triggered at the window boundaries the node's services
    answered, so its windows, episodes and commands must equal the node's."""
    triggers = []
    for name, ok, message in calls:
        m = _EFFECTIVE.match(message) if ok else None
        if m and name != "stop":
            triggers.append((m.group(1), int(m.group(2))))
    pipe = Pipeline(TASK, geometry=ea.geometry, log=RunLogWriter(log_path, window_us=500))
    assert pipe.trigger("SAMPLING") is None  # the node answered "from the first window"
    ev = ea.events
    done = 0
    for stage, t_eff in triggers:
        upto = int(np.searchsorted(ev["t"], t_eff))
        pipe.feed(ev[done:upto], until_us=t_eff)
        done = upto
        assert pipe.trigger(stage, t_eff) == t_eff
    pipe.feed(ev[done:])
    pipe.finish()
    pipe.close()
    return pipe


@pytest.mark.parametrize("threads", [1, 2])
def test_node_reports_slip_and_commands_the_grip(tmp_path, simulated, threads):
    ea, truth, scenario, wrench = simulated
    ev = ea.events
    sampling_end_us = truth["sampling_us"][1]
    lift_us = round(scenario.moves[0].start_s * 1e6)
    # the trial itself: nothing moves while sampling, the box slips once the lift starts
    assert truth["slip_onsets_us"], truth["slip_episodes"]
    truth_onset = truth["slip_onsets_us"][0]
    assert sampling_end_us < lift_us <= truth_onset
    assert int(np.count_nonzero(ev["t"] < sampling_end_us)) < 1000  # sensor noise only
    t0, t_end = int(ev["t"][0]), int(ev["t"][-1])
    # the last window the in-process pipeline closes (the one before the last event's; checked)
    last_window = t0 + (t_end - t0) // 500 * 500 - 500
    # the player waits for the node's stall clock to close silent windows up to this one
    silent_until = t0 + ((t_end - t0) // 500 + SILENT_WINDOWS) * 500

    frames = tmp_path / "events.bin"
    with open(frames, "wb") as fh:
        edges = np.arange(t0, t_end + 1000, 1000)
        idx = np.searchsorted(ev["t"], edges)
        for seq, (a, b) in enumerate(zip(idx[:-1], idx[1:], strict=True)):
            if b > a:
                buff, _ = serialize_event_array(ev[a:b], ea.geometry, ros_version=1, seq=seq)
                fh.write(struct.pack("<IQ", len(buff), int(ev["t"][b - 1])) + buff)
    # the F/T model's samples over the whole trial, for the player to publish as WrenchStamped
    assert len(wrench) > 400 and np.all(np.diff(wrench["t"]) > 0), wrench["t"][[0, -1]]
    wrench_rows = tmp_path / "wrench.bin"
    wrench.astype(WRENCH_ROW).tofile(wrench_rows)

    log_path = tmp_path / "node_run.h5"
    out_path = tmp_path / "player.json"
    core = node = player = None
    node_out = open(tmp_path / "node.out", "wb")
    player_out = open(tmp_path / "player.out", "wb")
    try:
        core, env = start_roscore(tmp_path, START_TIMEOUT_S)
        node = subprocess.Popen(
            [sys.executable, "-m", "evslip.ros.node", "__name:=evslip", "_task:=external",
             f"_min_force_pct:={TASK.min_force_pct}", f"_max_force_pct:={TASK.max_force_pct}",
             f"_width:={ea.geometry.width}", f"_height:={ea.geometry.height}",
             f"_log:={log_path}", f"_wrench_topic:={WRENCH_TOPIC}",
             f"_stall_timeout_s:={STALL_TIMEOUT_S}",
             f"_feature_threads:={threads}"],  # 2: e-Harris on a worker thread as well
            env=env, cwd=REPO, stdout=node_out, stderr=subprocess.STDOUT,
            start_new_session=True)
        player = subprocess.Popen(
            [SYSTEM_PYTHON, str(HERE / "ros_player.py"), str(frames), str(out_path),
             "--msgdefs", str(MSGDEFS), "--last-window-us", str(last_window),
             "--grasp-at-us", str(sampling_end_us),
             "--monitor-at-us", str(sampling_end_us + MONITOR_AFTER_GRASP_US),
             "--silent-until-us", str(silent_until), "--window-us", "500",
             "--wrench", str(wrench_rows), "--wrench-topic", WRENCH_TOPIC,
             "--timeout", str(PLAYER_TIMEOUT_S)],
            env=env, cwd=tmp_path, stdout=player_out, stderr=subprocess.STDOUT,
            start_new_session=True)
        deadline = time.monotonic() + PLAYER_TIMEOUT_S + 30
        while player.poll() is None:  # (a node that died fails the test at once)
            if node.poll() is not None:
                pytest.fail(f"the node exited ({node.returncode}) while the player ran\n"
                            + _outputs(tmp_path))
            if time.monotonic() > deadline:
                pytest.fail(f"the player did not finish within {PLAYER_TIMEOUT_S + 30:g} s\n"
                            + _outputs(tmp_path))
            time.sleep(0.2)
        assert player.returncode == 0, _outputs(tmp_path)
        _stop(node)
        assert node.returncode == 0, _outputs(tmp_path)
    finally:
        for proc in (player, node, core):
            _stop(proc)
        node_out.close()
        player_out.close()

    got = json.loads(out_path.read_text())
    assert got["complete"], _outputs(tmp_path)
    assert got["stop"]["success"], got["stop"]
    calls = got["calls"]
    assert [c[0] for c in calls] == ["grasp", "start_sampling", "grasp", "start_monitoring",
                                     "stop"]
    refused = calls[0]
    assert not refused[1] and "not been sampled" in refused[2], refused
    assert calls[1][1:] == [True, "SAMPLING from the first window"], calls[1]
    effective = [_EFFECTIVE.match(c[2]) for c in calls[2:4]]
    assert all(c[1] for c in calls[2:4]) and all(effective), calls
    t_grasp, t_monitor = (int(m.group(2)) for m in effective)
    # each takes effect at the window boundary after the last event published before the call
    # (the player waited until the node had caught up with it)
    after = got["called_after_us"]
    assert after[:2] == [None, None] and sampling_end_us <= after[2] < after[3], after
    assert [t_grasp, t_monitor] == [t0 + ((t - t0) // 500 + 1) * 500 for t in after[2:4]], \
        (calls, after)
    assert sampling_end_us < t_grasp < t_monitor < lift_us, calls

    expected = _expected(ea, calls, tmp_path / "expected.h5")
    expected_log = read_runlog(tmp_path / "expected.h5")
    assert int(expected.counter.next_start_us) - 500 == last_window
    onset = expected.episodes[0].start_us
    assert onset > t_monitor
    expected_forces = [c.force_pct for c in expected.commands if c.sent]
    assert len(expected_forces) == 2  # the grasp, then the slip
    windows = {w[0]: w for w in got["windows"]}
    first_slip = min(w[0] for w in got["windows"] if w[1])
    assert first_slip == onset, "slip must be reported in the window it starts in"
    # ... and that is the simulated slip: the window holding the ground-truth onset or one at
    # most ONSET_SLACK_US later; nothing is reported while sampling, grasping or before it
    assert truth_onset < onset + 500 <= truth_onset + ONSET_SLACK_US, (onset, truth_onset)
    assert expected_forces[0] == pytest.approx(scenario.grip_percent)
    assert expected_forces[1] > expected_forces[0]
    assert windows[onset][2] == 3  # MONITORING
    assert got["slips"][:2] == [False, True]
    assert got["forces"][:2] == pytest.approx(expected_forces)
    run = read_runlog(log_path)
    assert run.status == "complete"
    # the windows of the data, counted by the node exactly as in-process
    n = expected.n_windows
    mine = run.windows[:n]
    assert mine["start_us"].tolist() == sorted(windows)[:n]
    ref = expected_log.windows
    for name in ("start_us", "raw", "edge", "corner", "slip"):
        assert mine[name].tolist() == ref[name].tolist(), name
    assert [int(s) for s in run.stages["stage"]][:3] == [1, 2, 3]
    assert [r["force_pct"] for r in run.commands if r["status"] != 1] == \
        pytest.approx(expected_forces)
    assert run.episode_list()[0].start_us == onset
    # after the data the node closes silent windows by its stall clock: nothing in them
    silent = run.windows[run.windows["start_us"] > t_end]
    assert len(silent) >= SILENT_WINDOWS and silent["raw"].max() == 0
    assert silent["start_us"][0] == last_window + 1000  # (after the last event's window)
    assert np.all(np.diff(silent["start_us"]) == 500)
    # every F/T sample the player sent before ``~stop`` is in the log, in order: times (us) as
    # stamped, forces (N) and torques (N m) as sent
    sent = np.array([tuple(r) for r in got["wrench_sent"]], dtype=WRENCH_ROW)
    assert sent.tolist() == wrench.astype(WRENCH_ROW).tolist()  # all, before the stop
    logged = run.wrench
    assert len(logged) == len(sent)
    assert logged["t"].tolist() == sent["t"].tolist()
    for name in ("fx", "fy", "fz", "tx", "ty", "tz"):
        np.testing.assert_allclose(logged[name], sent[name], rtol=np.finfo(np.float32).eps,
                                   atol=1e-9, err_msg=name)
