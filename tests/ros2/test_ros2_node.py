"""evslip-ros2 against the real ROS 2 middleware (rclpy + Fast DDS from PyPI, loopback only).

Each test starts the node in its own process (``python -m evslip.ros2.node --ros-args
--params-file ...``) and a second rclpy process, ``ros2_player.py``, which plays serialized
event messages into it and records everything it publishes. Recordings: the shared ROS 2 bags
(``test_events_1/``: Prophesee EVT3 ``event_camera_msgs/EventPacket``; ``test_events_2/``:
iniVation ``libcaer_cmp``), their raw CDR bytes published as they are, and a simulated
``lift-slip`` trial (evslip's simulator, seeded) as ``dvs_msgs/EventArray``. The node's windows,
thresholds, slip episodes and commands (run log and topics) must equal those of ``evslip run``
on the same recording, in process. A second test drives the node through its services and
feeds it corrupt packets, a publisher that stops (windows closed by the stall clock) and one
that restarts with later time bases.

Every process gets its own ROS domain (claimed with a lock file, so concurrent runs on the
machine never share one) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; every process started
here is stopped by its PID in ``finally``. Skipped, with the reason, without the ``[ros2]``
extra or the generated interface packages (``make ros2`` installs both).
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import signal
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from evslip.core import EventArray, SensorGeometry
from evslip.ros import common
from evslip.ros2 import env as ros2_env

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
DATA = REPO.parent / "shared" / "data" / "ros"
PLAYER = HERE / "ros2_player.py"
ROS2 = REPO / "src" / "evslip" / "ros2"

pytestmark = pytest.mark.ros2

_MISSING = ros2_env.missing()
needs_ros2 = pytest.mark.skipif(_MISSING is not None, reason=f"ROS 2: {_MISSING}")

#: The task of the equality runs: 0.2 s sampling, 20 ms grasp, then monitoring (timed: the
#: same event-time transitions in the node and in process).
SAMPLING_US, GRASP_US, MIN_FORCE = 200_000, 20_000, 10.0
#: forward_command gripper of the simulated run: 2 joints, value = force % / 100.
SCALE = 0.01


# --------------------------------------------------------------------------- helpers
class Domain:
    """A ROS domain id nobody else on this machine uses while the lock file is held."""

    def __init__(self) -> None:
        folder = Path(os.environ.get("TMPDIR", "/tmp")) / "evslip-ros2-domains"
        folder.mkdir(exist_ok=True)
        start = os.getpid() % 90
        for k in range(90):
            ident = 10 + (start + k) % 90  # 10..99 (Fast DDS ports stay below 65535)
            fh = open(folder / f"{ident}.lock", "w")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                continue
            self.id, self._fh = ident, fh
            return
        raise RuntimeError("no free ROS domain id")

    def release(self) -> None:
        self._fh.close()


def _env(tmp: Path, domain: Domain) -> dict[str, str]:
    env = ros2_env.ros2_environ()
    env.update(ROS_DOMAIN_ID=str(domain.id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_HOME=str(tmp / "ros_home"), ROS_LOG_DIR=str(tmp / "ros_log"),
               PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range above says it
    env.pop("ROS_STATIC_PEERS", None)
    return env


def _stop(proc: subprocess.Popen | None, timeout: float = 20.0) -> None:
    """SIGINT (the node finishes its task), then SIGKILL of the group made for it; by PID."""
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout)
        return
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(5)


def _outputs(tmp: Path) -> str:
    text = []
    for name in ("node.out", "player.out"):
        p = tmp / name
        if p.exists():
            text.append(f"--- {name}:\n" + p.read_text(errors="replace")[-4000:])
    return "\n".join(text)


def _write_frames(path: Path, frames: list[tuple[int, bytes]]) -> None:
    with open(path, "wb") as fh:
        for t_last, raw in frames:
            fh.write(struct.pack("<Iq", len(raw), t_last) + bytes(raw))


def bag_frames(folder: Path) -> tuple[list[tuple[int, bytes]], SensorGeometry, str]:
    """The event messages of a ROS 2 bag as recorded (CDR bytes) with each one's newest event
    time, the sensor and the encoding."""
    from evslip.io.rosbag import EVENT_TYPES, _Bag

    bag = _Bag(folder)
    try:
        conns = bag.find(None, EVENT_TYPES, "event")
        raws = [bytes(raw) for _, _, raw in bag.messages(conns)]
    finally:
        bag.close()
    dec = common.EventDecoder("packet", 2)
    width, height = dec.size_of(raws[0])
    dec.geometry = SensorGeometry(width, height)
    frames, last = [], -1
    for raw in raws:
        ev = dec.decode(raw)
        last = int(ev["t"][-1]) if ev.size else last
        frames.append((last, raw))
    return frames, dec.geometry, dec.encoding


def sim_frames(ea: EventArray, shift_us: int = 0) -> list[tuple[int, bytes]]:
    """The simulated events as ROS 2 ``dvs_msgs/EventArray`` messages of 1 ms."""
    from evslip.io.rosbag_writer import serialize_event_array

    ev = ea.events.copy()
    ev["t"] += shift_us
    t0, t_end = int(ev["t"][0]), int(ev["t"][-1])
    edges = np.arange(t0, t_end + 1000, 1000)
    idx = np.searchsorted(ev["t"], edges)
    frames = []
    for seq, (a, b) in enumerate(zip(idx[:-1], idx[1:], strict=True)):
        if b > a:
            raw, _ = serialize_event_array(ev[a:b], ea.geometry, ros_version=2, seq=seq)
            frames.append((int(ev["t"][b - 1]), raw))
    return frames


@pytest.fixture(scope="module")
def simulated():
    pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")
    from evslip.sim.scenarios import make_scenario
    from evslip.sim.simulation import Simulation

    scenario = make_scenario("lift-slip", seed=3, sampling_s=0.25, duration_s=0.5)
    result = Simulation(scenario, seed=scenario.seed).run_open_loop()
    return EventArray(result.events, result.geometry, {"format": "simulated"})


def evslip_run(recording, task, log_path: Path):
    """What ``evslip run RECORDING --speed max`` does, in process: the pipeline and its log."""
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.runlog import RunLogWriter, read_runlog
    from evslip.runtime.runner import run
    from evslip.runtime.sources import ReplaySource

    source = ReplaySource(recording, speed=None, window_us=task.window_us)
    log = RunLogWriter(log_path, task=task.to_dict(), width=source.geometry.width,
                       height=source.geometry.height, window_us=task.window_us)
    pipe = Pipeline(task, geometry=source.geometry, log=log)
    report = run(source, pipe)
    assert report.status == "complete"
    return pipe, read_runlog(log_path)


def _params_file(path: Path, params: dict) -> Path:
    lines = ["evslip:", "  ros__parameters:"]
    for k, v in params.items():
        lines.append(f"    {k}: {json.dumps(v)}")
    path.write_text("\n".join(lines) + "\n")
    return path


def run_node(tmp: Path, params: dict, plan: dict, *, timeout_s: float = 90.0,
             extra_args: tuple[str, ...] = ()) -> tuple[dict, int]:
    """Start the node and the player, wait for the player, stop the node (SIGINT); returns
    what the player recorded and the node's exit code."""
    domain = Domain()
    env = _env(tmp, domain)
    pfile = _params_file(tmp / "params.yaml", params)
    plan_path, out_path = tmp / "plan.json", tmp / "player.json"
    plan = dict(plan, timeout_s=timeout_s - 10)
    plan_path.write_text(json.dumps(plan))
    node = player = None
    node_out, player_out = open(tmp / "node.out", "wb"), open(tmp / "player.out", "wb")
    try:
        node = subprocess.Popen(
            [sys.executable, "-m", "evslip.ros2.node", "--ros-args", "--params-file", str(pfile),
             *extra_args], env=env, cwd=tmp, stdout=node_out, stderr=subprocess.STDOUT,
            start_new_session=True)
        player = subprocess.Popen([sys.executable, str(PLAYER), str(plan_path), str(out_path)],
                                  env=env, cwd=tmp, stdout=player_out,
                                  stderr=subprocess.STDOUT, start_new_session=True)
        try:
            player.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail("the player did not finish\n" + _outputs(tmp))
        assert node.poll() is None, "the node died\n" + _outputs(tmp)
        _stop(node)
        code = node.returncode
    finally:
        for proc in (player, node):
            _stop(proc)
        node_out.close()
        player_out.close()
        domain.release()
    assert out_path.exists(), _outputs(tmp)
    got = json.loads(out_path.read_text())
    assert got["complete"], _outputs(tmp)
    return got, code


WINDOW = {name: i for i, name in enumerate(common.WINDOW_FIELDS)}


def _compare(run, expected_log, got, tmp) -> None:
    """The node's run log and topics against the in-process run."""
    from numpy.testing import assert_array_equal

    assert run.status == "complete", _outputs(tmp)
    mine, ref = run.windows, expected_log.windows
    assert len(mine) == len(ref), (len(mine), len(ref))
    for name in ("start_us", "end_us", "stage", "raw", "edge", "corner", "on", "off", "slip",
                 "s_raw", "s_edge", "s_corner", "onset"):
        assert_array_equal(mine[name], ref[name], err_msg=name)
    np.testing.assert_array_equal(np.nan_to_num(mine["force_pct"], nan=-1),
                                  np.nan_to_num(ref["force_pct"], nan=-1))
    for table in ("thresholds", "episodes", "stages"):
        assert getattr(run, table).tolist() == getattr(expected_log, table).tolist(), table
    keep = ("t_us", "window_start_us", "force_pct", "proposed_pct", "status", "attempts")
    assert run.commands[list(keep)].tolist() == expected_log.commands[list(keep)].tolist()
    # what the node published: the windows it closed while the data flowed, as in process.
    # (Each is checked by its start: DDS discovery may match a volatile topic a little late,
    # and the last ones, closed by the stop, may be cut off from the player.)
    pub = np.array(got["windows"], dtype=np.float64)
    row = {int(s): i for i, s in enumerate(ref["start_us"].tolist())}
    idx = np.array([row[int(s)] for s in pub[:, WINDOW["start_us"]]])
    assert len(set(idx.tolist())) == len(idx) and len(idx) >= 0.9 * len(ref), (len(idx), len(ref))
    for name in ("end_us", "stage", "slip", "raw", "edge", "corner", "on", "off"):
        assert pub[:, WINDOW[name]].astype(np.int64).tolist() == \
            ref[name][idx].astype(np.int64).tolist(), name
    force = np.nan_to_num(ref["force_pct"][idx], nan=-1.0)
    np.testing.assert_allclose(pub[:, WINDOW["force_pct"]], force)
    counts = np.array(got["counts"])
    cidx = np.searchsorted(ref["end_us"], counts[:, 0].astype(np.int64))
    assert (ref["end_us"][cidx] == counts[:, 0]).all() and len(cidx) >= 0.9 * len(ref)
    assert counts[:, 1:].astype(np.int64).tolist() == \
        np.stack([ref["raw"], ref["edge"], ref["corner"]], 1)[cidx].tolist()
    # thresholds: on the topic, and in every MONITORING window they judged
    th = expected_log.thresholds
    assert np.allclose(got["thresholds"], [[r["raw"], r["edge"], r["corner"]] for r in th])
    mon = pub[:, WINDOW["stage"]] == 3
    if th.size and mon.any():
        assert np.allclose(pub[mon, WINDOW["raw_threshold"]], th["raw"][-1])
    assert np.isnan(pub[~mon, WINDOW["raw_threshold"]]).all()
    assert got["stage"] == ["IDLE", "SAMPLING", "GRASPING", "MONITORING"][:len(got["stage"])]
    sent = [float(r["force_pct"]) for r in expected_log.commands if r["status"] == 0]
    assert got["force"] == pytest.approx(sent)
    slips = [bool(s) for s in ref["slip"]]
    changes = [s for i, s in enumerate(slips) if i == 0 or s != slips[i - 1]]
    assert got["slip"] == changes[:len(got["slip"])] and len(got["slip"]) >= len(changes) - 1
    # the end-to-end latency: per window on the topic, the summary in the log and on ~/latency
    lat = pub[:, WINDOW["latency_us"]]
    assert np.isfinite(lat).mean() > 0.9 and (lat[np.isfinite(lat)] > 0).all()
    transport = run.summary["transport"]
    e2e = transport["end_to_end_latency"]
    assert e2e["windows"] == len(mine) and 0 < e2e["p50_us"] <= e2e["p99_us"] <= e2e["max_us"]
    assert got["latency"] and got["latency"][-1][0] > 0
    assert transport["corrupt_messages"] == 0 and transport["publish_errors"] == 0
    finite = np.isfinite(mine["latency_us"])
    assert finite.mean() > 0.9 and (mine["latency_us"][finite] > 0).all()


CASES = {
    "evt3": "test_events_1",        # metavision_driver's encoding (Prophesee, 640 x 480)
    "libcaer_cmp": "test_events_2",  # libcaer_driver's (iniVation DAVIS 346)
    "sim-dvs": None,                 # dvs_msgs/EventArray of the simulated lift-slip
}


# --------------------------------------------------------------------------- tests
@needs_ros2
@pytest.mark.parametrize("case", list(CASES))
def test_node_matches_evslip_run(tmp_path, case, request):
    from evslip.runtime.runlog import read_runlog
    from evslip.runtime.stages import TASK_PRESETS

    task = dataclasses.replace(TASK_PRESETS["paper"], sampling_us=SAMPLING_US,
                               grasp_us=GRASP_US, min_force_pct=MIN_FORCE)
    params = {"sampling_us": SAMPLING_US, "grasp_us": GRASP_US,
              "min_force_pct": int(MIN_FORCE),  # an int in YAML for a double: accepted
              "qos_reliability": "reliable", "stall_timeout_s": 60.0,
              "log": str(tmp_path / "node_run.h5"), "latency_every": 500}
    plan = {"qos": "reliable"}
    if CASES[case] is None:
        ea = request.getfixturevalue("simulated")
        frames, geometry, recording = sim_frames(ea), ea.geometry, ea
        params.update(events_type="dvs", events_topic="/dvs/events", gripper="forward_command",
                      gripper_controller="gripper_controller", gripper_joints=2,
                      gripper_scale=SCALE)
        plan.update(type="dvs", topic="/dvs/events",
                    forward_topic="/gripper_controller/commands")
    else:
        folder = DATA / CASES[case]
        if not folder.is_dir():
            pytest.skip(f"{folder} is not there (../shared/data)")
        frames, geometry, encoding = bag_frames(folder)
        assert encoding == case
        recording = folder
        plan.update(type="packet", topic="/event_camera/events")
    params.update(width=geometry.width, height=geometry.height)
    _write_frames(tmp_path / "frames.bin", frames)
    expected, expected_log = evslip_run(recording, task, tmp_path / "expected.h5")
    last_end = int(expected_log.windows["end_us"][-1])
    t_last = max(t for t, _ in frames)
    # every window ending at or before the newest event is closed while the data flow
    wait_end = max(e for e in expected_log.windows["end_us"].tolist() if e <= t_last)
    n_stream = int(np.count_nonzero(expected_log.windows["end_us"] <= t_last))
    slips = expected_log.windows["slip"][:n_stream].astype(bool)
    n_slip_changes = 1 + int(np.count_nonzero(slips[1:] != slips[:-1]))
    sent = [c.force_pct for c in expected.commands if c.sent]
    plan.update(frames=str(tmp_path / "frames.bin"),
                steps=[{"publish": [0, len(frames)]}, {"wait_window_end": wait_end},
                       # (transient local: they come, however late discovery matched them)
                       {"wait_count": {"windows": n_stream, "counts": n_stream,
                                       "slip": n_slip_changes, "force": len(sent),
                                       "stage": 4,
                                       "thresholds": len(expected_log.thresholds),
                                       "latency": 1}}])
    if CASES[case] is None:
        plan["steps"].append({"wait_forward": sum(c.sent for c in expected.commands)})
    got, code = run_node(tmp_path, params, plan)
    assert code == 0, _outputs(tmp_path)
    run = read_runlog(tmp_path / "node_run.h5")
    assert int(run.windows["end_us"][-1]) == last_end
    assert run.summary["transport"]["publish_errors"] == 0, _outputs(tmp_path)
    _compare(run, expected_log, got, tmp_path)
    assert run.summary["transport"]["messages"] == len(frames)
    if CASES[case] is None:
        # the simulated box slips: detected, and the grip raised through the forward command
        # controller (2 joints, force / 100)
        assert expected.episodes and len(got["force"]) >= 2
        sent = [c.force_pct for c in expected.commands if c.sent]
        assert got["forward"] == [[f * SCALE] * 2 for f in sent]


@needs_ros2
def test_services_faults_and_restart(tmp_path):
    """A task file driven by services (and a controller file); corrupt packets, a publisher
    that stops (1 s) and restarts; the grasp command goes to a control_msgs/action/GripperCommand
    server."""
    folder = DATA / "test_events_2"
    if not folder.is_dir():
        pytest.skip(f"{folder} is not there (../shared/data)")
    from evslip.io.rosbag import packet_fields
    from evslip.runtime.runlog import read_runlog

    frames, geometry, _ = bag_frames(folder)
    _write_frames(tmp_path / "frames.bin", frames)
    good = frames[10][1]
    w, h, tb, enc, big, data = packet_fields(good, 2)
    # corrupt payloads: (1) a payload cut to an odd length (not whole words), (2) bytes that
    # are no EventPacket at all
    at = np.frombuffer(data, np.uint8).ctypes.data - np.frombuffer(good, np.uint8).ctypes.data
    cut = (good[:at - 4] + struct.pack("<I", len(data) - 1) + bytes(data[:-1])
           + good[at + len(data):])
    junk = bytes(range(7, 250, 3)) * 3
    half = len(frames) // 2
    t_half = frames[half - 1][0]
    plan = {
        "type": "packet", "topic": "/event_camera/events", "qos": "best_effort",
        "windows": False, "counts": False,  # (a light player: the run log has the windows)
        "frames": str(tmp_path / "frames.bin"),
        "steps": [
            {"call": "grasp"},            # refused: nothing sampled (and no event yet)
            {"call": "start_sampling"},   # accepted before the first event (no width/height)
            {"publish": [0, half], "pace": 1.0},
            {"raw": bytes(cut).hex()}, {"raw": junk.hex()},
            {"wait_faults": 2},
            {"call": "grasp"}, {"wait_stage": "GRASPING"},
            {"call": "start_monitoring"}, {"wait_stage": "MONITORING"},
            {"sleep": 1.0},               # the publisher stops: the stall clock closes windows
            {"new_publisher": True},      # ... and restarts, its clock later than the stall's
            {"publish": [half, len(frames)], "pace": 1.0, "shift_time_base_ns": "auto"},
            {"call": "recalibrate"}, {"wait_stage": "SAMPLING", "count": 2},
            {"call": "stop"}, {"wait_stage": "DONE"},
        ]}
    plan["action_server"] = "/gripper_controller/gripper_cmd"
    plan["steps"].insert(plan["steps"].index({"wait_stage": "GRASPING"}) + 1, {"wait_goals": 1})
    data = REPO / "src" / "evslip" / "data"
    params = {"task": str(data / "task_external.toml"),  # a task file, and a controller file
              "controller": str(data / "paper_controller.toml"),
              # (a stall clock longer than the player's pauses on a loaded machine, which
              # would otherwise make its next events late, hence dropped)
              "min_force_pct": 12.5, "stall_timeout_s": 0.3,
              "log": str(tmp_path / "node_run.h5"), "gripper": "action",
              "gripper_action": "/gripper_controller/gripper_cmd", "gripper_scale": 2.0,
              "gripper_offset": 1.0, "gripper_position": 0.01}
    got, code = run_node(tmp_path, params, plan)
    assert code == 0, _outputs(tmp_path)
    calls = got["calls"]
    assert [c[0] for c in calls] == ["grasp", "start_sampling", "grasp", "start_monitoring",
                                     "recalibrate", "stop"]
    assert calls[0][1:] == [False, "no event received yet"]
    assert calls[1][1:] == [True, "SAMPLING from the first window"]
    assert all(c[1] for c in calls[2:]), calls
    assert calls[2][2].startswith("GRASPING from t = ")
    # the two corrupt messages: counted, reported, skipped; the node went on
    assert len(got["faults"]) == 2 and all("corrupt" in f for f in got["faults"])
    run = read_runlog(tmp_path / "node_run.h5")
    assert run.status == "complete", _outputs(tmp_path)
    assert run.task["name"] == "external-example" and run.task["max_force_pct"] == 80.0
    assert run.task["controller"].endswith("paper_controller.toml")
    transport = run.summary["transport"]
    assert transport["corrupt_messages"] == 2
    # best effort, as the drivers publish: a message may be lost on the way (none usually is)
    assert 0.9 * len(frames) <= transport["messages"] <= len(frames)
    assert transport["encoding"] == "libcaer_cmp"
    stages = [int(s) for s in run.stages["stage"]]
    assert stages[:3] == [1, 2, 3] and stages[-1] == 4 and 1 in stages[3:]  # recalibrated
    assert got["stage"][:4] == ["IDLE", "SAMPLING", "GRASPING", "MONITORING"]
    assert got["stage"][-1] == "DONE"
    # the grasp command went to the GripperCommand action (max_effort = 12.5 * 2 + 1) and to
    # ~/grip_force
    assert got["force"][0] == pytest.approx(12.5)
    assert got["goals"][0] == pytest.approx([0.01, 26.0])
    # the stall: windows closed by the wall clock between the two halves, empty, never slip
    win = run.windows
    (shift_ns,) = got["shifts"]
    t0_second = frames[half][0] + shift_ns // 1000
    gap = win[(win["start_us"] > t_half) & (win["end_us"] <= t0_second - 500_000)]
    assert len(gap) > 1000 and gap["raw"].max() == 0 and not gap["slip"].any()
    # the restarted publisher's events came in and were counted
    after = win[win["start_us"] >= t0_second]
    assert len(after) > 100 and after["raw"].sum() > 0
    assert run.summary["dropped_backwards"] == 0


@needs_ros2
def test_generated_interfaces_match_upstream():
    """The generated EventPacket has the RIHS01 type hash the recording's metadata names."""
    meta = (DATA / "test_events_1" / "metadata.yaml")
    if not meta.exists():
        pytest.skip("../shared/data/ros/test_events_1 is not there")
    want = [ln.split(":", 1)[1].strip() for ln in meta.read_text().splitlines()
            if "type_description_hash" in ln][0]
    desc = json.loads((ros2_env.msgs_prefix() / "share" / "event_camera_msgs" / "msg" /
                       "EventPacket.json").read_text())
    assert desc["type_hashes"][0]["hash_string"] == want


def test_help_needs_no_ros_graph(tmp_path):
    """``evslip-ros2 --help`` prints the parameters without rclpy, a graph or the env."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "AMENT", "LD_"))}
    proc = subprocess.run([sys.executable, "-m", "evslip.ros2.node", "--help"],
                          capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for p in common.params_for(2):
        assert f"  {p.name} (" in proc.stdout
    assert "--params-file" in proc.stdout


def test_launch_and_params_examples_name_declared_parameters():
    """The launch file and the example parameter file use only the node's parameters."""
    names = {p.name for p in common.params_for(2)}
    root = ET.parse(ROS2 / "launch" / "evslip.launch.xml").getroot()
    (exe,) = root.findall("executable")
    cmd = exe.get("cmd").split()
    assert cmd[:3] == ["$(var", "evslip)", "--ros-args"]
    assert {a.get("name") for a in root.findall("arg")} >= {"evslip", "params", "task"}
    used = {cmd[i + 1].split(":=")[0] for i, a in enumerate(cmd) if a == "-p"}
    assert used and used <= names, used - names
    yaml_text = (ROS2 / "launch" / "evslip.params.yaml").read_text()
    keys = {ln.strip().split(":")[0] for ln in yaml_text.splitlines()
            if ln.startswith("    ") and ":" in ln and not ln.strip().startswith("#")}
    assert keys and keys <= names, keys - names
