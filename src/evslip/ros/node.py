"""``evslip-ros``: the online slip-control loop as a ROS 1 node (rospy).

A thin layer: it reads its parameters and wires ROS to the transport-independent
:class:`evslip.ros.common.SessionHost` (shared with the ROS 2 node ``evslip-ros2``), which
builds the :class:`evslip.runtime.runner.LiveSession` (pipeline + push source + worker thread).

Subscribes
    ``~events_topic`` (default ``/dvs/events``): ``dvs_msgs/EventArray`` (``~events_type`` =
    ``dvs``, default) or ``event_camera_msgs/EventPacket`` (``packet``: ``evt3``,
    ``libcaer_cmp``, ``libcaer``, as metavision_driver / libcaer_driver publish them), taken as
    ``rospy.AnyMsg`` and decoded from the serialized bytes; ``~wrench_topic`` (default none):
    ``geometry_msgs/WrenchStamped`` (logged).
Publishes (standard types, which ``rostopic echo`` / ``rqt_plot`` read with Debian's packages)
    ``~counts`` (``geometry_msgs/Vector3Stamped``: x raw, y edge, z corner; stamp = window end),
    ``~window_array`` (``std_msgs/Float64MultiArray``: :data:`evslip.ros.common.WINDOW_FIELDS`),
    ``~thresholds`` (``geometry_msgs/Vector3Stamped``, latched), ``~latency``
    (``std_msgs/Float64MultiArray``, :data:`~evslip.ros.common.LATENCY_FIELDS`, latched),
    ``~faults`` (``std_msgs/String``), ``~slip`` (``std_msgs/Bool``, latched), ``~grip_force``
    (``std_msgs/Float64``, latched), ``~stage`` (``std_msgs/String``, latched); and, for existing
    subscribers, ``~window`` (``evslip_msgs/SlipWindow``, generated at run time: its readers need
    evslip's definition).
Services (``std_srvs/Trigger``)
    ``~start_sampling`` (also before the first event), ``~grasp``, ``~start_monitoring``,
    ``~recalibrate``, ``~stop``.
Parameters (private)
    :data:`evslip.ros.common.PARAMS` (``evslip-ros --help`` lists them, no master needed);
    ``~view``: the live Rerun view of ``evslip run --view`` ('web', 'native' or an .rrd path,
    :class:`evslip.ros.common.NodeView`), closed when the session ends.

Run it with the venv's Python (``evslip-ros``, or ``python -m evslip.ros.node``): it appends
Debian's ``/usr/lib/python3/dist-packages`` to ``sys.path`` to find rospy (see
:mod:`evslip.runtime.ros1_env`). Stop it with Ctrl-C / SIGINT / ``rosnode kill``: the task is
finished and the run log flushed.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from evslip.core import SensorGeometry
from evslip.errors import EvslipError
from evslip.io.rosbag import decode_wrench_message
from evslip.ros import common
from evslip.ros.common import TASK_PARAMS, task_from_params  # noqa: F401 - public names
from evslip.runtime import sinks
from evslip.runtime.ros1_env import check_master, import_rospy
from evslip.runtime.ros1_msgs import message_class, trigger_service_class

EVENTS_TYPE = "dvs_msgs/EventArray"
PACKET_TYPE = "event_camera_msgs/EventPacket"
WRENCH_TYPE = "geometry_msgs/WrenchStamped"


def wrong_type(msg: Any, expected: str) -> str | None:
    """The type the publisher declared for ``msg`` (a ``rospy.AnyMsg``) when it is not
    ``expected``, else ``None``. AnyMsg takes every type, and bytes of another type can decode
    into plausible garbage rather than an error, so the declared type is checked first.

    >>> class Msg: _connection_header = {"type": "std_msgs/String"}
    >>> wrong_type(Msg(), "dvs_msgs/EventArray")
    'std_msgs/String'
    >>> Msg._connection_header = {"type": "dvs_msgs/EventArray"}
    >>> wrong_type(Msg(), "dvs_msgs/EventArray") is None
    True
    """
    header = getattr(msg, "_connection_header", None) or {}
    declared = header.get("type")
    return None if declared in (None, "*", expected) else str(declared)


class _Outputs(common.StandardOutputs):
    """:class:`evslip.ros.common.Outputs` with rospy publishers (the standard-typed ones in
    :class:`~evslip.ros.common.StandardOutputs`; ``~window`` also as ``evslip_msgs/SlipWindow``)."""

    def __init__(self, rospy: Any) -> None:
        import geometry_msgs.msg
        import std_msgs.msg

        super().__init__(std_msgs.msg, geometry_msgs.msg, self._time)
        self.rospy = rospy
        self._window_cls = message_class("evslip_msgs/SlipWindow")
        n = len(common.WINDOW_FIELDS)
        self._dims = [std_msgs.msg.MultiArrayDimension(label=",".join(common.WINDOW_FIELDS),
                                                       size=n, stride=n)]
        pub = rospy.Publisher
        self.p_window = pub("~window", self._window_cls, queue_size=4096)
        self.p_array = pub("~window_array", self.F64A, queue_size=4096)
        self.p_counts = pub("~counts", self.V3, queue_size=4096)
        self.p_slip = pub("~slip", self.Bool, queue_size=16, latch=True)
        self.p_force = pub("~grip_force", self.Float64, queue_size=16, latch=True)
        self.p_stage = pub("~stage", self.String, queue_size=16, latch=True)
        self.p_thresholds = pub("~thresholds", self.V3, queue_size=16, latch=True)
        self.p_latency = pub("~latency", self.F64A, queue_size=16, latch=True)
        self.p_faults = pub("~faults", self.String, queue_size=100)
        self._seq = 0

    def _time(self, t_us: int) -> Any:
        return self.rospy.Time(int(t_us // 1_000_000), int(t_us % 1_000_000) * 1000)

    def window(self, values: list[float], end_us: int) -> None:
        msg = self._window_cls()
        msg.header.seq = self._seq
        self._seq += 1
        msg.header.stamp = self._time(end_us)
        msg.start_us, msg.end_us = int(values[0]), int(values[1])
        msg.stage, msg.slip = int(values[2]), bool(values[3])
        msg.raw, msg.edge, msg.corner, msg.on, msg.off = (int(v) for v in values[4:9])
        msg.force_pct, msg.processing_us = values[12], values[13]
        self.p_window.publish(msg)
        array = self.F64A(data=values)
        array.layout.dim = self._dims
        self.p_array.publish(array)


class SlipNode:
    """The rospy wiring around a :class:`~evslip.ros.common.SessionHost`."""

    def __init__(self, rospy: Any) -> None:
        self.rospy = rospy

        def get(name: str, default: Any) -> Any:
            return rospy.get_param("~" + name, default)

        defaults = {p.name: p.default for p in common.params_for(1)}
        value = {name: get(name, default) for name, default in defaults.items()}
        self.task = task_from_params(get)
        kind = value["events_type"]
        self.events_type = PACKET_TYPE if kind == "packet" else EVENTS_TYPE
        decoder = common.EventDecoder(kind, 1)  # (checks the kind)
        self.events_topic = value["events_topic"]
        width, height = int(value["width"]), int(value["height"])
        geometry = SensorGeometry(width, height) if width and height else None
        gripper = value["gripper"]
        hw = int(value["baxter_hardware_id"])
        self.sink = sinks.make_sink(gripper, topic=value["gripper_topic"],
                                    side=value["baxter_side"],
                                    hardware_id=None if hw < 0 else hw)
        self.outputs = _Outputs(rospy)
        self.view = common.NodeView(value["view"], name=f"evslip-ros {self.events_topic}",
                                    log_info=rospy.loginfo, log_error=rospy.logerr)
        trigger = trigger_service_class()
        self._trigger_cls = trigger
        self.host = common.SessionHost(
            self.task, self.sink, self.outputs, decoder,
            source_meta={"format": "ros1-topic", "topic": self.events_topic,
                         "type": self.events_type},
            log_path=value["log"], stall_timeout_s=float(value["stall_timeout_s"]),
            retries=int(value["retries"]), feature_threads=value["feature_threads"],
            geometry=geometry, latency_every=int(value["latency_every"]),
            log_error=lambda text: rospy.logerr_throttle(1.0, f"evslip: {text}"),
            wrap_pipeline=self.view if self.view.enabled else None)
        self._services = [
            rospy.Service("~start_sampling", trigger, lambda r: self._call("SAMPLING")),
            rospy.Service("~grasp", trigger, lambda r: self._call("GRASPING")),
            rospy.Service("~start_monitoring", trigger, lambda r: self._call("MONITORING")),
            rospy.Service("~recalibrate", trigger, lambda r: self._call("recalibrate")),
            rospy.Service("~stop", trigger, lambda r: self._call("DONE")),
        ]
        self._wrench_before_start = False
        self._subs = [rospy.Subscriber(self.events_topic, rospy.AnyMsg, self._on_events,
                                       queue_size=None, buff_size=1 << 24)]
        if value["wrench_topic"]:
            self._subs.append(rospy.Subscriber(value["wrench_topic"], rospy.AnyMsg,
                                               self._on_wrench, queue_size=None))
        self._summary_logged = False
        rospy.on_shutdown(self.stop)
        rospy.loginfo("evslip: %s task on %s (%s; approach %s, window %d us, gripper %s)",
                      self.task.name, self.events_topic, self.events_type, self.task.approach,
                      self.task.window_us, gripper)

    @property
    def session(self) -> Any:
        return self.host.session

    def _on_events(self, msg: Any) -> None:
        arrival = time.perf_counter_ns()
        declared = wrong_type(msg, self.events_type)
        if declared is not None:
            self.rospy.logerr_throttle(5.0, f"evslip: {self.events_topic} carries {declared}, "
                                            f"not {self.events_type}; ignored")
            return
        self.host.put_events(msg._buff, arrival)

    def _on_wrench(self, msg: Any) -> None:
        declared = wrong_type(msg, WRENCH_TYPE)
        if declared is not None:
            self.rospy.logerr_throttle(5.0, f"evslip: the wrench topic carries {declared}, "
                                            f"not {WRENCH_TYPE}; ignored")
            return
        try:
            row = decode_wrench_message(msg._buff)
        except EvslipError as exc:
            self.rospy.logerr_throttle(1.0, f"evslip: bad WrenchStamped: {exc}")
            return
        if not self.host.put_wrench(row) and not self._wrench_before_start:
            # the run starts with the first event message (sensor size unknown before)
            self._wrench_before_start = True
            self.rospy.logwarn("evslip: F/T samples before the first event message are not "
                               "logged (set ~width and ~height to start at once)")

    def _call(self, what: str) -> Any:
        ok, message = self.host.call(what)
        return self._trigger_cls._response_class(success=ok, message=message)

    def stop(self) -> None:
        """Finish the task and log its summary once (called at shutdown and after spin)."""
        summary = self.host.stop()
        if self._summary_logged:
            return
        self._summary_logged = True
        if summary is not None and self.host.session is not None:
            lat = self.host.latency_values()
            self.rospy.loginfo(
                "evslip: %s; %d windows, %d episodes, %d commands, force %s %%; %d messages, "
                "%d corrupt; end-to-end latency p50 %.1f us, p99 %.1f us, max %.1f us",
                self.host.session.status, summary["windows"], summary["episodes"],
                summary["commands"], summary["force_pct"], self.host.messages,
                self.host.corrupt, lat[1], lat[2], lat[3])


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``evslip-ros`` (ROS remapping arguments ``_param:=value`` accepted)."""
    argv = sys.argv if argv is None else argv
    if any(a in ("-h", "--help") for a in argv[1:]):
        print(common.help_text(1, "evslip-ros"), end="")
        return 0
    try:
        rospy = import_rospy()
        check_master(argv=argv)  # rospy.init_node would retry forever without a master
    except EvslipError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rospy.init_node("evslip", argv=argv)
    try:
        node = SlipNode(rospy)
    except EvslipError as exc:
        rospy.logerr(f"evslip: {exc}")
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rospy.spin()
    node.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["EVENTS_TYPE", "PACKET_TYPE", "WRENCH_TYPE", "SlipNode", "main", "wrong_type"]
