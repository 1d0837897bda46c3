"""A second rclpy process for the ROS 2 node's tests and benchmark: plays serialized event
messages into ``evslip-ros2`` and records everything it publishes.

Usage: ``python ros2_player.py PLAN.json OUT.json`` in the environment of
:func:`evslip.ros2.env.ros2_environ`. Imports nothing of evslip but that env helper's paths (it is
started with them). ``PLAN``::

    {"type": "packet" | "dvs", "topic": "/event_camera/events", "qos": "reliable",
     "frames": "frames.bin",          # records <uint32 length, int64 t_last_us, CDR bytes>
     "node": "/evslip", "timeout_s": 40,
     "steps": [{"call": "start_sampling"},
               {"publish": [0, 100], "pace": null | 1.0,   # frames [a, b), real time x pace
                "shift_time_base_ns": 0 | "auto"},         # EventPacket time_base + this
               {"raw": "hex bytes"},                        # one message as given (corrupt)
               {"new_publisher": true},                    # a publisher that restarts
               {"wait_window_end": T},                     # until a window ending >= T is in
               {"wait_windows": N}, {"wait_faults": N}, {"wait_stage": "DONE", "count": 1},
               {"sleep": S},
               {"wait_forward": N},                       # forward_command messages
               {"wait_goals": N},                         # goals of the action server
               {"wait_count": {"force": N, ...}}]}        # messages of a topic
     "action_server": "/gripper_controller/gripper_cmd"   # control_msgs GripperCommand

It subscribes before it publishes (and waits until the node's subscription matches); every wait
is for a state, bounded by ``timeout_s`` in all. ``OUT`` gets ``windows`` (the values of each
``/evslip/window``), ``counts``, ``slip``, ``stage``, ``force``, ``thresholds``, ``latency``,
``faults``, ``forward`` (gripper commands), ``calls`` ([service, success, message]), ``shifts`` (the "auto" time
shifts, ns: the wall time since the start + 2 s, whole seconds) and
``publish_ns`` (per published frame: perf_counter_ns just before ``publish``, for the benchmark).
"""

from __future__ import annotations

import json
import math
import struct
import sys
import threading
import time


def read_frames(path: str) -> list[tuple[int, bytes]]:
    out = []
    with open(path, "rb") as fh:
        data = fh.read()
    pos = 0
    while pos < len(data):
        n, t_last = struct.unpack_from("<Iq", data, pos)
        pos += 12
        out.append((t_last, data[pos:pos + n]))
        pos += n
    return out


def main() -> int:
    plan = json.load(open(sys.argv[1]))
    out_path = sys.argv[2]
    deadline = time.monotonic() + float(plan.get("timeout_s", 40))

    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Bool, Float64, Float64MultiArray, String
    from std_srvs.srv import Trigger

    if plan["type"] == "packet":
        from event_camera_msgs.msg import EventPacket as EventType
    else:
        from dvs_msgs.msg import EventArray as EventType

    rclpy.init()
    node = rclpy.create_node("evslip_test_player")
    ns = plan.get("node", "/evslip")
    got: dict[str, list] = {k: [] for k in ("windows", "counts", "slip", "stage", "force",
                                            "thresholds", "latency", "faults", "forward")}
    lock = threading.Lock()
    latched = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    history = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

    newest_end = [float("-inf")]

    def keep(key, fn):
        def cb(msg):
            value = fn(msg)
            with lock:
                got[key].append(value)
                if key == "windows":
                    newest_end[0] = max(newest_end[0], value[1])
        return cb

    subs = [
        node.create_subscription(Bool, f"{ns}/slip", keep("slip", lambda m: m.data), latched),
        node.create_subscription(String, f"{ns}/stage", keep("stage", lambda m: m.data), latched),
        node.create_subscription(Float64, f"{ns}/grip_force", keep("force", lambda m: m.data),
                                 latched),
        node.create_subscription(Vector3Stamped, f"{ns}/thresholds", keep(
            "thresholds", lambda m: [m.vector.x, m.vector.y, m.vector.z]), latched),
        node.create_subscription(Float64MultiArray, f"{ns}/latency",
                                 keep("latency", lambda m: list(m.data)), latched),
        node.create_subscription(String, f"{ns}/faults", keep("faults", lambda m: m.data), 100),
    ]
    if plan.get("windows", True):
        subs.append(node.create_subscription(Float64MultiArray, f"{ns}/window",
                                             keep("windows", lambda m: list(m.data)), history))
    if plan.get("counts", True):
        subs.append(node.create_subscription(Vector3Stamped, f"{ns}/counts", keep(
            "counts", lambda m: [m.header.stamp.sec * 1_000_000 + m.header.stamp.nanosec // 1000,
                                 m.vector.x, m.vector.y, m.vector.z]), history))
    if plan.get("forward_topic"):
        subs.append(node.create_subscription(Float64MultiArray, plan["forward_topic"], keep(
            "forward", lambda m: list(m.data)), 100))
    servers = []
    if plan.get("action_server"):  # a gripper_controllers/GripperActionController stand-in
        from control_msgs.action import GripperCommand
        from rclpy.action import ActionServer

        def execute(handle):
            cmd = handle.request.command
            with lock:
                got["goals"].append([cmd.position, cmd.max_effort])
            handle.succeed()
            result = GripperCommand.Result()
            result.position, result.effort, result.reached_goal = cmd.position, cmd.max_effort, True
            return result

        got["goals"] = []
        servers.append(ActionServer(node, GripperCommand, plan["action_server"], execute))
    # (not rclpy.experimental.EventsExecutor: with it this player lost transient-local samples)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinning = threading.Event()
    spinning.set()

    def spin():
        while spinning.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()

    qos = QoSProfile(depth=int(plan.get("depth", 100000)),
                     reliability=(ReliabilityPolicy.RELIABLE if plan.get("qos") == "reliable"
                                  else ReliabilityPolicy.BEST_EFFORT))

    def new_publisher():
        pub = node.create_publisher(EventType, plan["topic"], qos)
        while pub.get_subscription_count() < 1:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no subscriber on {plan['topic']}")
            time.sleep(0.02)
        time.sleep(0.2)  # the subscriber's side of the match too (best effort loses nothing)
        return pub

    frames = read_frames(plan["frames"]) if plan.get("frames") else []
    clients: dict[str, object] = {}
    calls: list = []
    publish_ns: list[int] = []
    shifts: list[int] = []
    started = time.perf_counter()
    complete = False

    def wait_for(cond, what):
        while not cond():
            if time.monotonic() > deadline:
                raise TimeoutError(what)
            time.sleep(0.01)

    def window_end_reached(t):
        return newest_end[0] >= t

    try:
        # the node's outputs must be matched before anything is published (nothing missed)
        wait_for(lambda: all(s.get_publisher_count() > 0 for s in subs),
                 "the node's publishers")
        pub = new_publisher()
        for step in plan["steps"]:
            if "call" in step:
                name = step["call"]
                if name not in clients:
                    clients[name] = node.create_client(Trigger, f"{ns}/{name}")
                cli = clients[name]
                wait_for(lambda cli=cli: cli.service_is_ready(), f"service {name}")
                future = cli.call_async(Trigger.Request())
                wait_for(future.done, f"answer of {name}")
                r = future.result()
                calls.append([name, bool(r.success), r.message])
            elif "publish" in step:
                a, b = step["publish"]
                pace = step.get("pace")
                shift_ns = step.get("shift_time_base_ns", 0)
                if shift_ns == "auto":  # later than the stall clock got: the wall time so far
                    shift_ns = int(math.ceil(time.perf_counter() - started + 2.0)) * 10**9
                    shifts.append(shift_ns)
                t0_wall = time.perf_counter()
                t0_ev = frames[a][0] if a < len(frames) else 0
                for t_last, raw in frames[a:b]:
                    if pace:  # (sleeps only: no spinning beside the node on a small machine)
                        left = t0_wall + (t_last - t0_ev) / 1e6 / pace - time.perf_counter()
                        if left > 0:
                            time.sleep(left)
                    if shift_ns:  # a restarted driver: later time bases (EventPacket)
                        msg = deserialize_message(raw, EventType)
                        msg.time_base += shift_ns
                        raw = serialize_message(msg)
                    publish_ns.append(time.perf_counter_ns())
                    pub.publish(raw)
                    if time.monotonic() > deadline:
                        raise TimeoutError("publishing")
            elif "raw" in step:
                pub.publish(bytes.fromhex(step["raw"]))
            elif "new_publisher" in step:
                node.destroy_publisher(pub)
                pub = new_publisher()
            elif "wait_window_end" in step:
                t = int(step["wait_window_end"])
                wait_for(lambda t=t: window_end_reached(t), f"a window ending at or after {t}")
            elif "wait_count" in step:  # e.g. {"force": 2}: the transient-local topics
                for key, n in step["wait_count"].items():
                    wait_for(lambda key=key, n=n: len(got[key]) >= n, f"{n} {key} messages")
            elif "wait_stage" in step:
                name, count = step["wait_stage"], int(step.get("count", 1))
                wait_for(lambda name=name, count=count: got["stage"].count(name) >= count,
                         f"stage {name} x{count}")
            elif "wait_windows" in step:
                n = int(step["wait_windows"])
                wait_for(lambda n=n: len(got["windows"]) >= n, f"{n} windows")
            elif "wait_faults" in step:
                n = int(step["wait_faults"])
                wait_for(lambda n=n: len(got["faults"]) >= n, f"{n} fault reports")
            elif "wait_goals" in step:
                n = int(step["wait_goals"])
                wait_for(lambda n=n: len(got["goals"]) >= n, f"{n} gripper action goals")
            elif "wait_forward" in step:
                n = int(step["wait_forward"])
                wait_for(lambda n=n: len(got["forward"]) >= n, f"{n} gripper commands")
            elif "sleep" in step:
                time.sleep(float(step["sleep"]))
        complete = True
    except TimeoutError as exc:
        print(f"player: timed out waiting for {exc}", file=sys.stderr)
    finally:
        time.sleep(0.1)
        with lock:
            result = dict(got, calls=calls, publish_ns=publish_ns, complete=complete,
                          shifts=shifts)
            json.dump(result, open(out_path, "w"))
        spinning.clear()
        spinner.join(2)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    return 0 if complete else 1


if __name__ == "__main__":
    sys.exit(main())
