"""Event sources of the online runtime: what feeds :class:`evslip.runtime.pipeline.Pipeline`.

A source is iterable and yields :class:`Packet` objects: a chunk of events (sorted,
:data:`~evslip.core.EVENT_DTYPE`), ``until_us`` (the stream is known complete before that event
time, which closes windows on a quiet sensor), optional F/T rows, and, for real-time sources, a
``clock`` mapping event time to the wall clock (``time.perf_counter_ns``) at which the stream
reached it, used for the latency figures.

- :class:`ReplaySource`: any recording :func:`evslip.io.open_events` reads (or an in-memory
  :class:`~evslip.core.EventArray`), at real-time pace (``speed=1``, or any factor) or as fast as
  possible (``speed=None``), one window per packet.
- :class:`SimulationSource`: the MuJoCo simulator (:class:`evslip.sim.simulation.Simulation`),
  stepped one window at a time; with :class:`~evslip.runtime.sinks.SimulatedGripperSink` the loop
  is closed (the command of window *k* acts on the physics from window *k + 1*).
- :class:`QueueSource`: a thread-safe push source (ROS callbacks, camera threads); when nothing
  arrives for ``stall_timeout_s`` it still advances time, so windows close on time.
- :class:`RosTopicSource`: a ROS 1 ``dvs_msgs/EventArray`` topic (raw bytes decoded with numpy)
  into a :class:`QueueSource`.
- :class:`DvCameraSource` (iniVation cameras through ``dv-processing`` 2.x),
  :class:`DvNetworkSource` (DV's TCP event stream, ``dv+tcp://HOST:PORT``; their dv-processing
  helpers are in :mod:`evslip.runtime.dv_sources`) and :class:`NeuromorphicDriversSource`
  (Prophesee and iniVation through ``neuromorphic-drivers``): optional packages, not
  dependencies of evslip; a missing package is a :class:`~evslip.errors.MissingDependencyError`,
  a missing camera a :class:`~evslip.errors.SourceError`, both with a plain message (see
  ``docs/live-sources.md``).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, EventArray, SensorGeometry, empty_events
from evslip.errors import ConfigError, MissingDependencyError, SourceError
from evslip.io.stream import EventStream
from evslip.runtime import dv_sources as _dv
from evslip.runtime.runlog import WRENCH_DTYPE

_NO_EVENTS = empty_events(0)


@dataclass(frozen=True)
class Packet:
    """One delivery of a source.

    Attributes
    ----------
    events:
        Events, sorted by ``t`` (may be empty).
    until_us:
        Every event before this time has been delivered (``None``: unknown).
    wrench:
        F/T rows of :data:`~evslip.runtime.runlog.WRENCH_DTYPE` (or ``None``).
    """

    events: np.ndarray
    until_us: int | None = None
    wrench: np.ndarray | None = None


def _as_wrench(rows: Any) -> np.ndarray | None:
    if rows is None:
        return None
    rows = np.asarray(rows)
    if rows.dtype.names is None or not set(WRENCH_DTYPE.names) <= set(rows.dtype.names):
        raise ConfigError(f"wrench rows need the fields {WRENCH_DTYPE.names}")
    out = np.zeros(rows.shape[0], dtype=WRENCH_DTYPE)
    for name in WRENCH_DTYPE.names:
        out[name] = rows[name]
    return out


class RealTimeClock:
    """Maps event time to wall time for a stream played at ``speed`` x real time."""

    def __init__(self, origin_us: int, speed: float, start_ns: int | None = None) -> None:
        self.origin_us = int(origin_us)
        self.speed = float(speed)
        self.start_ns = time.perf_counter_ns() if start_ns is None else int(start_ns)

    def __call__(self, t_us: int) -> int:
        return self.start_ns + int((int(t_us) - self.origin_us) * 1000.0 / self.speed)

    def wait_until(self, t_us: int, *, spin_us: float = 150.0) -> None:
        """Sleep until the wall clock reaches event time ``t_us`` (spinning the last bit)."""
        target = self(t_us)
        remaining = target - time.perf_counter_ns()
        if remaining > spin_us * 1000:
            time.sleep((remaining - spin_us * 1000) / 1e9)
        while time.perf_counter_ns() < target:
            pass


class ReplaySource:
    """Replay a recording window by window.

    Parameters
    ----------
    recording:
        A path (any format :func:`evslip.io.open_events` reads), an open
        :class:`~evslip.io.stream.EventStream`, an :class:`~evslip.core.EventArray`, or an event
        array (then ``geometry`` is needed).
    speed:
        ``None`` = as fast as possible; a positive factor = paced at ``speed`` x real time (1 = the
        recording's own pace); each window's packet is released when the wall clock reaches the
        window's end.
    window_us:
        Packet length; use the pipeline's window so packets and windows coincide.
    wrench:
        F/T rows to deliver alongside (``"auto"``: read them from a ROS bag that has them).
    chunk_size:
        Reader chunk size.
    """

    def __init__(self, recording: Any, *, speed: float | None = None, window_us: int = 500,
                 geometry: SensorGeometry | None = None, wrench: Any = None,
                 chunk_size: int = 1 << 16, **options: Any) -> None:
        if speed is not None and not (float(speed) > 0):
            raise ConfigError(f"replay speed must be positive (or None for as fast as possible), "
                              f"got {speed!r}")
        if not isinstance(window_us, int) or window_us <= 0:
            raise ConfigError(f"window_us must be a positive integer, got {window_us!r}")
        self.speed = None if speed is None else float(speed)
        self.window_us = int(window_us)
        self._stream: EventStream | None = None
        self._array: np.ndarray | None = None
        path = None
        if isinstance(recording, EventArray):
            self._array, self.geometry = recording.events, recording.geometry
            self.metadata = dict(recording.metadata)
        elif isinstance(recording, np.ndarray):
            if geometry is None:
                raise ConfigError("replaying a bare event array needs its geometry")
            if recording.dtype != EVENT_DTYPE:
                raise ConfigError(f"events must be of dtype {EVENT_DTYPE}")
            self._array, self.geometry, self.metadata = recording, geometry, {}
        elif isinstance(recording, EventStream):
            self._stream, self.geometry = recording, recording.geometry
            self.metadata = dict(recording.metadata)
        else:
            from evslip.io import open_events

            path = os.fspath(recording)
            self._stream = open_events(path, chunk_size=chunk_size, **options)
            self.geometry = self._stream.geometry
            self.metadata = dict(self._stream.metadata)
        if geometry is not None and geometry != self.geometry:
            raise ConfigError(f"geometry {geometry} given for a {self.geometry} recording")
        if isinstance(wrench, str) and wrench == "auto":
            wrench = self._auto_wrench(path)
        self.wrench = _as_wrench(wrench)
        self.metadata["replay_speed"] = "max" if self.speed is None else self.speed
        self.chunk_size = int(chunk_size)
        self.clock: RealTimeClock | None = None

    def _auto_wrench(self, path: str | None) -> np.ndarray | None:
        if path is None or self.metadata.get("format") not in ("rosbag1", "rosbag2"):
            return None
        wrench_topics = [t["name"] for t in self.metadata.get("topics", [])
                         if t.get("type", "").endswith("WrenchStamped")]
        if not wrench_topics:
            return None
        from evslip.io.rosbag import read_wrench

        return read_wrench(path, wrench_topics[0])

    def _chunks(self) -> Iterator[np.ndarray]:
        if self._array is not None:
            for i in range(0, self._array.shape[0], self.chunk_size):
                yield self._array[i:i + self.chunk_size]
        else:
            yield from self._stream

    def __iter__(self) -> Iterator[Packet]:
        w = self.window_us
        origin: int | None = None
        k = 0  # index of the next window to release
        pending = _NO_EVENTS
        wrench = self.wrench
        wi = 0

        def release(events: np.ndarray, until: int | None) -> Packet:
            nonlocal wi
            rows = None
            if wrench is not None:
                wj = wrench.shape[0] if until is None else int(
                    np.searchsorted(wrench["t"], until, side="left"))
                rows, wi = wrench[wi:wj], wj
            if self.clock is not None and until is not None:
                self.clock.wait_until(until)
            return Packet(events, until, rows)

        for chunk in self._chunks():
            if chunk.size == 0:
                continue
            if origin is None:
                origin = int(chunk["t"][0])
                if self.speed is not None:
                    self.clock = RealTimeClock(origin, self.speed)
            ev = np.concatenate([pending, chunk]) if pending.size else chunk
            t = ev["t"]
            complete = (int(t[-1]) - origin) // w  # windows 0 .. complete-1 are complete
            while k < complete:
                end = origin + (k + 1) * w
                i = int(np.searchsorted(t, end, side="left"))
                if i == 0 and self.speed is None:
                    # A gap: as fast as possible, one packet closes all its empty windows.
                    k = (int(t[0]) - origin) // w
                    yield release(_NO_EVENTS, origin + k * w)
                    continue
                yield release(ev[:i], end)
                ev, t = ev[i:], t[i:]
                k += 1
            pending = ev
        if origin is not None:
            yield release(pending, None)

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()


class SimulationSource:
    """The simulator as a source, stepped one window at a time (closed loop with its gripper).

    Parameters
    ----------
    simulation:
        An :class:`evslip.sim.simulation.Simulation` (anything with ``advance_to(t_us)``
        returning a step with ``events`` and ``wrench``, and a ``geometry``).
    duration_us:
        Length of the run (default: the simulation's ``duration_us``).
    speed:
        ``None`` = as fast as the simulator runs; a factor = paced like a real-time replay.
    """

    def __init__(self, simulation: Any, *, duration_us: int | None = None, window_us: int = 500,
                 speed: float | None = None, start_us: int = 0) -> None:
        if not hasattr(simulation, "advance_to"):
            raise ConfigError(f"SimulationSource needs an evslip.sim Simulation, got "
                              f"{type(simulation).__name__}")
        self.simulation = simulation
        if duration_us is None:
            scenario = getattr(simulation, "scenario", None)
            if getattr(scenario, "duration_s", None) is not None:
                duration_us = round(scenario.duration_s * 1e6)
        if duration_us is None:
            raise ConfigError("SimulationSource needs duration_us (the simulation has none)")
        self.duration_us = int(duration_us)
        self.window_us = int(window_us)
        self.start_us = int(start_us)
        self.speed = None if speed is None else float(speed)
        geometry = getattr(simulation, "geometry", None)
        if geometry is None:
            camera = getattr(simulation, "camera", None)
            geometry = getattr(camera, "geometry", None)
        if not isinstance(geometry, SensorGeometry):
            raise ConfigError("the simulation does not say its sensor geometry")
        self.geometry = geometry
        scenario = getattr(simulation, "scenario", None)
        self.metadata = {"format": "simulation",
                         "scenario": str(getattr(scenario, "name", scenario)),
                         "seed": int(getattr(simulation, "seed", 0))}
        self.clock: RealTimeClock | None = None

    def __iter__(self) -> Iterator[Packet]:
        if self.speed is not None:
            self.clock = RealTimeClock(self.start_us, self.speed)
        t = self.start_us
        end = self.start_us + self.duration_us
        while t < end:
            t = min(t + self.window_us, end)
            step = self.simulation.advance_to(t)
            events = np.asarray(step.events.events if isinstance(step.events, EventArray)
                                else step.events)
            wrench = getattr(step, "wrench", None)
            if self.clock is not None:
                self.clock.wait_until(t)
            yield Packet(events, t, _as_wrench(wrench) if wrench is not None and len(wrench)
                         else None)

    def close(self) -> None:
        pass


_CLOSED = object()


@dataclass
class _QueueItem:
    events: np.ndarray
    wrench: np.ndarray | None
    arrived_ns: int = field(default_factory=time.perf_counter_ns)


#: How often a blocked producer or an idle iterator looks at the closed flag (seconds).
_POLL_S = 0.1


def check_stall_timeout(stall_timeout_s: float | None) -> None:
    """A source's ``stall_timeout_s``: positive seconds, or ``None`` (only events close windows)."""
    if stall_timeout_s is not None and not float(stall_timeout_s) > 0:
        raise ConfigError(f"stall_timeout_s must be positive (or None: never), got "
                          f"{stall_timeout_s!r}")


class QueueSource:
    """A push source: producers call :meth:`put` from any thread; the pipeline iterates.

    When no events arrive for ``stall_timeout_s`` (a stalled driver, a cut cable; F/T rows alone
    do not count), the source yields an empty packet whose ``until_us`` is the last event time
    plus the wall time elapsed since it arrived, every ``stall_timeout_s``, so windows keep
    closing on time (empty, hence no slip). Events arriving
    later with older timestamps are then dropped by the pipeline's backwards-time policy.

    Parameters
    ----------
    geometry:
        Sensor size.
    stall_timeout_s:
        Silence after which time is advanced by the wall clock (``None`` = never).
    maxsize:
        Queue bound in packets (0 = unbounded); a full queue blocks the producer.
    """

    #: An empty event chunk (to push F/T rows alone).
    NO_EVENTS = _NO_EVENTS

    def __init__(self, geometry: SensorGeometry, *, stall_timeout_s: float | None = 0.05,
                 maxsize: int = 0, metadata: dict | None = None) -> None:
        check_stall_timeout(stall_timeout_s)
        if not isinstance(maxsize, int) or maxsize < 0:
            raise ConfigError(f"maxsize must be a non-negative integer, got {maxsize!r}")
        self.geometry = geometry
        self.metadata = dict(metadata or {"format": "live"})
        self.stall_timeout_s = stall_timeout_s
        self._queue: queue.Queue = queue.Queue(maxsize)
        self._closed = threading.Event()
        self.clock = None
        self.stalls = 0
        #: Why the stream ended, for the user (set by sources whose input can stop by itself:
        #: a camera unplugged, a network writer gone), ``None`` while it runs.
        self.end_reason: str | None = None

    def put(self, events: np.ndarray, wrench: np.ndarray | None = None) -> None:
        """Hand over a chunk of events (and/or F/T rows). On a full bounded queue this waits
        for room, or returns (dropping the chunk) once the source is closed."""
        item = _QueueItem(events, _as_wrench(wrench))
        while not self._closed.is_set():
            try:
                self._queue.put(item, timeout=_POLL_S)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        """End the stream: iteration stops after the queued packets. Never blocks: on a full
        queue the iterator ends once it has drained it."""
        if not self._closed.is_set():
            self._closed.set()
            try:
                self._queue.put_nowait(_CLOSED)
            except queue.Full:
                pass

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def __iter__(self) -> Iterator[Packet]:
        # The stall clock runs from the last packet *with events*: F/T rows alone (a live
        # wrench topic next to a dead camera) must not keep the windows from closing.
        step_ns = None if self.stall_timeout_s is None else int(self.stall_timeout_s * 1e9)
        last_t: int | None = None
        last_arrival = time.perf_counter_ns()
        due_ns: int | None = None  # when time is next advanced by the wall clock
        advanced_to: int | None = None
        while True:
            if due_ns is None:
                timeout = _POLL_S if self.stall_timeout_s is None else self.stall_timeout_s
            else:
                timeout = max(0.0, (due_ns - time.perf_counter_ns()) / 1e9)
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                if self._closed.is_set():
                    return  # closed on a full queue (no end marker), now drained
                # nothing queued (a backlog is never a stall) and no events for a step
                if due_ns is not None:
                    now = time.perf_counter_ns()
                    until = last_t + (now - last_arrival) // 1000
                    if advanced_to is None or until > advanced_to:
                        advanced_to = until
                        self.stalls += 1
                        yield Packet(_NO_EVENTS, until)
                    due_ns = now + step_ns
                continue
            if item is _CLOSED:
                return
            if item.events.size:
                last_t = max(int(item.events["t"][-1]), last_t if last_t is not None else -2**62)
                last_arrival = item.arrived_ns
                if step_ns is not None:
                    due_ns = last_arrival + step_ns
            yield Packet(item.events, None, item.wrench)


class RosTopicSource(QueueSource):
    """A ROS 1 ``dvs_msgs/EventArray`` topic (and optionally ``geometry_msgs/WrenchStamped``).

    Subscribes with ``rospy.AnyMsg`` and decodes each message's serialized bytes with numpy
    (:func:`evslip.io.rosbag.decode_dvs_message`), no per-event Python objects. Needs a
    running ROS master; initialises an anonymous node when none runs in this process, after
    checking within a few seconds that the master answers
    (:func:`evslip.runtime.ros1_env.check_master`; :class:`SourceError` naming
    ``ROS_MASTER_URI`` otherwise).
    """

    def __init__(self, topic: str = "/dvs/events", *, geometry: SensorGeometry | None = None,
                 wrench_topic: str | None = None, stall_timeout_s: float | None = 0.05,
                 first_message_timeout_s: float = 10.0) -> None:
        from evslip.io.rosbag import decode_dvs_message, decode_wrench_message
        from evslip.runtime.ros1_env import ensure_node

        rospy = ensure_node()
        self._decode = decode_dvs_message
        self._decode_wrench = decode_wrench_message
        self.topic = topic
        self._first: list[SensorGeometry] = []
        self._got_first = threading.Event()
        self._subs = [rospy.Subscriber(topic, rospy.AnyMsg, self._on_events,
                                       queue_size=None, buff_size=1 << 24)]
        if wrench_topic:
            self._subs.append(rospy.Subscriber(wrench_topic, rospy.AnyMsg, self._on_wrench))
        if geometry is None:
            if not self._got_first.wait(first_message_timeout_s):
                self.close_subscriptions()
                raise SourceError(f"no dvs_msgs/EventArray on {topic} within "
                                  f"{first_message_timeout_s} s; pass the geometry or check the "
                                  "driver")
            geometry = self._first[0]
        super().__init__(geometry, stall_timeout_s=stall_timeout_s,
                         metadata={"format": "ros1-topic", "topic": topic})

    def _on_events(self, msg: Any) -> None:
        events, width, height = self._decode(msg._buff)
        if not self._got_first.is_set():
            self._first.append(SensorGeometry(int(width) or 240, int(height) or 180))
            self._got_first.set()
        if hasattr(self, "_queue"):
            self.put(events)

    def _on_wrench(self, msg: Any) -> None:
        if hasattr(self, "_queue"):
            self.put(_NO_EVENTS, self._decode_wrench(msg._buff))

    def close_subscriptions(self) -> None:
        for sub in self._subs:
            sub.unregister()
        self._subs = []

    def close(self) -> None:
        self.close_subscriptions()
        super().close()


#: The fields of neuromorphic-drivers' polarity events (``packet.polarity_events``): ``t`` us,
#: ``x``, ``y``, ``on`` (bool).
ND_EVENT_FIELDS = ("t", "x", "y", "on")


def nd_events(raw: np.ndarray) -> np.ndarray:
    """neuromorphic-drivers polarity events (:data:`ND_EVENT_FIELDS`) as
    :data:`~evslip.core.EVENT_DTYPE` (a copy); :class:`~evslip.errors.SourceError` when the
    fields are not those (a driver version this source does not know)."""
    missing = [f for f in ND_EVENT_FIELDS if f not in (raw.dtype.names or ())]
    if missing:
        raise SourceError(f"neuromorphic-drivers polarity events lack the fields {missing} "
                          f"(dtype {raw.dtype}): an unsupported driver version")
    events = np.empty(len(raw), dtype=EVENT_DTYPE)
    events["t"], events["x"], events["y"] = raw["t"], raw["x"], raw["y"]
    events["p"] = raw["on"]
    return events


def pick_nd_device(listed: list[Any], serial: str | None) -> Any:
    """The device to open among ``neuromorphic_drivers.list_devices()``: the first usable one,
    or the one with ``serial``; :class:`~evslip.errors.SourceError` saying what was found
    otherwise (a device the driver lists with an error, e.g. no USB permission, is named)."""
    if not listed:
        raise SourceError("no neuromorphic-drivers camera found: list_devices() lists none (is "
                          "one plugged in? on Linux, allow USB access with its udev rules: "
                          "neuromorphic-drivers-install-udev-rules)")
    chosen = [d for d in listed if serial is None or d.serial == serial]
    if not chosen:
        found = ", ".join(f"{d.name.value} {d.serial}" for d in listed)
        raise SourceError(f"no neuromorphic-drivers camera with serial {serial!r} found "
                          f"(found: {found})")
    usable = [d for d in chosen if d.error is None]
    if not usable:
        d = chosen[0]
        raise SourceError(f"the neuromorphic-drivers camera {d.name.value} "
                          f"{d.serial or ''} cannot be used: {d.error}")
    return usable[0]


class NeuromorphicDriversSource(QueueSource):
    """A live Prophesee or iniVation camera through ``neuromorphic-drivers``
    (``pip install 'evslip[nd]'``).

    Opens the first usable device that ``list_devices()`` finds (or the one with ``serial``).
    A reader thread moves each packet's polarity events (:data:`ND_EVENT_FIELDS`; times in
    microseconds, the device's clock) into the queue. The device is opened with an iterator
    timeout of ``poll_s`` so that the thread sees :meth:`close` even when the camera sends
    nothing. The stream ends when the device fails (unplugged): :attr:`end_reason` says so and
    the iterator raises the :class:`~evslip.errors.SourceError` after the events received.

    Parameters
    ----------
    serial:
        The device's serial number (``None``: the first usable device).
    stall_timeout_s:
        See :class:`QueueSource` (a camera that stops sending).
    poll_s:
        The driver's iterator timeout: how long :meth:`close` may wait for the reader thread
        to notice it when no packet comes.
    """

    def __init__(self, serial: str | None = None, *, stall_timeout_s: float | None = 0.05,
                 poll_s: float = _POLL_S) -> None:
        try:
            import neuromorphic_drivers as nd
        except ImportError as exc:
            raise MissingDependencyError("live Prophesee/iniVation cameras", "nd",
                                         "neuromorphic-drivers") from exc
        try:
            listed = nd.list_devices()
        except Exception as exc:  # the driver's RuntimeError, e.g. "Other error" without USB
            raise SourceError(f"no neuromorphic-drivers camera found: listing USB devices "
                              f"failed ({exc}; can this process see the USB bus?)") from exc
        chosen = pick_nd_device(listed, serial)
        try:
            self._device = nd.open(serial=chosen.serial, iterator_timeout=float(poll_s))
        except Exception as exc:
            raise SourceError(f"the neuromorphic-drivers camera {chosen.name.value} "
                              f"{chosen.serial} was found but could not be opened: {exc}"
                              ) from exc
        props = self._device.properties()
        super().__init__(SensorGeometry(int(props.width), int(props.height)),
                         stall_timeout_s=stall_timeout_s,
                         metadata={"format": "neuromorphic-drivers",
                                   "camera": str(chosen.name.value),
                                   "serial": str(self._device.serial())})
        self.n_received = 0
        #: USB overflows the driver reported (packets it dropped because its ring was full).
        self.overflows = 0
        self._error: SourceError | None = None
        self._thread = threading.Thread(target=self._read, daemon=True, name="evslip-nd-reader")
        self._thread.start()

    def _events(self, packet: Any) -> np.ndarray | None:
        raw = getattr(packet, "polarity_events", None)
        if raw is None or len(raw) == 0:
            return None
        overflow = getattr(packet, "polarity_events_overflow_indices", None)
        if overflow is not None:
            self.overflows += len(overflow)
        return nd_events(raw)

    def _read(self) -> None:
        name = f"the neuromorphic-drivers camera {self.metadata['serial']}"
        try:
            for _status, packet in self._device:
                if self.closed:
                    break
                if packet is None:  # the iterator timeout: nothing came for poll_s
                    continue
                events = self._events(packet)
                if events is not None:
                    self.n_received += events.shape[0]
                    self.put(events)
        except SourceError as exc:
            self._error = exc
        except Exception as exc:
            self._error = SourceError(f"{name} failed after {self.n_received} events: {exc}")
        finally:
            if self.end_reason is None:
                self.end_reason = (str(self._error) if self._error is not None
                                   else f"{name}: closed after {self.n_received} events")
            self._device.close()
            QueueSource.close(self)

    def __iter__(self) -> Iterator[Packet]:
        yield from super().__iter__()
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        QueueSource.close(self)
        if threading.current_thread() is not self._thread:
            self._thread.join(2.0)


class DvInputSource(QueueSource):
    """A :class:`QueueSource` fed from a dv-processing input (a camera or a network reader) by
    a reader thread that polls ``getNextEventBatch()`` (non-blocking in dv-processing: it
    returns ``None`` when nothing is buffered) every ``poll_s``.

    Event times are kept as the input gives them (microseconds, DV's clock: Unix time), as in
    the AEDAT4 files DV records, so a live run and a run on the recording of the same stream
    have the same windows. The geometry is the input's own event resolution.

    The stream ends (the iterator stops, :attr:`end_reason` says why) when the input stops
    running: a camera unplugged, the network writer gone. While it runs but sends nothing, the
    stall clock keeps windows closing. A failure of the library while reading is raised by the
    iterator as a :class:`~evslip.errors.SourceError` after the events received before it.
    """

    def __init__(self, dv_input: Any, *, what: str, stall_timeout_s: float | None,
                 metadata: dict, poll_s: float = _dv.POLL_S) -> None:
        resolution = dv_input.getEventResolution()
        if resolution is None:
            raise SourceError(f"{what} does not say its event resolution")
        width, height = (int(v) for v in resolution)
        super().__init__(SensorGeometry(width, height), stall_timeout_s=stall_timeout_s,
                         metadata=metadata)
        self.what = what
        self.poll_s = float(poll_s)
        self.n_received = 0
        self._input = dv_input
        self._error: SourceError | None = None
        self._thread = threading.Thread(target=self._read, daemon=True, name="evslip-dv-reader")
        self._thread.start()

    def _read(self) -> None:
        dv_input = self._input
        reason = None
        try:
            while not self.closed:
                batch = dv_input.getNextEventBatch()
                if batch is None:
                    if not dv_input.isRunning():
                        # the input stopped; take what it still buffers, then end
                        while (batch := dv_input.getNextEventBatch()) is not None:
                            self._deliver(batch)
                        reason = self._stopped_reason()
                        break
                    time.sleep(self.poll_s)
                    continue
                self._deliver(batch)
        except Exception as exc:  # the library's own RuntimeErrors: a corrupt packet, USB
            self._error = SourceError(f"{self.what} failed after {self.n_received} events: "
                                      f"{_dv.dv_message(exc)}")
            reason = str(self._error)
        finally:
            if reason is None:
                reason = f"{self.what}: closed after {self.n_received} events"
            if self.end_reason is None:
                self.end_reason = reason
            QueueSource.close(self)

    def _deliver(self, batch: Any) -> None:
        if batch.size():
            events = _dv.dv_events(batch.numpy())
            self.n_received += events.shape[0]
            self.put(events)

    def _stopped_reason(self) -> str:
        return f"{self.what} stopped after {self.n_received} events"

    def __iter__(self):
        yield from super().__iter__()
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        """Stop reading and release the input (the camera, the network connection)."""
        if self.end_reason is None and not self.closed:
            self.end_reason = f"{self.what}: closed after {self.n_received} events"
        QueueSource.close(self)
        if threading.current_thread() is not self._thread:
            self._thread.join(_dv.JOIN_S)
            if not self._thread.is_alive():
                self._input = None  # the library object goes: camera released, socket closed


class DvCameraSource(DvInputSource):
    """A live iniVation camera (DAVIS, DVXplorer...) through dv-processing 2.x.

    Parameters
    ----------
    camera_name:
        Serial number (``00000499``) or DV camera name (``DAVIS346_00000499``); empty: the
        first camera found.
    stall_timeout_s:
        See :class:`~evslip.runtime.sources.QueueSource` (a camera that stops sending).
    """

    def __init__(self, camera_name: str = "", *, stall_timeout_s: float | None = 0.05) -> None:
        dv = _dv.import_dv()
        try:
            descriptors = list(dv.io.camera.discover())
        except Exception as exc:
            raise SourceError(f"no iniVation camera found: listing USB cameras failed "
                              f"({_dv.dv_message(exc)})") from exc
        descriptor = _dv.pick_dv_camera(descriptors, camera_name)
        try:
            camera = dv.io.camera.open(descriptor)
        except Exception as exc:
            raise SourceError(f"the iniVation camera {_dv.camera_label(descriptor)} was found but "
                              f"could not be opened: {_dv.dv_message(exc)} (in use by another "
                              f"program?)") from exc
        if not camera.isEventStreamAvailable():
            raise SourceError(f"the iniVation camera {camera.getCameraName()} gives no event "
                              "stream")
        name = camera.getCameraName()
        super().__init__(camera, what=f"the iniVation camera {name}",
                         stall_timeout_s=stall_timeout_s,
                         metadata={"format": "dv-camera", "camera": name})

    def _stopped_reason(self) -> str:
        return f"{self.what} stopped after {self.n_received} events (unplugged?)"


class DvNetworkSource(DvInputSource):
    """The event stream of a DV network output (TCP), e.g. DV's *Network TCP server* output
    module, or a ``dv.io.NetworkWriter`` of another program.

    Parameters
    ----------
    host, port:
        Where the writer listens (a name or an address).
    stall_timeout_s:
        See :class:`~evslip.runtime.sources.QueueSource`: the writer is connected but silent.
        Over a network, raise it above the link's worst hiccup, or windows close ahead of
        late events, which are then dropped (``none``: only the stream closes windows).
    connect_timeout_s:
        Limit on reaching the writer and receiving its stream header.

    Only plain TCP streams: DV's encrypted (TLS) output needs certificates this source does not
    take.
    """

    def __init__(self, host: str, port: int, *, stall_timeout_s: float | None = 0.05,
                 connect_timeout_s: float = _dv.CONNECT_TIMEOUT_S) -> None:
        if not isinstance(port, int) or not 0 < port < 65536:
            raise ConfigError(f"the port of a DV network stream is 1..65535, got {port!r}")
        if not float(connect_timeout_s) > 0:
            raise ConfigError(f"connect_timeout_s must be positive, got {connect_timeout_s!r}")
        check_stall_timeout(stall_timeout_s)  # (before connecting)
        dv = _dv.import_dv()
        where = _dv.format_address(host, port)
        address = _dv.resolve_host(host, port)
        _dv.probe_dv_stream(address, port, timeout_s=float(connect_timeout_s), where=where)
        try:
            reader = dv.io.NetworkReader(address, port)
        except Exception as exc:
            message = _dv.dv_message(exc)
            if "End of file" in message:  # closed between the probe and this connection
                message += (" (the writer closed the connection before its stream header: "
                            "at its maximum number of clients?)")
            raise SourceError(f"DV network stream {where}: {message}") from exc
        if not reader.isEventStreamAvailable():
            raise SourceError(f"DV network stream {where} carries no events (an output of "
                              "another kind: frames, IMU...?)")
        camera = reader.getCameraName()
        super().__init__(reader, what=f"the DV network stream {where}",
                         stall_timeout_s=stall_timeout_s,
                         metadata={"format": "dv-network", "address": where, "camera": camera})
        self.host, self.port = host, port

    @classmethod
    def from_url(cls, spec: str, **kwargs: Any) -> DvNetworkSource:
        """From ``dv+tcp://HOST:PORT[?stall_timeout_s=S|none]`` (``evslip run``'s SOURCE)."""
        host, port, options = _dv.parse_dv_address(spec)
        if "stall_timeout_s" in options:
            kwargs.setdefault("stall_timeout_s", _dv.stall_option(options["stall_timeout_s"]))
        return cls(host, port, **kwargs)

    def _stopped_reason(self) -> str:
        return (f"{self.what} ended: the writer closed the connection after "
                f"{self.n_received} events")


def make_source(spec: str | os.PathLike[str], *, speed: float | None = None, window_us: int = 500,
                seed: int = 0, duration_us: int | None = None,
                simulation_factory: Callable[..., Any] | None = None,
                **options: Any) -> ReplaySource | SimulationSource | QueueSource:
    """Build a source from the ``SOURCE`` argument of ``evslip run``.

    - ``sim:NAME`` -- the simulator running scenario ``NAME`` (closed loop);
    - ``ros:TOPIC`` -- a ROS 1 ``dvs_msgs/EventArray`` topic;
    - ``dv:`` or ``dv:CAMERA`` -- an iniVation camera (dv-processing; ``CAMERA`` is its serial
      number or DV name, e.g. ``DAVIS346_00000499``);
    - ``dv+tcp://HOST:PORT`` -- the event stream of a DV network output (TCP); append
      ``?stall_timeout_s=S`` (or ``none``) to change the stall clock;
    - ``nd:`` or ``nd:SERIAL`` -- a neuromorphic-drivers camera;
    - anything else -- a recording to replay.
    """
    text = os.fspath(spec)
    kind, sep, rest = text.partition(":")
    if sep and kind == "sim":
        if simulation_factory is None:
            from evslip.sim.simulation import Simulation as simulation_factory
        sim = simulation_factory(rest, seed=seed, scripted_grip=False)
        return SimulationSource(sim, duration_us=duration_us, window_us=window_us, speed=speed)
    if sep and kind == "ros":
        return RosTopicSource(rest or "/dvs/events")
    if sep and kind == "dv":
        return DvCameraSource(rest)
    if sep and kind == "dv+tcp":
        return DvNetworkSource.from_url(text)
    if sep and kind == "nd":
        return NeuromorphicDriversSource(rest or None)
    return ReplaySource(text, speed=speed, window_us=window_us, **options)

