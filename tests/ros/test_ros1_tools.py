"""evslip-ros with the stock ROS 1 tools of Debian (issue 16, item 4).

- ``evslip-ros --help`` works without a master;
- the node takes ``event_camera_msgs/EventPacket`` (``_events_type:=packet``, what
  metavision_driver publishes in ROS 1): the shared ROS 1 bag ``test_events_1.bag`` (EVT3)
  played as recorded gives the windows, thresholds, episodes and commands of ``evslip run`` on
  the same bag;
- ``rosservice call /evslip/start_sampling`` is accepted before the first event (no
  ``_width``/``_height``), ``rosservice call /evslip/stop`` answers;
- ``rostopic echo`` decodes the counts, thresholds and latency topics (standard types: Debian's
  ``geometry_msgs`` / ``std_msgs``), and the run log reports the end-to-end latency.

Every process started here is stopped by its PID in ``finally``; skipped with the reason
without Debian's ROS (roscore, rostopic, rosservice, rospy, rosbag, std_srvs).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import numpy as np
import pytest

from evslip.ros import common

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
BAG = REPO.parent / "shared" / "data" / "ros" / "test_events_1.bag"
SYSTEM_PYTHON = "/usr/bin/python3"
SAMPLING_US, GRASP_US = 200_000, 20_000


def test_help_needs_no_master(tmp_path):
    env = dict(os.environ, ROS_MASTER_URI="http://127.0.0.1:9")  # nothing listens there
    proc = subprocess.run([sys.executable, "-m", "evslip.ros.node", "--help"], env=env,
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for p in common.params_for(1):
        assert f"  {p.name} (" in proc.stdout
    assert "_param:=value" in proc.stdout


_PROBE = """
import importlib, sys
for name in ("rospy", "rosbag", "genpy", "std_msgs.msg", "geometry_msgs.msg", "std_srvs.srv"):
    try:
        importlib.import_module(name)
    except ImportError:
        print(name)
        sys.exit(1)
"""


def _ros_missing() -> str | None:
    for tool in ("roscore", "rostopic", "rosservice"):
        if shutil.which(tool) is None:
            return f"{tool} not found (Debian: apt-get install ros-core python3-rostopic)"
    if not os.path.exists(SYSTEM_PYTHON):
        return f"{SYSTEM_PYTHON} not found"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", _PROBE], capture_output=True, text=True,
                           timeout=30)
    if probe.returncode:
        return (f"Debian's {probe.stdout.strip()} is not importable (apt-get install "
                "python3-rospy python3-rosbag python3-std-msgs python3-geometry-msgs "
                "python3-std-srvs)")
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc, timeout: float = 15.0) -> None:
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


def start_roscore(tmp_path: Path, timeout_s: float = 30.0):
    """``roscore`` on a free 127.0.0.1 port, answering: ``(process, env)``, the environment
    pointing a node at it (ROS home and logs in ``tmp_path``). The caller stops the process."""
    port = _free_port()
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1",
               ROS_HOME=str(tmp_path / "ros_home"), ROS_LOG_DIR=str(tmp_path / "ros_log"),
               PYTHONUNBUFFERED="1")
    env.pop("ROS_HOSTNAME", None)
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    master = xmlrpc.client.ServerProxy(f"http://127.0.0.1:{port}")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            master.getPid("/evslip_test")
            return core, env
        except OSError:
            if time.monotonic() > deadline or core.poll() is not None:
                _stop(core)
                pytest.fail(f"roscore did not come up within {timeout_s:g} s")
            time.sleep(0.2)


def play_bag(tmp_path: Path, env: dict, wait_end_us: int, timeout_s: float = 90.0) -> None:
    """``ros1_packet_player.py``: the shared ROS 1 bag's EventPacket messages as recorded,
    until the node's counts reach a window ending at ``wait_end_us`` (``player.json``)."""
    player = subprocess.Popen(
        [SYSTEM_PYTHON, str(HERE / "ros1_packet_player.py"), str(BAG), "/event_camera/events",
         str(wait_end_us), str(tmp_path / "player.json"), "--timeout", str(timeout_s)],
        env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        start_new_session=True)
    try:
        out, _ = player.communicate(timeout=timeout_s + 30)
    finally:
        _stop(player)
    node_out = tmp_path / "node.out"
    assert player.returncode == 0, out.decode(errors="replace") + (
        node_out.read_text(errors="replace") if node_out.exists() else "")


def _tool(args: list[str], env: dict, timeout: float = 30.0) -> str:
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, (args, proc.stdout, proc.stderr)
    return proc.stdout


@pytest.mark.ros
def test_event_packet_node_with_stock_tools(tmp_path):
    reason = _ros_missing()
    if reason:
        pytest.skip(reason)
    if not BAG.exists():
        pytest.skip(f"{BAG} is not there (../shared/data)")
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.runlog import RunLogWriter, read_runlog
    from evslip.runtime.runner import run
    from evslip.runtime.sources import ReplaySource
    from evslip.runtime.stages import TASK_PRESETS

    task = dataclasses.replace(TASK_PRESETS["paper"], sampling_us=SAMPLING_US,
                               grasp_us=GRASP_US, min_force_pct=10.0)
    source = ReplaySource(BAG, speed=None, window_us=task.window_us)
    geometry = source.geometry
    pipe = Pipeline(task, geometry=geometry, log=RunLogWriter(
        tmp_path / "expected.h5", width=geometry.width, height=geometry.height, window_us=500))
    # ~start_sampling is called before the first event: the same request, in process
    assert pipe.trigger("SAMPLING") is None
    assert run(source, pipe).status == "complete"
    expected = read_runlog(tmp_path / "expected.h5")
    t_last = int(pipe._t_max)
    wait_end = max(e for e in expected.windows["end_us"].tolist() if e <= t_last)

    core = node = None
    log_path = tmp_path / "node_run.h5"
    node_out = open(tmp_path / "node.out", "wb")
    try:
        core, env = start_roscore(tmp_path)
        node = subprocess.Popen(
            [sys.executable, "-m", "evslip.ros.node", "__name:=evslip",
             "_events_type:=packet", "_events_topic:=/event_camera/events",
             f"_sampling_us:={SAMPLING_US}", f"_grasp_us:={GRASP_US}", "_min_force_pct:=10.0",
             "_stall_timeout_s:=60.0", f"_log:={log_path}"],  # no _width / _height
            env=env, cwd=REPO, stdout=node_out, stderr=subprocess.STDOUT,
            start_new_session=True)
        # Debian's rosservice, before any event
        deadline = time.monotonic() + 30
        while "/evslip/start_sampling" not in subprocess.run(
                ["rosservice", "list"], env=env, capture_output=True, text=True,
                timeout=30).stdout:
            assert node.poll() is None, (tmp_path / "node.out").read_text()
            assert time.monotonic() < deadline, "the node's services did not come up"
            time.sleep(0.3)
        answer = _tool(["rosservice", "call", "/evslip/start_sampling"], env)
        assert "success: True" in answer and "SAMPLING from the first window" in answer, answer
        play_bag(tmp_path, env, wait_end)
        # Debian's rostopic decodes the standard-typed outputs (latched ones here)
        latency = _tool(["rostopic", "echo", "-n", "1", "/evslip/latency"], env)
        assert "data: [" in latency and "p50_us" in latency, latency
        thresholds = _tool(["rostopic", "echo", "-n", "1", "/evslip/thresholds"], env)
        assert "vector:" in thresholds and "x: " in thresholds, thresholds
        stage = _tool(["rostopic", "echo", "-n", "1", "/evslip/stage"], env)
        assert "MONITORING" in stage, stage
        answer = _tool(["rosservice", "call", "/evslip/stop"], env)
        assert "success: True" in answer and "DONE from t = " in answer, answer
        _stop(node)
        assert node.returncode == 0, (tmp_path / "node.out").read_text()
        # its summary, once (it finishes at shutdown and again after spin: logged the once)
        node_out.flush()
        assert (tmp_path / "node.out").read_text().count("end-to-end latency p50") == 1
    finally:
        for proc in (node, core):
            _stop(proc)
        node_out.close()

    got = json.loads((tmp_path / "player.json").read_text())
    assert got["complete"]
    mine = read_runlog(log_path)
    assert mine.status == "complete"
    ref = expected.windows
    n = len(ref)
    # up to the stop: the node's windows are those of evslip run (the stop adds DONE windows)
    for name in ("start_us", "stage", "raw", "edge", "corner", "on", "off", "slip", "onset"):
        assert mine.windows[name][:n].tolist() == ref[name].tolist(), name
    assert mine.thresholds.tolist() == expected.thresholds.tolist()
    assert mine.episodes.tolist()[:len(expected.episodes)] == expected.episodes.tolist()
    keep = ["t_us", "window_start_us", "force_pct", "status"]
    assert mine.commands[keep].tolist() == expected.commands[keep].tolist()
    # what a subscriber with only Debian's geometry_msgs got: the counts, window by window
    counts = np.array(got["counts"])
    k = len(counts)
    assert k >= n - 2
    assert counts[:, 0].astype(np.int64).tolist() == ref["end_us"][:k].tolist()
    assert counts[:, 1].astype(np.int64).tolist() == ref["raw"][:k].tolist()
    # the end-to-end latency, arrival of the message -> decision published
    e2e = mine.summary["transport"]["end_to_end_latency"]
    assert e2e["windows"] >= n and 0 < e2e["p50_us"] <= e2e["p99_us"] <= e2e["max_us"]
    assert mine.summary["transport"]["encoding"] == "evt3"
    assert mine.summary["transport"]["messages"] == got["messages"]
