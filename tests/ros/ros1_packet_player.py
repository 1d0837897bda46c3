"""Play a ROS 1 bag's event_camera_msgs/EventPacket messages into evslip-ros, as recorded, and
wait for the node's standard-typed window counts.

Runs under the *system* Python (Debian's rospy, rosbag, geometry_msgs; no evslip). Usage::

    /usr/bin/python3 ros1_packet_player.py BAG TOPIC WAIT_END_US OUT.json [--timeout S]

The messages are published as the bag holds them (serialized bytes, the bag's MD5), as fast as
the transport takes them; the player subscribes to ``/evslip/counts``
(``geometry_msgs/Vector3Stamped``, stamp = window end) and ``/evslip/stage`` first, publishes, and
waits until a window ending at or after ``WAIT_END_US`` is in. ``OUT`` gets the counts
``[end_us, raw, edge, corner]``, the stages and ``complete``.
"""

from __future__ import annotations

import argparse
import json
import threading
import time


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("bag")
    ap.add_argument("topic")
    ap.add_argument("wait_end_us", type=int)
    ap.add_argument("out")
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    deadline = time.monotonic() + args.timeout

    import genpy
    import rosbag
    import rospy
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import String

    bag = rosbag.Bag(args.bag)
    raws, md5, full_text = [], None, ""
    for _, (_type, data, md5sum, _pos, pytype), _t in bag.read_messages(args.topic, raw=True):
        raws.append(bytes(data))
        md5 = md5sum
        full_text = getattr(pytype, "_full_text", "")
    bag.close()

    class RawPacket(genpy.Message):
        _type = "event_camera_msgs/EventPacket"
        _md5sum = md5
        _full_text = full_text
        _has_header = False
        __slots__ = ["buff"]
        _slot_types = ["bytes"]

        def __init__(self, buff=b""):
            self.buff = buff

        def serialize(self, out):
            out.write(self.buff)

    rospy.init_node("evslip_packet_player", disable_signals=True)
    lock = threading.Lock()
    counts, stages = [], []

    def on_counts(msg):
        with lock:
            counts.append([msg.header.stamp.secs * 1_000_000 + msg.header.stamp.nsecs // 1000,
                           msg.vector.x, msg.vector.y, msg.vector.z])

    def on_stage(msg):
        with lock:
            stages.append(msg.data)

    subs = [rospy.Subscriber("/evslip/counts", Vector3Stamped, on_counts, queue_size=None),
            rospy.Subscriber("/evslip/stage", String, on_stage, queue_size=None)]
    pub = rospy.Publisher(args.topic, RawPacket, queue_size=None)
    complete = False
    try:
        # connected both ways before anything is published (no window missed)
        while pub.get_num_connections() < 1 or any(s.get_num_connections() < 1 for s in subs):
            if time.monotonic() > deadline:
                raise TimeoutError("the node's subscription")
            time.sleep(0.05)
        for raw in raws:
            pub.publish(RawPacket(raw))
        while True:
            with lock:
                if counts and max(c[0] for c in counts[-20:]) >= args.wait_end_us:
                    break
            if time.monotonic() > deadline:
                raise TimeoutError(f"a window ending at or after {args.wait_end_us}")
            time.sleep(0.02)
        complete = True
    except TimeoutError as exc:
        print(f"player: timed out waiting for {exc}")
    with lock:
        json.dump({"counts": counts, "stages": stages, "complete": complete,
                   "messages": len(raws)}, open(args.out, "w"))
    rospy.signal_shutdown("done")
    return 0 if complete else 1


if __name__ == "__main__":
    raise SystemExit(main())
