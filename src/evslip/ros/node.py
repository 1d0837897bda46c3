"""``evslip-ros``: the online slip-control loop as a ROS 1 node (rospy).

A thin layer: it reads its parameters, builds the transport-agnostic
:class:`evslip.runtime.runner.LiveSession` (pipeline + push source + worker thread) and wires
it to ROS. A ROS 2 adapter would be the same wiring with rclpy; nothing below the wiring knows
about ROS.

Subscribes
    ``~events_topic`` (default ``/dvs/events``): ``dvs_msgs/EventArray``, taken as
    ``rospy.AnyMsg`` and decoded from the serialized bytes with numpy
    (:func:`evslip.io.rosbag.decode_dvs_message`); ``~wrench_topic`` (default none):
    ``geometry_msgs/WrenchStamped`` (logged).
Publishes
    ``~window`` (``evslip_msgs/SlipWindow``, generated at run time): every window's stage, slip
    state, counts (raw, edge, corner, on, off), force and processing time; ``~slip``
    (``std_msgs/Bool``, latched): the slip state when it changes; ``~grip_force``
    (``std_msgs/Float64``, latched): every grip command that left; ``~stage``
    (``std_msgs/String``, latched): the stage when it changes.
Services (``std_srvs/Trigger``)
    ``~start_sampling``, ``~grasp``, ``~start_monitoring``, ``~recalibrate``, ``~stop``.
Parameters (private)
    ``task`` (TOML path, default: the ``paper`` preset; ``external`` = every stage waits for a
    service), ``approach``, ``detector``, ``preset``, ``window_us``, ``sbias``, ``sampling_us``,
    ``grasp_us``, ``monitoring_us`` (-1 = wait for a service), ``min_force_pct``,
    ``max_force_pct``, ``gripper`` (``none``, ``topic``, ``baxter``), ``gripper_topic``,
    ``baxter_side``, ``baxter_hardware_id`` (-1 = read it), ``log`` (run-log path, "" = none),
    ``width``/``height`` (0 = from the messages), ``stall_timeout_s``, ``retries``,
    ``feature_threads`` (1, or 2: e-Harris on a second core).

Run it with the venv's Python (``evslip-ros``, or ``python -m evslip.ros.node``): it appends
Debian's ``/usr/lib/python3/dist-packages`` to ``sys.path`` to find rospy (see
:mod:`evslip.runtime.ros1_env`). Stop it with Ctrl-C / SIGINT / ``rosnode kill``: the task is
finished and the run log flushed.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
from typing import Any

from evslip.core import SensorGeometry
from evslip.detection.detectors import NEEDS_FEATURES
from evslip.errors import ConfigError, EvslipError
from evslip.io.rosbag import decode_dvs_message, decode_wrench_message
from evslip.runtime import runlog, sinks, stages
from evslip.runtime.pipeline import Pipeline, StepResult
from evslip.runtime.ros1_env import check_master, import_rospy
from evslip.runtime.ros1_msgs import message_class, trigger_service_class
from evslip.runtime.runner import LiveSession, realtime_gc
from evslip.runtime.sources import QueueSource

#: Task fields settable one by one as private parameters (-1 = None for the durations).
TASK_PARAMS = ("approach", "detector", "preset", "window_us", "sbias", "start_us", "sampling_us",
               "grasp_us", "monitoring_us", "min_force_pct", "max_force_pct", "deadline_us")
_DURATIONS = ("start_us", "sampling_us", "grasp_us", "monitoring_us", "deadline_us")


EVENTS_TYPE = "dvs_msgs/EventArray"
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


def task_from_params(get: Any) -> stages.TaskScript:
    """The task of the node from ``get(name, default)`` (``rospy.get_param`` on ``~name``)."""
    path = get("task", "")
    if path in ("", "paper"):
        task = stages.TASK_PRESETS["paper"]
    elif path in stages.TASK_PRESETS:
        task = stages.TASK_PRESETS[path]
    else:
        task = stages.load_task(path)
    overrides: dict[str, Any] = {}
    for name in TASK_PARAMS:
        value = get(name, None)
        if value is None:
            continue
        if name in _DURATIONS:
            value = None if int(value) < 0 else int(value)
        overrides[name] = value
    try:
        return dataclasses.replace(task, **overrides)
    except TypeError as exc:
        raise ConfigError(str(exc)) from None


class SlipNode:
    """The ROS wiring around a :class:`LiveSession` (see the module docstring)."""

    def __init__(self, rospy: Any) -> None:
        self.rospy = rospy
        from std_msgs.msg import Bool, Float64, String

        def get(name: str, default: Any) -> Any:
            return rospy.get_param("~" + name, default)

        self.task = task_from_params(get)
        width, height = int(get("width", 0)), int(get("height", 0))
        self.events_topic = get("events_topic", "/dvs/events")
        wrench_topic = get("wrench_topic", "")
        self._first = threading.Event()
        self._geometry: SensorGeometry | None = (SensorGeometry(width, height)
                                                 if width and height else None)
        self._pending: list[Any] = []
        self.session: LiveSession | None = None
        self._stopped = False
        self._life = threading.Lock()  # start (first event) vs stop (shutdown)
        self._wrench_before_start = False
        self._window_cls = message_class("evslip_msgs/SlipWindow")
        self._pub_window = rospy.Publisher("~window", self._window_cls, queue_size=4096)
        self._pub_slip = rospy.Publisher("~slip", Bool, queue_size=16, latch=True)
        self._pub_force = rospy.Publisher("~grip_force", Float64, queue_size=16, latch=True)
        self._pub_stage = rospy.Publisher("~stage", String, queue_size=16, latch=True)
        self._Bool, self._Float64, self._String = Bool, Float64, String
        self._seq = 0
        self._last_slip: bool | None = None

        kind = get("gripper", "none")
        hw = int(get("baxter_hardware_id", -1))
        self.sink = sinks.make_sink(kind, topic=get("gripper_topic", "/evslip/gripper_force"),
                                    side=get("baxter_side", "left"),
                                    hardware_id=None if hw < 0 else hw)
        self.log_path = get("log", "")
        self.stall_timeout_s = float(get("stall_timeout_s", 0.05))
        self.retries = int(get("retries", 2))
        self.feature_threads = get("feature_threads", 1)
        if self.feature_threads not in (1, 2) or isinstance(self.feature_threads, bool):
            raise ConfigError(f"~feature_threads must be 1 or 2, got {self.feature_threads!r}")
        if self.feature_threads == 2 and (self.task.approach not in NEEDS_FEATURES
                                          or self.task.detector != "harris"):
            raise ConfigError("~feature_threads 2 is for the harris detector of a feature "
                              f"approach (approach {self.task.approach!r}, detector "
                              f"{self.task.detector!r})")

        trigger = trigger_service_class()
        self._trigger_cls = trigger
        self._services = [
            rospy.Service("~start_sampling", trigger, lambda r: self._call("SAMPLING")),
            rospy.Service("~grasp", trigger, lambda r: self._call("GRASPING")),
            rospy.Service("~start_monitoring", trigger, lambda r: self._call("MONITORING")),
            rospy.Service("~recalibrate", trigger, lambda r: self._call("recalibrate")),
            rospy.Service("~stop", trigger, lambda r: self._call("DONE")),
        ]
        if self._geometry is not None:
            self._start(self._geometry)
        self._subs = [rospy.Subscriber(self.events_topic, rospy.AnyMsg, self._on_events,
                                       queue_size=None, buff_size=1 << 24)]
        if wrench_topic:
            self._subs.append(rospy.Subscriber(wrench_topic, rospy.AnyMsg, self._on_wrench,
                                               queue_size=None))
        rospy.on_shutdown(self.stop)
        rospy.loginfo("evslip: %s task on %s (approach %s, window %d us, gripper %s)",
                      self.task.name, self.events_topic, self.task.approach,
                      self.task.window_us, kind)

    # -- setup once the sensor size is known ---------------------------------------------------
    def _start(self, geometry: SensorGeometry) -> None:
        log = None
        if self.log_path:
            log = runlog.RunLogWriter(self.log_path, task=self.task.to_dict(),
                                      source={"format": "ros1-topic", "topic": self.events_topic},
                                      width=geometry.width, height=geometry.height,
                                      window_us=self.task.window_us)
        pipeline = Pipeline(self.task, geometry=geometry, sink=self.sink, log=log,
                            retries=self.retries, feature_threads=self.feature_threads)
        pipeline.warmup()
        realtime_gc()
        source = QueueSource(geometry, stall_timeout_s=self.stall_timeout_s,
                             metadata={"format": "ros1-topic", "topic": self.events_topic})
        self.session = LiveSession(pipeline, source, on_step=self._publish,
                                   on_error=self._on_error).start()
        self._publish_stage(pipeline.stage.name)

    def _on_events(self, msg: Any) -> None:
        declared = wrong_type(msg, EVENTS_TYPE)
        if declared is not None:
            self.rospy.logerr_throttle(5.0, f"evslip: {self.events_topic} carries {declared}, "
                                            f"not {EVENTS_TYPE}; ignored")
            return
        try:
            events, width, height = decode_dvs_message(msg._buff)
        except EvslipError as exc:
            self.rospy.logerr_throttle(1.0, f"evslip: bad dvs_msgs/EventArray: {exc}")
            return
        if self.session is None:
            # under the lock: a shutdown (stop) during the warm-up waits for it and then stops
            # the new session, and two callback threads do not both start one
            with self._life:
                if self._stopped:
                    return
                if self.session is None:
                    self._start(SensorGeometry(width or 240, height or 180))
        self.session.source.put(events)

    def _on_wrench(self, msg: Any) -> None:
        declared = wrong_type(msg, WRENCH_TYPE)
        if declared is not None:
            self.rospy.logerr_throttle(5.0, f"evslip: the wrench topic carries {declared}, "
                                            f"not {WRENCH_TYPE}; ignored")
            return
        if self.session is None:
            # the run starts with the first event message (sensor size unknown before)
            if not self._wrench_before_start:
                self._wrench_before_start = True
                self.rospy.logwarn("evslip: F/T samples before the first event message are "
                                   "not logged (set ~width and ~height to start at once)")
            return
        try:
            self.session.source.put(QueueSource.NO_EVENTS, decode_wrench_message(msg._buff))
        except EvslipError as exc:
            self.rospy.logerr_throttle(1.0, f"evslip: bad WrenchStamped: {exc}")

    # -- services ------------------------------------------------------------------------------
    def _call(self, what: str) -> Any:
        response = self._trigger_cls._response_class
        if self.session is None:
            return response(success=False, message="no event received yet")
        try:
            if what == "recalibrate":
                t = self.session.recalibrate()
            else:
                t = self.session.trigger(what)
        except EvslipError as exc:
            return response(success=False, message=str(exc))
        at = "the first window" if t is None else f"t = {t} us"
        return response(success=True, message=f"{what} from {at}")

    # -- publishing ----------------------------------------------------------------------------
    def _publish_stage(self, name: str) -> None:
        self._pub_stage.publish(self._String(data=name))

    def _publish(self, step: StepResult) -> None:
        try:
            self._publish_step(step)
        except Exception as exc:  # logged; the session counts it and the loop goes on
            self.rospy.logerr_throttle(5.0, f"evslip: publishing a step failed: "
                                            f"{type(exc).__name__}: {exc}")
            raise

    def _publish_step(self, step: StepResult) -> None:
        rospy = self.rospy
        counts = step.counts
        for change in step.stage_changes:
            self._publish_stage(change.stage.name)
        w = counts.window_us
        for i in range(len(counts)):
            end = int(counts.start_us[i]) + w
            msg = self._window_cls()
            msg.header.seq = self._seq
            msg.header.stamp = rospy.Time(end // 1_000_000, (end % 1_000_000) * 1000)
            self._seq += 1
            msg.start_us, msg.end_us = int(counts.start_us[i]), end
            msg.stage = int(step.stage[i])
            msg.slip = bool(step.slip[i])
            msg.raw, msg.edge, msg.corner = (int(counts.raw[i]), int(counts.edge[i]),
                                             int(counts.corner[i]))
            msg.on, msg.off = int(counts.on[i]), int(counts.off[i])
            force = float(step.force_pct[i])
            msg.force_pct = force if force == force else -1.0
            msg.processing_us = float(step.processing_us[i])
            self._pub_window.publish(msg)
            if msg.slip != self._last_slip:
                self._last_slip = msg.slip
                self._pub_slip.publish(self._Bool(data=msg.slip))
        for command in step.commands:
            if command.sent:
                self._pub_force.publish(self._Float64(data=command.force_pct))

    def _on_error(self, exc: BaseException) -> None:
        self.rospy.logerr(f"evslip: the pipeline stopped: {type(exc).__name__}: {exc}")

    def stop(self) -> None:
        with self._life:
            if self._stopped:
                return
            self._stopped = True
        if self.session is not None:
            summary = self.session.stop()
            self.rospy.loginfo("evslip: %s; %d windows, %d episodes, %d commands, force %s %%",
                               self.session.status, summary["windows"], summary["episodes"],
                               summary["commands"], summary["force_pct"])
        else:
            self.sink.close()


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``evslip-ros`` (ROS remapping arguments ``_param:=value`` accepted)."""
    argv = sys.argv if argv is None else argv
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
