"""``evslip-ros2``: the online slip-control loop as a ROS 2 node (rclpy, ROS 2 Jazzy from PyPI).

The same :class:`evslip.ros.common.SessionHost` as the ROS 1 node (``evslip-ros``) and thus the
same :class:`~evslip.runtime.runner.LiveSession` / :class:`~evslip.runtime.pipeline.Pipeline`
as ``evslip run``; this module only wires it to rclpy (docs/ros2.md).

Subscribes
    ``events_topic`` (default ``/event_camera/events``): ``event_camera_msgs/msg/EventPacket``
    (``events_type: packet``; encodings ``evt3`` of metavision_driver, ``libcaer_cmp`` /
    ``libcaer`` of libcaer_driver) or ``dvs_msgs/msg/EventArray`` (``events_type: dvs``), taken
    as serialized CDR bytes (``raw=True``) and decoded by evslip's numpy / numba decoders;
    QoS best effort (the drivers' sensor-data QoS) or reliable, depth ``qos_depth``.
    ``wrench_topic``: ``geometry_msgs/msg/WrenchStamped`` (logged).
Publishes (node name ``evslip``: ``/evslip/...``; standard types only)
    ``~/window`` ``std_msgs/Float64MultiArray``, one per window, the values of
    :data:`evslip.ros.common.WINDOW_FIELDS` (their names in ``layout.dim[0].label``);
    ``~/counts`` ``geometry_msgs/Vector3Stamped`` (x raw, y edge, z corner; stamp = window end);
    ``~/slip`` ``std_msgs/Bool`` and ``~/stage`` ``std_msgs/String`` on change, ``~/grip_force``
    ``std_msgs/Float64`` per command, ``~/thresholds`` ``geometry_msgs/Vector3Stamped`` per
    calibration (all transient local); ``~/latency`` ``std_msgs/Float64MultiArray``
    (:data:`~evslip.ros.common.LATENCY_FIELDS`); ``~/faults`` ``std_msgs/String``.
Gripper (``gripper``)
    ``topic`` (``std_msgs/Float64``), ``forward_command`` (``std_msgs/Float64MultiArray`` on
    ``/<gripper_controller>/commands``, ros2_control's forward_command_controller), ``action``
    (``control_msgs/action/GripperCommand``, generated).
Services (``std_srvs/srv/Trigger``)
    ``~/start_sampling``, ``~/grasp``, ``~/start_monitoring``, ``~/recalibrate``, ``~/stop``.
View (``view``)
    the live Rerun view of ``evslip run --view`` (:class:`evslip.ros.common.NodeView`): 'web',
    'native' or an .rrd path; closed (and its report logged) when the session ends.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Any

import numpy as np

from evslip.errors import ConfigError, EvslipError, GripperError, MissingDependencyError
from evslip.io.rosbag import WRENCH_DTYPE, stamp_us
from evslip.ros import common
from evslip.runtime.sinks import NullSink

NODE_NAME = "evslip"
GRIPPERS = ("none", "topic", "forward_command", "action")


def _stamp(t_us: int) -> Any:
    from builtin_interfaces.msg import Time

    return Time(sec=int(t_us // 1_000_000), nanosec=int(t_us % 1_000_000) * 1000)


# --------------------------------------------------------------------------- gripper sinks
class Float64Sink:
    """``std_msgs/Float64`` (the force in %) on a topic."""

    def __init__(self, node: Any, topic: str) -> None:
        from std_msgs.msg import Float64

        self._msg = Float64
        self._pub = node.create_publisher(Float64, topic, _latched_qos())

    def send(self, force_pct: float, t_us: int) -> None:
        self._pub.publish(self._msg(data=float(force_pct)))

    def close(self) -> None:
        pass


class ForwardCommandSink:
    """ros2_control's ``forward_command_controller``: ``std_msgs/Float64MultiArray`` on
    ``/<controller>/commands``, one value per joint, ``force_pct * scale + offset``."""

    def __init__(self, node: Any, controller: str, joints: int, scale: float,
                 offset: float) -> None:
        from std_msgs.msg import Float64MultiArray

        if joints < 1:
            raise ConfigError(f"gripper_joints must be at least 1, got {joints}")
        self.topic = f"/{controller.strip('/')}/commands"
        self._msg = Float64MultiArray
        self.joints, self.scale, self.offset = int(joints), float(scale), float(offset)
        self._pub = node.create_publisher(Float64MultiArray, self.topic, 10)

    def send(self, force_pct: float, t_us: int) -> None:
        value = float(force_pct) * self.scale + self.offset
        self._pub.publish(self._msg(data=[value] * self.joints))

    def close(self) -> None:
        pass


class GripperActionSink:
    """``control_msgs/action/GripperCommand`` (gripper_controllers' GripperActionController):
    a goal with ``max_effort = force_pct * scale + offset`` and the closed ``position``, sent
    without waiting (the result is logged when it comes). No server: :class:`GripperError`
    (the pipeline keeps the force and re-sends)."""

    def __init__(self, node: Any, action: str, position: float, scale: float,
                 offset: float) -> None:
        from control_msgs.action import GripperCommand
        from rclpy.action import ActionClient

        self.node, self.action = node, action
        self._type = GripperCommand
        self._client = ActionClient(node, GripperCommand, action)
        self.position, self.scale, self.offset = float(position), float(scale), float(offset)
        self.goals = 0

    def send(self, force_pct: float, t_us: int) -> None:
        if not self._client.server_is_ready():
            raise GripperError(f"no control_msgs/action/GripperCommand server at {self.action}")
        goal = self._type.Goal()
        goal.command.position = self.position
        goal.command.max_effort = float(force_pct) * self.scale + self.offset
        future = self._client.send_goal_async(goal)
        self.goals += 1
        future.add_done_callback(self._accepted)

    def _accepted(self, future: Any) -> None:
        handle = future.result()
        if handle is None or not handle.accepted:
            self.node.get_logger().error(f"evslip: the gripper action {self.action} rejected a "
                                         "goal")

    def close(self) -> None:
        self._client.destroy()


def _latched_qos(depth: int = 1000) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def events_qos(reliability: str, depth: int) -> Any:
    """The event subscription's QoS: ``best_effort`` (matches the drivers' sensor-data QoS and
    any publisher) or ``reliable`` (only a reliable publisher; nothing lost on the way)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    kinds = {"best_effort": ReliabilityPolicy.BEST_EFFORT, "reliable": ReliabilityPolicy.RELIABLE}
    if reliability not in kinds:
        raise ConfigError(f"qos_reliability must be best_effort or reliable, got {reliability!r}")
    if depth < 1:
        raise ConfigError(f"qos_depth must be at least 1, got {depth}")
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=kinds[reliability], durability=DurabilityPolicy.VOLATILE)


# --------------------------------------------------------------------------- outputs
class _Outputs(common.StandardOutputs):
    """:class:`evslip.ros.common.Outputs` with rclpy publishers (standard types; the shared
    ones in :class:`~evslip.ros.common.StandardOutputs`)."""

    def __init__(self, node: Any) -> None:
        import geometry_msgs.msg
        import std_msgs.msg

        super().__init__(std_msgs.msg, geometry_msgs.msg, _stamp, frame_id="event_camera")
        self.node = node
        self.window_layout = std_msgs.msg.MultiArrayLayout(dim=[std_msgs.msg.MultiArrayDimension(
            label=",".join(common.WINDOW_FIELDS), size=len(common.WINDOW_FIELDS),
            stride=len(common.WINDOW_FIELDS))])
        latched = _latched_qos()
        # transient local as well: a subscriber that joins (or whose discovery completes)
        # late gets the last 10000 windows (5 s) too
        history = _latched_qos(10000)
        self.p_window = node.create_publisher(self.F64A, "~/window", history)
        self.p_counts = node.create_publisher(self.V3, "~/counts", history)
        self.p_slip = node.create_publisher(self.Bool, "~/slip", latched)
        self.p_stage = node.create_publisher(self.String, "~/stage", latched)
        self.p_force = node.create_publisher(self.Float64, "~/grip_force", latched)
        self.p_thresholds = node.create_publisher(self.V3, "~/thresholds", latched)
        self.p_latency = node.create_publisher(self.F64A, "~/latency", latched)
        self.p_faults = node.create_publisher(self.String, "~/faults", 100)

    def wanted(self, publisher: Any) -> bool:
        # (nobody listening: no message built; ~30 us per window saved at 2000 windows/s)
        return publisher.get_subscription_count() > 0

    def window(self, values: list[float], end_us: int) -> None:
        if self.wanted(self.p_window):
            self.p_window.publish(self.F64A(layout=self.window_layout, data=values))


# --------------------------------------------------------------------------- the node
def declare_parameters(node: Any) -> dict[str, Any]:
    """Declare every parameter (typed, described, read-only) and return their values (``None``
    for a task override that was not given)."""
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType
    from rclpy.exceptions import InvalidParameterTypeException, ParameterUninitializedException
    from rclpy.parameter import Parameter

    types = {str: (ParameterType.PARAMETER_STRING, Parameter.Type.STRING),
             int: (ParameterType.PARAMETER_INTEGER, Parameter.Type.INTEGER),
             float: (ParameterType.PARAMETER_DOUBLE, Parameter.Type.DOUBLE),
             bool: (ParameterType.PARAMETER_BOOL, Parameter.Type.BOOL)}
    values: dict[str, Any] = {}
    for p in common.params_for(2):
        code, ptype = types[p.type]
        desc = ParameterDescriptor(name=p.name, type=code, description=p.description,
                                   read_only=True)
        default = ptype if p.default is None else p.default
        try:
            node.declare_parameter(p.name, default, desc)
        except InvalidParameterTypeException:
            if p.type is not float:
                raise ConfigError(f"parameter {p.name} must be a {p.type.__name__}") from None
            # a YAML "3" for a double: taken as 3.0
            desc.type, desc.dynamic_typing = ParameterType.PARAMETER_NOT_SET, True
            node.declare_parameter(p.name, None, desc)
        try:
            value = node.get_parameter(p.name).value
        except ParameterUninitializedException:
            value = None
        if value is not None and p.type is float and isinstance(value, int):
            value = float(value)
        if value is not None and not isinstance(value, p.type):
            raise ConfigError(f"parameter {p.name} must be a {p.type.__name__}, got {value!r}")
        values[p.name] = value
    return values


class SlipNode2:
    """The rclpy wiring around a :class:`~evslip.ros.common.SessionHost`."""

    def __init__(self, node: Any) -> None:
        from geometry_msgs.msg import WrenchStamped
        from std_srvs.srv import Trigger

        self.node = node
        log = node.get_logger()
        self.params = values = declare_parameters(node)
        task = common.task_from_params(lambda name, default: values.get(name, default))
        kind = values["events_type"]
        if kind == "packet":
            from event_camera_msgs.msg import EventPacket as EventType
        elif kind == "dvs":
            from dvs_msgs.msg import EventArray as EventType
        else:
            raise ConfigError(f"events_type must be 'packet' or 'dvs', got {kind!r}")
        self.sink = self._make_sink(values)
        width, height = values["width"], values["height"]
        geometry = None
        if width and height:
            from evslip.core import SensorGeometry

            geometry = SensorGeometry(width, height)
        self.outputs = _Outputs(node)
        self._last_error = 0.0
        self.topic = values["events_topic"]
        decoder = common.EventDecoder(kind, 2)
        self.view = common.NodeView(values["view"], name=f"evslip-ros2 {self.topic}",
                                    log_info=log.info, log_error=log.error)
        self.host = common.SessionHost(
            task, self.sink, self.outputs, decoder,
            source_meta={"format": "ros2-topic", "topic": self.topic,
                         "type": EventType.__name__},
            log_path=values["log"], stall_timeout_s=values["stall_timeout_s"],
            retries=values["retries"], feature_threads=values["feature_threads"],
            geometry=geometry, latency_every=values["latency_every"],
            log_error=self._error, wrap_pipeline=self.view if self.view.enabled else None)
        self._trigger = Trigger
        self.services = [
            node.create_service(Trigger, f"~/{name}", self._service(what))
            for name, what in (("start_sampling", "SAMPLING"), ("grasp", "GRASPING"),
                               ("start_monitoring", "MONITORING"),
                               ("recalibrate", "recalibrate"), ("stop", "DONE"))]
        qos = events_qos(values["qos_reliability"], values["qos_depth"])
        self.subs = [node.create_subscription(EventType, self.topic, self._on_events, qos,
                                              raw=True)]
        self._wrench_warned = False
        if values["wrench_topic"]:
            self.subs.append(node.create_subscription(
                WrenchStamped, values["wrench_topic"], self._on_wrench, events_qos(
                    values["qos_reliability"], values["qos_depth"])))
        log.info(f"evslip: {task.name} task on {self.topic} ({EventType.__name__}, "
                 f"{values['qos_reliability']}), approach {task.approach}, window "
                 f"{task.window_us} us, gripper {values['gripper']}")

    def _make_sink(self, v: dict[str, Any]) -> Any:
        kind = v["gripper"]
        if kind == "none":
            return NullSink()
        if kind == "topic":
            return Float64Sink(self.node, v["gripper_topic"])
        if kind == "forward_command":
            return ForwardCommandSink(self.node, v["gripper_controller"], v["gripper_joints"],
                                      v["gripper_scale"], v["gripper_offset"])
        if kind == "action":
            return GripperActionSink(self.node, v["gripper_action"], v["gripper_position"],
                                     v["gripper_scale"], v["gripper_offset"])
        raise ConfigError(f"unknown gripper {kind!r}; known: {', '.join(GRIPPERS)}")

    def _error(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_error >= 1.0:  # throttled: a flood of corrupt messages
            self._last_error = now
            self.node.get_logger().error(f"evslip: {text}")

    def _on_events(self, raw: bytes) -> None:
        self.host.put_events(raw, time.perf_counter_ns())

    def _on_wrench(self, msg: Any) -> None:
        s, f, q = msg.header.stamp, msg.wrench.force, msg.wrench.torque
        row = np.array([(stamp_us(s.sec, s.nanosec), f.x, f.y, f.z, q.x, q.y, q.z)],
                       dtype=WRENCH_DTYPE)  # rounded to the microsecond, as bags are read
        if not self.host.put_wrench(row) and not self._wrench_warned:
            self._wrench_warned = True
            self.node.get_logger().warn("evslip: F/T samples before the first event message "
                                        "are not logged (set width and height to start at once)")

    def _service(self, what: str):
        def handle(request: Any, response: Any) -> Any:
            response.success, response.message = self.host.call(what)
            return response
        return handle

    def stop(self) -> dict | None:
        summary = self.host.stop()
        if summary is not None:
            lat = self.host.latency_values()
            self.node.get_logger().info(
                f"evslip: {self.host.session.status}; {summary['windows']} windows, "
                f"{summary['episodes']} episodes, {summary['commands']} commands, force "
                f"{summary['force_pct']} %; {self.host.messages} messages, "
                f"{self.host.corrupt} corrupt; end-to-end latency p50 {lat[1]:.1f} us, p99 "
                f"{lat[2]:.1f} us, max {lat[3]:.1f} us")
        return summary


def _wants_help(argv: list[str]) -> bool:
    mine = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in mine)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``evslip-ros2`` (``--ros-args -p name:=value``, ``--params-file``)."""
    argv = list(sys.argv if argv is None else argv)
    if _wants_help(argv):
        print(common.help_text(2, "evslip-ros2"), end="")
        return 0
    try:
        from evslip.ros2.env import import_rclpy

        rclpy = import_rclpy()  # may re-execute the process with the ROS 2 library path
    except MissingDependencyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # bad --ros-args
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = rclpy.create_node(NODE_NAME)
    code = 0
    wiring = None
    try:
        try:
            wiring = SlipNode2(node)
        except EvslipError as exc:
            node.get_logger().error(f"evslip: {exc}")
            print(f"error: {exc}", file=sys.stderr)
            return 2
        kind = wiring.params["executor"]
        if kind == "events":
            from rclpy.experimental import EventsExecutor

            executor = EventsExecutor()
        elif kind == "single":
            executor = SingleThreadedExecutor()
        else:
            node.get_logger().error(f"evslip: executor must be single or events, got {kind!r}")
            print(f"error: executor must be single or events, got {kind!r}", file=sys.stderr)
            return 2
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        wiring.stop()
        # let the last messages (final windows, latency, stage) reach the subscribers
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if wiring is not None:
            wiring.host.stop()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["ForwardCommandSink", "Float64Sink", "GripperActionSink", "SlipNode2", "main",
           "events_qos"]
