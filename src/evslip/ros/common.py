"""What the ROS 1 node (``evslip-ros``) and the ROS 2 node (``evslip-ros2``) share.

Both nodes are thin transport layers around one :class:`SessionHost`: the parameters (one
table, :data:`PARAMS`, read through a ``get(name, default)`` of the transport), the task they
give (:func:`task_from_params`), the :class:`~evslip.runtime.runner.LiveSession` built once the
sensor size is known, the services' semantics (:meth:`SessionHost.call`), the decoding of event
messages from their serialized bytes (:class:`EventDecoder`: ``dvs_msgs/EventArray`` and
``event_camera_msgs/EventPacket`` in ``evt3``, ``libcaer_cmp``, ``libcaer``, decoder state kept
from message to message), the end-to-end latency (:class:`ArrivalClock`: from the arrival of the
message that completes a window to the publication of that window's decision) and what is
published per window (:data:`WINDOW_FIELDS`) and the live Rerun view (:class:`NodeView`, the
``view`` parameter). A node only supplies a :class:`Outputs` (how to publish) and calls
:meth:`SessionHost.put_events` from its subscription callbacks.

Nothing here imports rospy or rclpy.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from evslip.core import MAX_SENSOR_SIZE, SensorGeometry
from evslip.detection.detectors import NEEDS_FEATURES
from evslip.errors import ConfigError, EventFormatError, EvslipError
from evslip.io.codecs import make_decoder
from evslip.io.rosbag import decode_dvs_message, packet_fields
from evslip.runtime import runlog, stages
from evslip.runtime.latency import LatencyRecorder, Percentiles
from evslip.runtime.pipeline import Pipeline, StepResult
from evslip.runtime.runner import LiveSession, realtime_gc
from evslip.runtime.sources import QueueSource
from evslip.runtime.stages import Stage

# --------------------------------------------------------------------------- parameters
#: Task fields settable one by one (``-1`` = ``None`` for the durations: wait for a service).
TASK_PARAMS = ("approach", "detector", "preset", "window_us", "sbias", "start_us", "sampling_us",
               "grasp_us", "monitoring_us", "min_force_pct", "max_force_pct", "deadline_us",
               "controller")
_DURATIONS = ("start_us", "sampling_us", "grasp_us", "monitoring_us", "deadline_us")


@dataclass(frozen=True)
class Param:
    """One node parameter: ``default`` ``None`` = unset (a task field taken from the task)."""

    name: str
    type: type
    default: Any
    description: str
    ros1: bool = True
    ros2: bool = True


#: Every parameter of the nodes, in the order ``--help`` lists them.
PARAMS: tuple[Param, ...] = (
    Param("task", str, "paper", "task TOML file, or a preset: 'paper' (timed: 1 s sampling, "
          "0.2 s grasp, then monitoring) or 'external' (every stage waits for a service)"),
    Param("approach", str, None, "task override: detection approach (feature, edge, ...)"),
    Param("detector", str, None, "task override: feature detector (harris, fast, arc)"),
    Param("preset", str, None, "task override: the detector's parameter preset"),
    Param("window_us", int, None, "task override: window length (us)"),
    Param("sbias", float, None, "task override: static uncertainty of the thresholds"),
    Param("start_us", int, None, "task override: event time the sampling starts (-1: the first "
          "event)"),
    Param("sampling_us", int, None, "task override: sampling duration (us; -1: until a service)"),
    Param("grasp_us", int, None, "task override: grasp duration (us; -1: until a service)"),
    Param("monitoring_us", int, None, "task override: monitoring duration (us; -1: until a "
          "service)"),
    Param("min_force_pct", float, None, "task override: grasp force (% of the gripper's range)"),
    Param("max_force_pct", float, None, "task override: force cap (%)"),
    Param("deadline_us", int, None, "task override: per-window deadline (us; -1: the window)"),
    Param("controller", str, None, "task override: fuzzy controller TOML file"),
    Param("width", int, 0, "sensor width (0: from the first event message)"),
    Param("height", int, 0, "sensor height (0: from the first event message)"),
    Param("log", str, "", "run-log path (HDF5; '' = none)"),
    Param("view", str, "", "live Rerun view (the [view] extra): '' none, 'web' (the web viewer "
          "on 127.0.0.1; its address is logged), 'native' (needs a display) or an .rrd path"),
    Param("stall_timeout_s", float, 0.05, "silence after which windows are closed by the wall "
          "clock (s)"),
    Param("retries", int, 2, "immediate re-sends of a failed gripper command"),
    Param("feature_threads", int, 1, "1, or 2: e-Harris on a second core"),
    Param("events_topic", str, "/dvs/events", "event topic", ros2=False),
    Param("events_topic", str, "/event_camera/events", "event topic (metavision_driver and "
          "libcaer_driver publish ~/events)", ros1=False),
    Param("events_type", str, "dvs", "message type of events_topic: 'dvs' (dvs_msgs/EventArray) "
          "or 'packet' (event_camera_msgs/EventPacket)", ros2=False),
    Param("events_type", str, "packet", "message type of events_topic: 'packet' "
          "(event_camera_msgs/msg/EventPacket) or 'dvs' (dvs_msgs/msg/EventArray)", ros1=False),
    Param("wrench_topic", str, "", "geometry_msgs WrenchStamped topic of the F/T sensor ('' = "
          "none; logged)"),
    Param("gripper", str, "none", "gripper sink: none, topic (std_msgs Float64 on "
          "gripper_topic), baxter", ros2=False),
    Param("gripper", str, "none", "gripper sink: none, topic (std_msgs/Float64 on gripper_topic), "
          "forward_command (std_msgs/Float64MultiArray on /<gripper_controller>/commands), "
          "action (control_msgs/action/GripperCommand on gripper_action)", ros1=False),
    Param("gripper_topic", str, "/evslip/gripper_force", "topic of the 'topic' gripper sink"),
    Param("baxter_side", str, "left", "Baxter gripper side", ros2=False),
    Param("baxter_hardware_id", int, -1, "Baxter gripper hardware id (-1: read it)", ros2=False),
    Param("gripper_controller", str, "gripper_controller", "forward_command_controller name: "
          "commands go to /<name>/commands", ros1=False),
    Param("gripper_joints", int, 1, "forward_command: values per command (one per joint of the "
          "controller)", ros1=False),
    Param("gripper_action", str, "/gripper_controller/gripper_cmd", "action: the "
          "GripperCommand action (gripper_controllers/GripperActionController)", ros1=False),
    Param("gripper_scale", float, 1.0, "forward_command / action: value sent = force_pct * "
          "gripper_scale + gripper_offset (action: the goal's max_effort)", ros1=False),
    Param("gripper_offset", float, 0.0, "see gripper_scale", ros1=False),
    Param("gripper_position", float, 0.0, "action: the goal's position (closed, m)", ros1=False),
    Param("qos_reliability", str, "best_effort", "event subscription: best_effort (the drivers' "
          "sensor-data QoS) or reliable", ros1=False),
    Param("qos_depth", int, 1000, "event subscription: history depth", ros1=False),
    Param("executor", str, "events", "rclpy executor: events (rclpy.experimental.EventsExecutor: "
          "~45 us per message) or single (SingleThreadedExecutor: ~430 us per message here)",
          ros1=False),
    Param("latency_every", int, 2000, "publish the latency summary every this many windows",
          ros1=True),
)


def params_for(ros_version: int) -> tuple[Param, ...]:
    return tuple(p for p in PARAMS if (p.ros1 if ros_version == 1 else p.ros2))


def help_text(ros_version: int, prog: str) -> str:
    """The ``--help`` of a node (no ROS needed)."""
    if ros_version == 1:
        usage = (f"usage: {prog} [__name:=NAME] [_param:=value ...]\n\n"
                 "The evslip slip-control loop as a ROS 1 node (rospy; Debian's ROS, the venv's "
                 "Python >= 3.11). Parameters are private (~name); docs/ros.md.\n\n")
    else:
        usage = (f"usage: {prog} [--ros-args -p name:=value ... --params-file FILE.yaml]\n\n"
                 "The evslip slip-control loop as a ROS 2 node (rclpy, ROS 2 Jazzy from PyPI, "
                 "Python 3.11). Node name 'evslip'; docs/ros2.md.\n\n")
    lines = [usage + "parameters:"]
    for p in params_for(ros_version):
        default = "(from the task)" if p.default is None else repr(p.default)
        lines.append(f"  {p.name} ({p.type.__name__}, default {default})\n      {p.description}")
    return "\n".join(lines) + "\n"


def task_from_params(get: Callable[[str, Any], Any]) -> stages.TaskScript:
    """The task of a node from ``get(name, default)`` (a preset or TOML, then the overrides)."""
    path = get("task", "") or ""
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
        if name == "controller" and value == "":
            continue
        overrides[name] = value
    try:
        return dataclasses.replace(task, **overrides)
    except TypeError as exc:
        raise ConfigError(str(exc)) from None


def check_feature_threads(value: Any, task: stages.TaskScript) -> int:
    if value not in (1, 2) or isinstance(value, bool):
        raise ConfigError(f"feature_threads must be 1 or 2, got {value!r}")
    if value == 2 and (task.approach not in NEEDS_FEATURES or task.detector != "harris"):
        raise ConfigError("feature_threads 2 is for the harris detector of a feature approach "
                          f"(approach {task.approach!r}, detector {task.detector!r})")
    return int(value)


# --------------------------------------------------------------------------- the live view
def parse_view(spec: str) -> tuple[str | None, bool, bool]:
    """The ``view`` parameter as ``(save, web, native)``; ``(None, False, False)``: no view.

    An .rrd path must end in ``.rrd`` (so a typo of 'web' is an error, not a file) in a folder
    that exists.

    >>> parse_view("web"), parse_view("")
    ((None, True, False), (None, False, False))
    """
    import os

    spec = (spec or "").strip()
    if spec == "":
        return None, False, False
    if spec == "web":
        return None, True, False
    if spec == "native":
        return None, False, True
    if spec.endswith(".rrd"):
        folder = os.path.dirname(os.path.abspath(spec))
        if not os.path.isdir(folder):
            raise ConfigError(f"view: the folder of {spec!r} does not exist")
        return spec, False, False
    raise ConfigError(f"view must be '' (none), 'web', 'native' or an .rrd path, got {spec!r}")


class NodeView:
    """A node's live Rerun view (the ``view`` parameter): the ``wrap_pipeline`` of
    :class:`SessionHost`.

    Made with the node (its thread: the web viewer, for 'web', is started here and logged,
    because it is bound to the life of the thread that starts it, and the session may start
    in a ROS 1 callback thread that ends with its connection). Called with the session's
    pipeline and source, it starts the view process on that destination
    (:func:`evslip.viz.rerun_view.view_run`, as ``evslip run --view`` does) and returns the
    pipeline that feeds it. The view never delays a window (it drops, counted) and a failing
    view never stops the node: its error is logged (at the start, or when the session ends).
    :meth:`close` (the host calls it when the session ends) logs the view's report and stops
    the web viewer.
    """

    def __init__(self, spec: str, *, name: str = "evslip",
                 log_info: Callable[[str], None] = print,
                 log_error: Callable[[str], None] = print, span_ms: float = 20.0) -> None:
        self.save, web, native = parse_view(spec)
        self.name = name
        self.log_info, self.log_error = log_info, log_error
        self.span_ms = float(span_ms)
        self.viewer: Any = None
        self.watched: Any = None
        self.destination: Any = None
        if self.save or web or native:
            from evslip.viz import rerun_view as rv

            try:
                self.destination, self.viewer = rv.open_destination(save=self.save, web=web,
                                                                    name=name)
            except (EvslipError, OSError) as exc:
                log_error(f"evslip: the view could not start, the node runs without it: {exc}")
            if self.viewer is not None:
                log_info(f"evslip: {rv.web_viewer_message(self.viewer)}")

    @property
    def enabled(self) -> bool:
        return self.destination is not None

    def __call__(self, pipeline: Pipeline, source: QueueSource) -> Any:
        from evslip.viz import rerun_view as rv

        self.watched = rv.view_run(pipeline, source, self.destination, span_ms=self.span_ms)
        return self.watched

    def close(self) -> dict | None:
        """The view's report (``None`` if it never started); the web viewer stopped."""
        from evslip.viz import rerun_view as rv

        report = None
        if self.watched is not None:
            report = self.watched.view_report
            if report is None:  # (the pipeline was not closed: close the view alone)
                report = self.watched.view.close()
            text = f"evslip: {rv.view_report_text(report, self.save)}"
            (self.log_error if report.get("error") else self.log_info)(text)
        if self.viewer is not None:
            self.viewer.stop()
        return report


# --------------------------------------------------------------------------- event messages
class EventDecoder:
    """Events of serialized event messages, one topic, decoder state kept across messages.

    ``kind``: ``"dvs"`` (``dvs_msgs/EventArray``) or ``"packet"``
    (``event_camera_msgs/EventPacket``); ``ros_version`` 1 (ROS 1 serialization) or 2 (CDR with
    its 4-byte encapsulation header, as rclpy's ``raw=True`` subscriptions and ROS 2 bags give
    it). A packet's encoding is fixed by the first packet (a change is an error); its events are
    decoded by :func:`evslip.io.codecs.make_decoder`'s decoders, the same as ``evslip run`` uses
    on a bag. :meth:`decode` raises :class:`EventFormatError` on a corrupt message: the caller
    counts it and goes on (the decoder is rebuilt, the next message decodes afresh).
    """

    def __init__(self, kind: str, ros_version: int, geometry: SensorGeometry | None = None):
        if kind not in ("dvs", "packet"):
            raise ConfigError(f"events_type must be 'dvs' or 'packet', got {kind!r}")
        self.kind = kind
        self.ros_version = ros_version
        self.geometry = geometry
        self.encoding: str | None = None
        self._decoder: Any = None
        self.messages = 0

    def size_of(self, raw: bytes) -> tuple[int, int]:
        """``(width, height)`` the message announces (0, 0 when it does not)."""
        if self.kind == "dvs":
            _, width, height = decode_dvs_message(raw, ros_version=self.ros_version)
            return width, height
        fields = packet_fields(raw, self.ros_version)
        if fields is None:
            raise EventFormatError("corrupt event_camera_msgs/EventPacket (its fields do not "
                                   "fit the message)")
        return fields[0], fields[1]

    def decode(self, raw: bytes) -> np.ndarray:
        self.messages += 1
        if self.kind == "dvs":
            return decode_dvs_message(raw, ros_version=self.ros_version)[0]
        fields = packet_fields(raw, self.ros_version)
        if fields is None:
            raise EventFormatError("corrupt event_camera_msgs/EventPacket (its fields do not "
                                   "fit the message)")
        _, _, time_base, encoding, big, data = fields
        if big:
            raise EventFormatError("big-endian event packets are not supported")
        if self._decoder is None:
            if self.geometry is None:
                raise ConfigError("the sensor size is not known yet")
            self._decoder = make_decoder(encoding, self.geometry, on_unsorted="drop")
            self.encoding = encoding
        elif encoding != self.encoding:
            raise EventFormatError(f"the encoding changes from {self.encoding!r} to "
                                   f"{encoding!r}")
        try:
            return self._decoder.decode(data, time_base_ns=time_base)
        except EventFormatError:
            # its state is that of a half-decoded packet: start the next one afresh
            self._decoder = None
            raise

    @property
    def dropped(self) -> int:
        """Events the packet decoder dropped as older than the one before."""
        return 0 if self._decoder is None else int(self._decoder.dropped)


# --------------------------------------------------------------------------- latency
class ArrivalClock:
    """The pipeline's ``clock``: when did the stream reach event time ``t_us``?

    A window ``[s, e)`` is complete once an event at or after ``e`` is in, i.e. with the first
    message whose newest event is at or after ``e``: the clock answers that message's arrival
    (``perf_counter_ns`` taken as the transport's callback is entered). So the pipeline's
    ``latency_us`` (run log, summary) runs from that arrival to the window's result (its command
    sent), and :class:`SessionHost` adds the publication of the window's decision. Windows
    closed by the stall clock (no message completed them) have no such arrival: NaN.

    Producers call :meth:`arrived` before handing the events over; the pipeline's thread calls
    the clock with increasing window ends (a deque: thread-safe append / popleft).
    """

    def __init__(self) -> None:
        self._q: collections.deque[tuple[int, int]] = collections.deque()
        #: window end (us) -> arrival (ns) of the windows closed but not yet published
        self.arrivals: dict[int, float] = {}

    def arrived(self, t_last_us: int, arrival_ns: int) -> None:
        self._q.append((t_last_us, arrival_ns))

    def __call__(self, t_us: int) -> float:
        q = self._q
        while q and q[0][0] < t_us:
            q.popleft()
        ns = float(q[0][1]) if q else math.nan
        self.arrivals[t_us] = ns
        return ns


#: The values of one ``window`` message, in order (``Float64MultiArray`` in ROS 2; thresholds
#: are those the window was judged against, NaN outside MONITORING; ``force_pct`` -1 before the
#: grasp; ``latency_us``: message arrival -> this message out, NaN when the stall clock closed it).
WINDOW_FIELDS = ("start_us", "end_us", "stage", "slip", "raw", "edge", "corner", "on", "off",
                 "raw_threshold", "edge_threshold", "corner_threshold", "force_pct",
                 "processing_us", "latency_us")
#: The values of a ``latency`` message (end-to-end, arrival -> decision published, us).
LATENCY_FIELDS = ("windows", "p50_us", "p99_us", "max_us", "mean_us")


class Outputs(Protocol):
    """What a node publishes; every method is called from the pipeline's thread."""

    def window(self, values: list[float], end_us: int) -> None: ...
    def counts(self, raw: int, edge: int, corner: int, end_us: int) -> None: ...
    def slip(self, state: bool) -> None: ...
    def stage(self, name: str) -> None: ...
    def force(self, force_pct: float) -> None: ...
    def thresholds(self, raw: float, edge: float, corner: float, t_us: int) -> None: ...
    def latency(self, values: list[float]) -> None: ...
    def fault(self, text: str) -> None: ...


class StandardOutputs:
    """The part of :class:`Outputs` both nodes share, on standard types (``std_msgs``,
    ``geometry_msgs``: the same messages in ROS 1 and ROS 2): slip (Bool), stage (String),
    grip force (Float64), faults (String), counts and thresholds (Vector3Stamped: x raw,
    y edge, z corner), latency (Float64MultiArray of :data:`LATENCY_FIELDS`).

    What differs by ROS version is passed in: the message modules (``std_msgs.msg``,
    ``geometry_msgs.msg`` of that ROS), ``stamp(t_us)`` (a ``rospy.Time`` or a
    ``builtin_interfaces/Time``) and ``frame_id`` (``None``: left empty). A node's subclass
    creates the publishers (``p_counts``, ``p_slip``, ``p_stage``, ``p_force``,
    ``p_thresholds``, ``p_latency``, ``p_faults``) and its ``window``; it may override
    :meth:`wanted` (ROS 2: no counts message built when nobody listens).
    """

    def __init__(self, std_msgs: Any, geometry_msgs: Any, stamp: Callable[[int], Any], *,
                 frame_id: str | None = None) -> None:
        self.Bool, self.Float64, self.String = std_msgs.Bool, std_msgs.Float64, std_msgs.String
        self.F64A, self.V3 = std_msgs.Float64MultiArray, geometry_msgs.Vector3Stamped
        self.stamp = stamp
        self.frame_id = frame_id
        m = len(LATENCY_FIELDS)
        self.latency_layout = std_msgs.MultiArrayLayout(dim=[std_msgs.MultiArrayDimension(
            label=",".join(LATENCY_FIELDS), size=m, stride=m)])

    def wanted(self, publisher: Any) -> bool:
        """Whether to build a per-window message for ``publisher`` (default: always)."""
        return True

    def _vector(self, x: float, y: float, z: float, t_us: int) -> Any:
        msg = self.V3()
        msg.header.stamp = self.stamp(t_us)
        if self.frame_id is not None:
            msg.header.frame_id = self.frame_id
        msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
        return msg

    def counts(self, raw: int, edge: int, corner: int, end_us: int) -> None:
        if self.wanted(self.p_counts):
            self.p_counts.publish(self._vector(float(raw), float(edge), float(corner), end_us))

    def slip(self, state: bool) -> None:
        self.p_slip.publish(self.Bool(data=bool(state)))

    def stage(self, name: str) -> None:
        self.p_stage.publish(self.String(data=name))

    def force(self, force_pct: float) -> None:
        self.p_force.publish(self.Float64(data=float(force_pct)))

    def thresholds(self, raw: float, edge: float, corner: float, t_us: int) -> None:
        self.p_thresholds.publish(self._vector(raw, edge, corner, t_us))

    def latency(self, values: list[float]) -> None:
        self.p_latency.publish(self.F64A(layout=self.latency_layout, data=values))

    def fault(self, text: str) -> None:
        self.p_faults.publish(self.String(data=text))


class _RunLog(runlog.RunLogWriter):
    """The run log of a node: written by a thread of its own, off the pipeline's thread; its
    summary also gets the transport's figures.

    The pipeline appends a few rows per packet (about 2000 window rows a second with 1 ms
    packets). Written by the pipeline's thread, every flush (each 0.5 s) stalled the windows
    behind it: the writer joins its queued pieces with ``np.concatenate``, ~50 us per piece for
    these structured dtypes (25-50 ms per flush), and the HDF5 writes take 1-5 ms more. Here
    :meth:`append` only copies the rows into one preallocated block per table, under a lock; a
    writer thread hands the blocks over and writes them every :attr:`FLUSH_EVERY_S` (HDF5 holds
    the GIL ~1 ms per write call at most). :meth:`close` writes the rest.
    """

    extra: Callable[[], dict] | None = None
    BLOCK_ROWS = 8192
    FLUSH_EVERY_S = 0.5

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        # the writer never flushes by itself: the thread below does
        super().__init__(*args, flush_every_s=1e9, buffer_rows=1 << 62, **kwargs)
        self._blocks: dict[str, list] = {}
        self._lock = threading.Lock()
        self._io = threading.Lock()  # one HDF5 writer at a time (the thread, close)
        self._stop = threading.Event()
        #: An error of the writer thread (e.g. a full disk), reported at close.
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="evslip-runlog", daemon=True)
        self._thread.start()

    def append(self, table: str, rows: Any) -> None:
        dtype = runlog.TABLES[table]
        if not isinstance(rows, np.ndarray):
            rows = np.array([rows], dtype=dtype)
        if not rows.size:
            return
        with self._lock:
            block = self._blocks.get(table)
            if block is None:
                block = self._blocks[table] = [[], np.empty(self.BLOCK_ROWS, dtype=dtype), 0]
            full, buf, n = block
            if n + rows.size > buf.shape[0]:  # (a burst: keep the block, start another)
                full.append(buf[:n])
                buf = block[1] = np.empty(max(self.BLOCK_ROWS, rows.size), dtype=dtype)
                n = 0
            buf[n:n + rows.size] = rows
            block[2] = n + rows.size

    def _hand_over(self) -> None:
        """Move the gathered rows to the writer's queue (one piece per table)."""
        with self._lock:
            taken = []
            for table, block in self._blocks.items():
                full, buf, n = block
                if n or full:
                    parts = [*full, buf[:n].copy()]
                    block[0], block[2] = [], 0
                    taken.append((table, parts))
        for table, parts in taken:
            rows = parts[0] if len(parts) == 1 else np.concatenate(parts)
            super().append(table, rows)

    def _run(self) -> None:
        while not self._stop.wait(self.FLUSH_EVERY_S):
            try:
                with self._io:
                    if self.closed:
                        return
                    self._hand_over()
                    super().flush()
            except BaseException as exc:  # a full disk...: kept, raised again by close
                self.error = exc
                return

    def flush(self) -> None:
        with self._io:
            self._hand_over()
            super().flush()

    def close(self, *, status: str = "complete", summary: Any = None) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(10)
        if summary is not None and self.extra is not None:
            try:
                summary = {**dict(summary), **self.extra()}
            except Exception:  # the log must still be closed
                pass
        with self._io:
            if not self.closed:
                self._hand_over()
            super().close(status=status, summary=summary)
        if self.error is not None:
            raise ConfigError(f"the run log could not be written: {self.error}")


#: GIL switch interval of a node's process (CPython's default: 5 ms).
SWITCH_INTERVAL_S = 0.0002


# --------------------------------------------------------------------------- the session host
class SessionHost:
    """The transport-independent part of a node: builds and runs the :class:`LiveSession`.

    Parameters
    ----------
    task, sink:
        The task and the gripper sink (the pipeline's).
    outputs:
        How to publish (an :class:`Outputs`).
    decoder:
        The :class:`EventDecoder` of the event topic.
    source_meta:
        Written to the run log (``{"format": "ros2-topic", "topic": ...}``).
    log_error:
        ``log_error(text)`` for the node's logger (throttled by the node if it likes).
    wrap_pipeline:
        ``wrap_pipeline(pipeline, source)`` returns the pipeline the session runs (e.g. a
        :class:`NodeView`: the live view), called once the source exists, before the session
        starts. If it raises, the error is logged and the session runs the pipeline as it is;
        its ``close()``, if it has one, is called when the session ends (:meth:`stop`).
    """

    def __init__(self, task: stages.TaskScript, sink: Any, outputs: Outputs,
                 decoder: EventDecoder, *, source_meta: dict, log_path: str = "",
                 stall_timeout_s: float = 0.05, retries: int = 2, feature_threads: int = 1,
                 geometry: SensorGeometry | None = None, latency_every: int = 2000,
                 log_error: Callable[[str], None] = print,
                 wrap_pipeline: Callable[[Pipeline, QueueSource], Any] | None = None) -> None:
        self.task = task
        self.wrap_pipeline = wrap_pipeline
        self.sink = sink
        self.out = outputs
        self.decoder = decoder
        self.source_meta = dict(source_meta)
        self.log_path = log_path
        self.stall_timeout_s = float(stall_timeout_s)
        if not self.stall_timeout_s > 0:
            raise ConfigError(f"stall_timeout_s must be positive, got {stall_timeout_s!r}")
        self.retries = int(retries)
        self.feature_threads = check_feature_threads(feature_threads, task)
        self.latency_every = max(1, int(latency_every))
        self.log_error = log_error
        self.session: LiveSession | None = None
        self.clock = ArrivalClock()
        #: arrival -> decision published, every window (the run log's summary ``transport``)
        self.e2e = LatencyRecorder(task.deadline)
        self._recent = collections.deque(maxlen=self.latency_every)
        self._since_latency = 0
        self._life = threading.Lock()
        self._stopped = False
        self._pending_sampling = False
        self._last_slip: bool | None = None
        self._wrench_before_start = False
        #: messages taken, corrupt messages (counted, reported, skipped), wrong types
        self.messages = 0
        self.corrupt = 0
        self.corrupt_reasons: collections.Counter[str] = collections.Counter()
        self.summary: dict | None = None
        if geometry is not None:
            decoder.geometry = geometry
            self._start(geometry)

    # -- start -------------------------------------------------------------------------------
    def _start(self, geometry: SensorGeometry) -> None:
        log = None
        if self.log_path:
            log = _RunLog(self.log_path, task=self.task.to_dict(), source=self.source_meta,
                          width=geometry.width, height=geometry.height,
                          window_us=self.task.window_us)
            log.extra = self.transport_summary
        pipeline = Pipeline(self.task, geometry=geometry, sink=self.sink, log=log,
                            retries=self.retries, feature_threads=self.feature_threads)
        pipeline.warmup()
        pipeline.clock = self.clock  # after the warm-up (its throwaway windows)
        realtime_gc()
        # The transport's callback thread and the pipeline's thread share the GIL: with
        # CPython's default 5 ms switch interval, a message arriving while the pipeline runs
        # waits up to 5 ms (10 windows) for its callback; the ROS nodes ask for a switch every
        # SWITCH_INTERVAL_S instead.
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        source = QueueSource(geometry, stall_timeout_s=self.stall_timeout_s,
                             metadata=self.source_meta)
        if self.wrap_pipeline is not None:
            try:
                pipeline = self.wrap_pipeline(pipeline, source)
            except Exception as exc:  # (the view's): the node runs without it
                self.log_error(f"the view could not start, the node runs without it: "
                               f"{type(exc).__name__}: {exc}")
        if self._pending_sampling:
            pipeline.trigger("SAMPLING")
        self.session = LiveSession(pipeline, source, on_step=self._on_step,
                                   on_error=self._on_error).start()
        self.out.stage(pipeline.stage.name)

    @property
    def started(self) -> bool:
        return self.session is not None

    # -- input -------------------------------------------------------------------------------
    def put_events(self, raw: bytes, arrival_ns: int) -> None:
        """One serialized event message (from a subscription callback)."""
        try:
            if self.session is None:
                # under the lock: a stop during the warm-up waits for it, then stops the new
                # session; two callback threads do not both start one
                with self._life:
                    if self._stopped:
                        return
                    if self.session is None:
                        width, height = self.decoder.size_of(raw)
                        if not (0 < width <= MAX_SENSOR_SIZE and 0 < height <= MAX_SENSOR_SIZE):
                            width, height = 240, 180  # DAVIS 240C, as rpg_dvs_ros defaults
                        geometry = SensorGeometry(width, height)
                        self.decoder.geometry = geometry
                        self._start(geometry)
            events = self.decoder.decode(raw)
        except EvslipError as exc:
            self._corrupt(str(exc))
            return
        self.messages += 1
        if events.size:
            self.clock.arrived(int(events["t"][-1]), arrival_ns)
        self.session.source.put(events)

    def _corrupt(self, reason: str) -> None:
        self.corrupt += 1
        self.corrupt_reasons[reason[:120]] += 1
        text = f"corrupt event message #{self.corrupt} skipped: {reason}"
        self.log_error(text)
        try:
            self.out.fault(text)
        except Exception:
            pass

    def put_wrench(self, row: np.ndarray) -> bool:
        """F/T rows (logged); ``False`` when the run has not started (not logged)."""
        if self.session is None:
            return False
        self.session.source.put(QueueSource.NO_EVENTS, row)
        return True

    # -- services ----------------------------------------------------------------------------
    def call(self, what: str) -> tuple[bool, str]:
        """A service: ``SAMPLING``, ``GRASPING``, ``MONITORING``, ``recalibrate`` or ``DONE``.
        Returns ``(success, message)``; takes effect at the next window boundary."""
        if self.session is None:
            if what == "SAMPLING":
                with self._life:
                    if self.session is None:
                        self._pending_sampling = True
                        return True, "SAMPLING from the first window"
            else:
                return False, "no event received yet"
        try:
            if what == "recalibrate":
                t = self.session.recalibrate()
            else:
                t = self.session.trigger(what)
        except EvslipError as exc:
            return False, str(exc)
        at = "the first window" if t is None else f"t = {t} us"
        return True, f"{what} from {at}"

    # -- output ------------------------------------------------------------------------------
    def _on_step(self, step: StepResult) -> None:
        try:
            self._publish_step(step)
        except Exception as exc:  # logged; the session counts it and the loop goes on
            self.log_error(f"publishing a step failed: {type(exc).__name__}: {exc}")
            raise

    def _publish_step(self, step: StepResult) -> None:
        out = self.out
        for change in step.stage_changes:
            out.stage(change.stage.name)
        n = len(step)
        if n:
            counts = step.counts
            w = counts.window_us
            starts = counts.start_us.tolist()
            raws, edges, corners = (counts.raw.tolist(), counts.edge.tolist(),
                                    counts.corner.tolist())
            ons, offs = counts.on.tolist(), counts.off.tolist()
            stage_col, slip_col = step.stage.tolist(), step.slip.tolist()
            force_col, proc_col = step.force_pct.tolist(), step.processing_us.tolist()
            th = self.session.pipeline.thresholds
            th_vals = (math.nan,) * 3 if th is None else (th.raw, th.edge, th.corner)
            nan3 = (math.nan,) * 3
            arrivals = self.clock.arrivals
            monitoring = int(Stage.MONITORING)
            for i in range(n):
                end = starts[i] + w
                force = force_col[i]
                slip = bool(slip_col[i])
                values = [float(starts[i]), float(end), float(stage_col[i]), float(slip),
                          float(raws[i]), float(edges[i]), float(corners[i]), float(ons[i]),
                          float(offs[i]),
                          *(th_vals if stage_col[i] == monitoring else nan3),
                          force if force == force else -1.0, proc_col[i], math.nan]
                arrival = arrivals.pop(end, math.nan)
                if slip != self._last_slip:
                    self._last_slip = slip
                    out.slip(slip)
                # the decision is out once the window message is: the latency ends here
                lat = (time.perf_counter_ns() - arrival) / 1e3 if arrival == arrival else math.nan
                values[-1] = lat
                out.window(values, end)
                self.e2e.record_window(proc_col[i], lat)
                if lat == lat:
                    self._recent.append(lat)
                out.counts(raws[i], edges[i], corners[i], end)
            self._since_latency += n
            if self._since_latency >= self.latency_every:
                self._since_latency = 0
                self.publish_latency(recent=True)
        for t in step.thresholds:
            out.thresholds(float(t.raw), float(t.edge), float(t.corner),
                           int(self.session.pipeline.counter.next_start_us))
        for command in step.commands:
            if command.sent:
                out.force(command.force_pct)

    def latency_values(self, *, recent: bool = False) -> list[float]:
        if recent:
            p = Percentiles.of(np.fromiter(self._recent, dtype=np.float64))
        else:
            p = self.e2e.summary().latency
        return [float(p.n), p.p50_us, p.p99_us, p.max_us, p.mean_us]

    def publish_latency(self, *, recent: bool = False) -> None:
        self.out.latency(self.latency_values(recent=recent))

    def transport_summary(self) -> dict:
        """The run log's ``transport`` summary: end-to-end latency, message counts."""
        return {"transport": {
            "end_to_end_latency": dict(zip(LATENCY_FIELDS, self.latency_values(), strict=True)),
            "definition": "arrival of the message that completes a window -> publication of "
                          "the window's decision (us)",
            "messages": self.messages, "corrupt_messages": self.corrupt,
            "corrupt_reasons": dict(self.corrupt_reasons),
            "decoder_dropped": self.decoder.dropped, "encoding": self.decoder.encoding,
            "publish_errors": 0 if self.session is None else self.session.callback_errors,
        }}

    def _on_error(self, exc: BaseException) -> None:
        self.log_error(f"the pipeline stopped: {type(exc).__name__}: {exc}")

    # -- stop --------------------------------------------------------------------------------
    def stop(self) -> dict | None:
        """Finish the task, publish the last windows, close the log and the sink (idempotent)."""
        with self._life:
            if self._stopped:
                return self.summary
            self._stopped = True
        try:
            if self.session is not None:
                self.summary = self.session.stop()
                try:
                    self.publish_latency()
                except Exception:
                    pass
            else:
                self.sink.close()
        finally:
            close = getattr(self.wrap_pipeline, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as exc:
                    self.log_error(f"closing the view failed: {type(exc).__name__}: {exc}")
        return self.summary
