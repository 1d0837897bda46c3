"""Play serialized dvs_msgs/EventArray (and geometry_msgs/WrenchStamped) messages into
evslip-ros and record what it publishes.

Runs under the *system* Python (Debian's rospy); imports nothing from evslip but the message
definitions module, loaded by file path (it needs only genpy). Usage::

    /usr/bin/python3 ros_player.py MESSAGES OUT.json --msgdefs PATH --last-window-us T
        --grasp-at-us T --monitor-at-us T [--silent-until-us T] [--window-us W]
        [--wrench ROWS --wrench-topic TOPIC] [--timeout S]

``MESSAGES`` holds frames ``uint32 length, uint64 t_last_us, bytes``; they are published on
``/dvs/events`` at the pace of their event times. ``ROWS`` holds F/T samples ``int64 t_us,
6 float64 fx fy fz tx ty tz`` (little endian), published as Debian's
``geometry_msgs/WrenchStamped`` (``header.stamp`` = ``t_us``) on ``--wrench-topic``,
interleaved with the event messages in time order (a sample goes before a message whose last
event is not older) and paced the same way. The stages are driven over ROS, as a grasp
planner would: ``/evslip/start_sampling`` before the first message (after checking that
``/evslip/grasp`` is refused while no noise is sampled), ``/evslip/grasp`` once the frames up to
``--grasp-at-us`` are out, ``/evslip/start_monitoring`` once those up to ``--monitor-at-us`` are.
The player then waits until the node has published a grip command after the slip and one
``~window`` message per window up to the end of the data (and, with ``--silent-until-us``,
one for a window starting at or after that time: silent windows closed by the node's stall
clock), calls ``/evslip/stop`` and writes every service response (with the last event time
published before it) and everything it received to ``OUT.json``.

Nothing here depends on how fast the node, the transport or this process run (on a loaded
machine the node may lag behind the pace): before each stage call the player waits until the
node has caught up with what was published (it closed the window before the one holding the
last event published), so that a call takes effect at the window boundary after that event;
every wait is for a state, up to ``--timeout`` in all.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import struct
import sys
import threading
import time


def load_msgdefs(path: str):
    spec = importlib.util.spec_from_file_location("evslip_ros1_msgs", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("messages")
    ap.add_argument("out")
    ap.add_argument("--msgdefs", required=True)
    ap.add_argument("--last-window-us", type=int, required=True)
    ap.add_argument("--grasp-at-us", type=int, required=True)
    ap.add_argument("--monitor-at-us", type=int, required=True)
    ap.add_argument("--silent-until-us", type=int, default=None)
    ap.add_argument("--window-us", type=int, default=500)
    ap.add_argument("--wrench", default=None)
    ap.add_argument("--wrench-topic", default="/ft")
    ap.add_argument("--timeout", type=float, default=40.0)
    args = ap.parse_args()
    deadline = time.monotonic() + args.timeout

    import genpy
    import rospy
    from std_msgs.msg import Bool, Float64

    defs = load_msgdefs(args.msgdefs)
    event_array = defs.message_class("dvs_msgs/EventArray")
    slip_window = defs.message_class("evslip_msgs/SlipWindow")
    trigger = defs.trigger_service_class()

    class RawEventArray(genpy.Message):
        """Already-serialized bytes published as a dvs_msgs/EventArray."""

        _type = event_array._type
        _md5sum = event_array._md5sum
        _full_text = event_array._full_text
        _has_header = False
        __slots__ = ["buff"]
        _slot_types = ["bytes"]

        def __init__(self, buff=b""):
            self.buff = buff

        def serialize(self, out):
            out.write(self.buff)

    frames = []
    with open(args.messages, "rb") as fh:
        while True:
            head = fh.read(12)
            if not head:
                break
            n, t_last = struct.unpack("<IQ", head)
            frames.append((t_last, fh.read(n)))
    samples = []
    if args.wrench:
        with open(args.wrench, "rb") as fh:
            samples = list(struct.iter_unpack("<q6d", fh.read()))

    rospy.init_node("evslip_player", disable_signals=True)
    changed = threading.Condition()
    windows, forces, slips = [], [], []
    newest = [None]  # the newest window start received

    def on_window(msg):
        with changed:
            windows.append([msg.start_us, int(msg.slip), msg.stage, msg.raw, msg.edge,
                            msg.corner, msg.force_pct])
            newest[0] = msg.start_us if newest[0] is None else max(newest[0], msg.start_us)
            changed.notify_all()

    def appender(values):
        def on_message(msg):
            with changed:
                values.append(msg.data)
                changed.notify_all()
        return on_message

    def wait_until(condition):
        """Wait until ``condition()`` holds (checked under the lock); False at the deadline."""
        with changed:
            while not condition():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                changed.wait(min(left, 0.5))
            return True

    subs = [rospy.Subscriber("/evslip/window", slip_window, on_window, queue_size=None),
            rospy.Subscriber("/evslip/grip_force", Float64, appender(forces), queue_size=None),
            rospy.Subscriber("/evslip/slip", Bool, appender(slips), queue_size=None)]
    pub = rospy.Publisher("/dvs/events", RawEventArray, queue_size=10_000)
    pubs = [pub]
    if samples:
        from geometry_msgs.msg import WrenchStamped

        wrench_pub = rospy.Publisher(args.wrench_topic, WrenchStamped, queue_size=10_000)
        pubs.append(wrench_pub)
    services = ("start_sampling", "grasp", "start_monitoring", "stop")
    for name in services:
        rospy.wait_for_service("/evslip/" + name, timeout=max(1.0, deadline - time.monotonic()))
    proxies = {name: rospy.ServiceProxy("/evslip/" + name, trigger) for name in services}
    calls = []
    published = [None]  # the last event time of the newest frame published
    called_after = []  # for each call, ``published`` when it was made

    def call(name):
        """Call a Trigger service; record (name, success, message), never raise."""
        called_after.append(published[0])
        try:
            response = proxies[name]()
            calls.append([name, bool(response.success), response.message])
        except Exception as exc:  # reported in the output; the test says what went wrong
            calls.append([name, False, f"{type(exc).__name__}: {exc}"])
        return calls[-1]

    def caught_up():
        # the node has closed the window before the one holding the last event published:
        # the only window start in (t - 2 w, t - w] (it needs an event at or after its end,
        # and none after t is out), so the node has seen an event of the last window
        t = published[0]
        return t is None or (newest[0] is not None and newest[0] > t - 2 * args.window_us)

    # every connection, both ways, before the first message (a latched topic connected late
    # would give only its last value)
    while (any(p.get_num_connections() == 0 for p in pubs)
           or any(s.get_num_connections() == 0 for s in subs)):
        if time.monotonic() > deadline:
            print("player: the node never connected", file=sys.stderr)
            return 3
        time.sleep(0.05)

    call("grasp")  # refused: the node has seen no event, no noise sampled
    call("start_sampling")
    pending = [(args.grasp_at_us, "grasp"), (args.monitor_at_us, "start_monitoring")]
    start_wall = time.monotonic()
    t_first = frames[0][0]

    def pace(t_us):
        wait = (t_us - t_first) * 1e-6 - (time.monotonic() - start_wall)
        if wait > 0:
            time.sleep(wait)

    sent_wrench = []
    wi = 0

    def publish_wrench(upto_us):
        nonlocal wi
        while wi < len(samples) and (upto_us is None or samples[wi][0] <= upto_us):
            t_us, fx, fy, fz, tx, ty, tz = samples[wi]
            pace(t_us)
            msg = WrenchStamped()
            msg.header.seq = wi
            msg.header.stamp = rospy.Time(t_us // 1_000_000, (t_us % 1_000_000) * 1000)
            msg.header.frame_id = "ft"
            msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = fx, fy, fz
            msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = tx, ty, tz
            wrench_pub.publish(msg)
            sent_wrench.append(list(samples[wi]))
            wi += 1

    for t_last, buff in frames:
        publish_wrench(t_last)
        pace(t_last)
        pub.publish(RawEventArray(buff))
        published[0] = t_last
        while pending and t_last >= pending[0][0]:
            if not wait_until(caught_up):  # (called anyway: the test reports the outcome)
                print(f"player: the node did not catch up with t = {t_last} us within "
                      f"--timeout", file=sys.stderr)
            call(pending.pop(0)[1])
    publish_wrench(None)  # the samples after the last event

    def complete():
        seen = newest[0] is not None and newest[0] >= args.last_window_us
        silent = (args.silent_until_us is None
                  or (newest[0] is not None and newest[0] >= args.silent_until_us))
        return seen and silent and len(forces) >= 2 and len(slips) >= 2

    done = wait_until(complete)
    _, ok, message = call("stop")
    stop = {"success": ok, "message": message}
    with changed:
        result = {"windows": windows, "forces": forces, "slips": slips, "stop": stop,
                  "calls": calls, "called_after_us": called_after,
                  "complete": done, "published": len(frames), "wrench_sent": sent_wrench}
    with open(args.out, "w") as fh:
        json.dump(result, fh)
    rospy.signal_shutdown("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
