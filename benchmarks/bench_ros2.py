"""End-to-end latency of the ROS 2 node (evslip-ros2), beside the in-process loop.

The node runs in its own process; a second rclpy process (``tests/ros2/ros2_player.py``) plays a
stream at real time, one message per millisecond of events, and the node measures, per window,
the time from the arrival of the message that completes the window (its subscription callback
entered) to the publication of the window's decision (``~/window`` out): the run log's
``summary["transport"]["end_to_end_latency"]`` and the ``~/latency`` topic. Beside it, the same
stream in process (``bench_runtime.py``'s figures): the per-window processing time, one window
per feed call as fast as possible, and the window-end -> result latency of a real-time replay
(``ReplaySource(speed=1)``).

Streams: the synthetic slipping marker of ``bench_runtime.py`` at 300k ev/s (DAVIS 240C,
``dvs_msgs/EventArray``), and, when ``../shared`` is there, the real Prophesee recording
``test_events_1/`` (EVT3 ``event_camera_msgs/EventPacket``, ~165k ev/s, its own messages). The
task: the paper's e-Harris detector, 0.2 s sampling, 20 ms grasp, then monitoring; e-Harris on 1
and 2 threads (``feature_threads``), rclpy's EventsExecutor (the node's default). Each row twice:
as a normal process, and under ``chrt -f`` (SCHED_FIFO: the node at priority 10, the player,
standing for the camera driver, at 5), as docs/runtime.md advises for the robot: on this shared
2-core box the other processes' load (load average in the last column) otherwise decides the
tail. Goal (issue 16): p99 < 1 ms at 300k ev/s. One run per row.

Run: ``.venv/bin/python benchmarks/bench_ros2.py [--quick]`` (needs ``make ros2``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO / "tests" / "ros2"))

from _machine import describe  # noqa: E402
from bench_runtime import per_window, slipping_marker  # noqa: E402
from evslip.ros2 import env as ros2_env  # noqa: E402
from evslip.runtime.pipeline import Pipeline  # noqa: E402
from evslip.runtime.runlog import read_runlog  # noqa: E402
from evslip.runtime.runner import run  # noqa: E402
from evslip.runtime.sources import ReplaySource  # noqa: E402
from evslip.runtime.stages import TASK_PRESETS  # noqa: E402

SAMPLING_US, GRASP_US = 200_000, 20_000
TASK = dataclasses.replace(TASK_PRESETS["paper"], sampling_us=SAMPLING_US, grasp_us=GRASP_US,
                           min_force_pct=10.0)
PLAYER = REPO / "tests" / "ros2" / "ros2_player.py"
GOAL_P99_US = 1000.0


def dvs_frames(ea) -> list[tuple[int, bytes]]:
    from test_ros2_node import sim_frames

    return sim_frames(ea)


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (its threads included)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def node_run(frames, geometry, kind: str, threads: int, tmp: Path,
             executor: str = "events", rt: bool = False, log: bool = True) -> dict:
    env = ros2_env.ros2_environ()
    env.update(ROS_DOMAIN_ID=str(10 + os.getpid() % 90), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_HOME=str(tmp / "ros_home"), ROS_LOG_DIR=str(tmp / "ros_log"))
    with open(tmp / "frames.bin", "wb") as fh:
        import struct

        for t_last, raw in frames:
            fh.write(struct.pack("<Iq", len(raw), t_last) + bytes(raw))
    topic = "/event_camera/events" if kind == "packet" else "/dvs/events"
    log_path = tmp / f"run_{kind}_{threads}.h5"
    params = {"sampling_us": SAMPLING_US, "grasp_us": GRASP_US, "min_force_pct": 10.0,
              "events_type": kind, "events_topic": topic, "width": geometry.width,
              "height": geometry.height, "feature_threads": threads, "log": str(log_path) if log else "",
              "latency_every": 2400,
              "qos_reliability": "best_effort", "stall_timeout_s": 0.05, "executor": executor}
    (tmp / "params.yaml").write_text("evslip:\n  ros__parameters:\n" + "".join(
        f"    {k}: {json.dumps(v)}\n" for k, v in params.items()))
    plan = {"type": kind, "topic": topic, "qos": "best_effort", "windows": False,
            "counts": False, "frames": str(tmp / "frames.bin"), "timeout_s": 120,
            "steps": [{"sleep": 1.0}, {"publish": [0, len(frames)], "pace": 1.0},
                      {"sleep": 0.5}]}
    (tmp / "plan.json").write_text(json.dumps(plan))
    prio = ["chrt", "-f", "10"] if rt else []  # SCHED_FIFO: the machine's other load aside
    node = subprocess.Popen([*prio, sys.executable, "-m", "evslip.ros2.node", "--ros-args",
                             "--params-file", str(tmp / "params.yaml")], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        # the player stands for the camera driver: real-time too, below the node
        player = subprocess.run([*(["chrt", "-f", "5"] if rt else []), sys.executable,
                                 str(PLAYER), str(tmp / "plan.json"),
                                 str(tmp / "out.json")], env=env, timeout=180,
                                capture_output=True, text=True)
        if player.returncode:
            raise RuntimeError(player.stdout + player.stderr)
        cpu_s = _cpu_seconds(node.pid)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(node.pid, signal.SIGKILL)
            node.wait(5)
    topic = json.loads((tmp / "out.json").read_text())["latency"]
    topic = dict(zip(("windows", "p50_us", "p99_us", "max_us", "mean_us"), topic[-1], strict=True)) \
        if topic else None
    if not log:
        return {"e2e": topic, "topic": topic, "cpu_s": cpu_s, "sent": len(frames)}
    rl = read_runlog(log_path)
    e2e = rl.summary["transport"]["end_to_end_latency"]
    lat = rl.windows["latency_us"]
    lat = lat[np.isfinite(lat)]
    return {"e2e": e2e, "pipeline_p99": float(np.percentile(lat, 99)) if lat.size else np.nan,
            "messages": rl.summary["transport"]["messages"], "sent": len(frames),
            "topic": topic, "cpu_s": cpu_s, "stream_s": (frames[-1][0] - frames[0][0]) / 1e6}


def in_process(ea, threads: int) -> tuple[np.ndarray, object]:
    """``bench_runtime.py``'s per-window processing (wall, monitored windows) and the
    window-end -> result latency of a real-time replay, in process."""
    proc = per_window(ea, TASK, threads)["wall"]
    pipe = Pipeline(TASK, geometry=ea.geometry, feature_threads=threads)
    run(ReplaySource(ea, speed=1.0, window_us=TASK.window_us), pipe)
    return proc, pipe.latency.summary().latency


def read_all(path: Path):
    from evslip.core import EventArray
    from evslip.io.open import open_events

    with open_events(path) as stream:
        return EventArray(np.concatenate(list(stream)), stream.geometry, {})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="the synthetic stream only, 1 thread")
    args = ap.parse_args()
    reason = ros2_env.missing()
    if reason:
        raise SystemExit(f"ROS 2: {reason}")
    print(describe())
    streams = [("synthetic slip 300k ev/s (dvs_msgs/EventArray, 1 ms)", "dvs",
                slipping_marker(300_000, sampling_s=0.25, slip_s=0.75 if args.quick else 1.5))]
    shared = REPO.parent / "shared" / "data" / "ros" / "test_events_1"
    if shared.is_dir() and not args.quick:
        streams.append(("real test_events_1 (EventPacket evt3)", "packet", shared))
    print(f"\nend-to-end: message arrival -> window decision published (us); goal p99 < "
          f"{GOAL_P99_US:g} us at 300k ev/s\n")
    head = (f"{'stream':<52} {'thr':>3} {'prio':>4} | {'node e2e p50':>12} {'p99':>8} "
            f"{'max':>9} {'windows':>7} {'msgs':>9} | {'in-proc proc p50':>16} {'p99':>7} | "
            f"{'in-proc RT lat p50':>18} {'p99':>7} | load")
    print(head)
    print("-" * len(head))
    for name, kind, rec in streams:
        if kind == "dvs":
            frames, geometry = dvs_frames(rec), rec.geometry
        else:
            from test_ros2_node import bag_frames

            frames, geometry, _ = bag_frames(rec)
        for threads in (1,) if args.quick else (1, 2):
            proc, rt_lat = in_process(rec if kind == "dvs" else read_all(rec), threads)
            for rt in (False, True):
                with tempfile.TemporaryDirectory() as d:
                    r = node_run(frames, geometry, kind, threads, Path(d), rt=rt)
                e = r["e2e"]
                print(f"{name:<52} {threads:>3} {'FIFO' if rt else '-':>4} | "
                      f"{e['p50_us']:>12.1f} {e['p99_us']:>8.1f} {e['max_us']:>9.1f} "
                      f"{int(e['windows']):>7} {r['messages']:>4}/{r['sent']:<4} | "
                      f"{np.percentile(proc, 50):>16.1f} {np.percentile(proc, 99):>7.1f} | "
                      f"{rt_lat.p50_us:>18.1f} {rt_lat.p99_us:>7.1f} | "
                      f"{os.getloadavg()[0]:>4.1f}", flush=True)
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f} (2 cores)")


if __name__ == "__main__":
    main()
