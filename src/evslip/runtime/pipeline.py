"""The online pipeline: features -> windows -> detection -> fuzzy control -> safety unit -> gripper.

:class:`Pipeline` is fed event chunks (:meth:`Pipeline.feed`) and time (:meth:`Pipeline.advance_to`)
and, for every window that completes, decides the stage (:mod:`~evslip.runtime.stages`), samples
the noise, detects slip, and on the first window of each slip episode (the incipient slip) asks
the fuzzy controller for a force, passes it through the safety unit and sends it to the gripper
sink, within the processing of that same window. It chains the streaming objects of the other
stages and holds no detection or control logic of its own:
:class:`evslip.features.FeatureDetector`, :class:`evslip.detection.windows.WindowCounter`,
:class:`evslip.detection.calibration.NoiseSampler`,
:class:`evslip.detection.detectors.SlipDetector`,
:class:`evslip.detection.episodes.EpisodeTracker`, the controller of :mod:`evslip.control` and its
safety unit.

The parts
    :class:`Pipeline` is the composition of six small objects, each with one concern:
    :class:`~evslip.runtime.event_gate.EventGate` (which events of a chunk are taken, their
    labels, the drop counts), :class:`~evslip.runtime.stage_clock.StageClock` (the stage
    machine and the requested transitions, applied at window boundaries),
    :class:`~evslip.runtime.noise_calibration.NoiseCalibration` (the thresholds set when a
    sampling stage ends, the quietness check),
    :class:`~evslip.runtime.window_processor.WindowProcessor` (the fused window kernel, one
    call per chunk, and what is done with the windows it closes),
    :class:`~evslip.runtime.commands.ForceResponse` (controller -> safety unit) and
    :class:`~evslip.runtime.commands.CommandChannel` (the last check, the send, its retries);
    they report to one :class:`~evslip.runtime.faults.FaultLog`.
    :func:`~evslip.runtime.warmup.warm_up_loop` loads their kernels before the stream.

Windows and stages
    Windows start at the first event (or ``task.start_us``) and tile time, as in ``evslip detect``.
    A window belongs to the stage in force at its start; the noise is sampled from the windows
    lying entirely inside the sampling interval (``calibrate``'s rule); monitoring judges the
    windows starting at or after the start of MONITORING. External triggers and re-calibration
    take effect at the next window boundary after the latest event seen. So a timed task with
    ``grasp_us=0`` gives exactly the windows, thresholds, decisions and episodes of
    :func:`evslip.detection.pipeline.detect` with ``sampling=(0, sampling_us)``.

Faults (each is recorded in :attr:`Pipeline.faults` and the run log's ``faults`` table)
    *stalled source*: :meth:`advance_to` (sources call it through ``Packet.until_us``) closes the
    windows of a silent stream on time; they are empty, hence never slip (the calibration floor
    makes a threshold at least one event).
    *timestamps going backwards*: policy ``"drop"`` (default): every event older than the newest
    event already accepted is dropped and counted (``backwards`` fault, one per chunk), because the
    windows before it are already closed and decided; ``"error"``: raise
    :class:`~evslip.errors.SourceError`.
    *events outside the sensor*: dropped and counted (``invalid`` fault).
    *gripper command fails*: retried ``retries`` times at once; if it still fails the gripper keeps
    the last force it accepted (the force is never lowered), the failure is reported
    (``gripper`` fault, command status ``failed``) and the command is tried again at every
    following window until it goes through or a higher force replaces it.
    *controller error* (a :class:`~evslip.errors.ControlError` or any exception of the
    controller): no command, the force is held (``controller`` fault).
    *sampling not quiet*: when a sampling stage ends, its windows are checked for a burst
    (:func:`evslip.detection.calibration.sampling_warnings`: one window far above the stage's
    99th percentile sets the threshold); each finding is a ``sampling`` fault, kept in
    :attr:`Pipeline.sampling_warnings` too. The thresholds are used all the same.
    *observer fails*: an ``event_tap`` that raises is switched off (``observer`` fault); the
    loop goes on.
    *Ctrl-C*: see :func:`evslip.runtime.runner.run`; :meth:`close` flushes the run log.

Force invariant
    Within a task the commanded force never decreases and never exceeds ``task.max_force_pct``:
    the safety unit enforces it, and :meth:`~evslip.runtime.commands.CommandChannel.guard`
    checks every command once more before it leaves (a violation is clipped and reported as a
    ``safety`` fault).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.detection import _kernels as DK
from evslip.detection.calibration import MIN_SAMPLING_WINDOWS, NoiseSampler, Thresholds
from evslip.detection.detectors import NEEDS_FEATURES, check_labels_fit
from evslip.detection.episodes import Episode
from evslip.detection.fused import FusedWindowDetector
from evslip.errors import ConfigError, SourceError
from evslip.runtime.commands import CommandChannel, ForceResponse, GripCommand
from evslip.runtime.event_gate import BACKWARDS_POLICIES, EventGate
from evslip.runtime.faults import Fault, FaultLog
from evslip.runtime.latency import LatencyRecorder, LatencySummary
from evslip.runtime.noise_calibration import NoiseCalibration
from evslip.runtime.runlog import RunLogWriter
from evslip.runtime.sinks import GripperSink, NullSink
from evslip.runtime.stage_clock import StageClock
from evslip.runtime.stages import Stage, TaskScript
from evslip.runtime.warmup import warm_up_loop
from evslip.runtime.window_processor import StepResult, WindowProcessor

__all__ = ["BACKWARDS_POLICIES", "Fault", "GripCommand", "Pipeline", "StepResult"]

_NONE = DK.F_NONE
_NO_T = np.zeros(0, dtype=np.int64)
_NO_I8 = np.zeros(0, dtype=np.int8)
_NO_EVENTS = np.zeros(0, dtype=EVENT_DTYPE)


def _default_controller(task: TaskScript) -> Any:
    from evslip import control

    if task.controller is not None:
        return control.load_controller(task.controller)
    kwargs = {}
    if task.edge_range is not None:
        kwargs["edge_range"] = task.edge_range
    if task.corner_range is not None:
        kwargs["corner_range"] = task.corner_range
    return control.make_paper_controller(**kwargs)


def _default_safety(task: TaskScript) -> Any:
    from evslip.control import SafetyUnit

    return SafetyUnit(task.min_force_pct, task.max_force_pct)


def _default_features(task: TaskScript, geometry: SensorGeometry, feature_detector: Any,
                      threads: int, uses_features: bool) -> Any:
    if threads != 1:
        if not uses_features:
            raise ConfigError(f"feature_threads={threads!r}: the {task.approach!r} "
                              "approach uses no feature detector")
        if feature_detector is not None:
            raise ConfigError("feature_threads is for the default feature detector; build "
                              "the one you give with threads=...")
    if feature_detector is None and uses_features:
        from evslip.features import make_detector

        feature_detector = make_detector(task.detector, preset=task.preset, geometry=geometry,
                                         threads=threads)
    if uses_features:
        check_labels_fit(task.approach, feature_detector)
    return feature_detector


class Pipeline:
    """The online slip-control loop of one task (see the module docstring).

    Parameters
    ----------
    task:
        The task script (stages, detection and force settings).
    geometry:
        Sensor size of the source.
    sink:
        Where grip commands go (default: a :class:`~evslip.runtime.sinks.NullSink`).
    controller:
        Anything with ``decide(edge, corner) -> float | None`` (default: from the task: its
        controller file, else the paper controller with the task's input ranges).
    safety:
        The safety unit (default ``SafetyUnit(task.min_force_pct, task.max_force_pct)``).
    feature_detector:
        Default ``make_detector(task.detector, preset=task.preset, geometry=geometry,
        threads=feature_threads)`` when the approach needs features.
    log:
        A :class:`~evslip.runtime.runlog.RunLogWriter` (or ``None``).
    clock:
        ``clock(t_us) -> perf_counter_ns`` at which the stream reached event time ``t_us`` (real
        time sources), for the latency figures.
    retries:
        Immediate re-sends of a failed gripper command.
    on_backwards:
        ``"drop"`` or ``"error"`` (see the module docstring).
    min_sampling_windows:
        Fewest sampling windows a calibration takes (``calibrate``'s rule).
    feature_threads:
        Threads of the default feature detector: 2 runs e-Harris on the caller and a worker
        thread, same labels, ~1.6x less time per window, a second core kept busy while the
        stream flows (:mod:`evslip.features.threads`). Only for ``harris``.
    event_tap:
        ``event_tap(events, labels)`` is called with every chunk's accepted events and their
        labels (``None`` for an approach without features) once the windows the chunk closed
        are decided and their commands sent, on the caller's thread: for observers such as a
        live view (so an observer never delays a decision; it does delay the next chunk).
        Both arrays are only valid during the call (copy what you keep); keep it short.
    """

    def __init__(self, task: TaskScript, *, geometry: SensorGeometry,
                 sink: GripperSink | None = None, controller: Any = None, safety: Any = None,
                 feature_detector: Any = None, log: RunLogWriter | None = None,
                 clock: Callable[[int], int] | None = None, retries: int = 2,
                 on_backwards: str = "drop", min_sampling_windows: int = MIN_SAMPLING_WINDOWS,
                 feature_threads: int = 1,
                 event_tap: Callable[[np.ndarray, np.ndarray | None], Any] | None = None) -> None:
        if not isinstance(task, TaskScript):
            raise ConfigError(f"task must be a TaskScript, got {type(task).__name__}")
        if on_backwards not in BACKWARDS_POLICIES:
            raise ConfigError(f"on_backwards must be one of {BACKWARDS_POLICIES}, "
                              f"got {on_backwards!r}")
        if not isinstance(retries, int) or retries < 0:
            raise ConfigError(f"retries must be a non-negative integer, got {retries!r}")
        if event_tap is not None and not callable(event_tap):
            raise ConfigError(f"event_tap must be callable, got {type(event_tap).__name__}")
        min_sampling_windows = int(min_sampling_windows)
        if (task.sampling_us is not None
                and task.sampling_us // task.window_us < min_sampling_windows):
            # refused now rather than when the sampling ends, mid-run
            raise ConfigError(
                f"sampling_us={task.sampling_us} holds {task.sampling_us // task.window_us} "
                f"window(s) of {task.window_us} us; calibrating needs at least "
                f"{min_sampling_windows} (sampling_us >= "
                f"{min_sampling_windows * task.window_us})")
        self.task = task
        self.geometry = geometry
        self.uses_features = task.approach in NEEDS_FEATURES
        self.features = _default_features(task, geometry, feature_detector, feature_threads,
                                          self.uses_features)
        controller = controller if controller is not None else _default_controller(task)
        safety = safety if safety is not None else _default_safety(task)
        self.sink: GripperSink = sink if sink is not None else NullSink()
        self.log = log
        self.event_tap = event_tap
        self.closed = False
        self.finished = False

        self.latency = LatencyRecorder(task.deadline)
        self._faults = FaultLog(log)
        self.faults: list[Fault] = self._faults.faults
        # Windows, noise sampling, slip detection and episodes: one kernel call per chunk.
        self.counter = FusedWindowDetector(task.approach, task.window_us, task.start_us)
        self.gate = EventGate(geometry, self.features if self.uses_features else None,
                              self.counter, self._faults, on_backwards=on_backwards)
        self.calibration = NoiseCalibration(task, self.counter, self._faults, log,
                                            min_sampling_windows)
        self.stages = StageClock(task, self.counter, self.gate, self.calibration, self._faults)
        self.channel = CommandChannel(task, self.sink, self.latency, self._faults,
                                      retries=retries, clock=clock)
        self.response = ForceResponse(task, controller, safety, self.channel, self._faults)
        self.processor = WindowProcessor(task, self.counter, self.stages, self.calibration,
                                         self.response, self.channel, self.latency, self.gate,
                                         log, clock)
        self.episodes: list[Episode] = self.processor.episodes
        self.commands: list[GripCommand] = self.processor.commands
        # (the two calls of every chunk, looked up once)
        self._admit, self._process = self.gate.admit, self.processor.process

    def warmup(self) -> float:
        """Load (or compile) every numba kernel the loop calls, on throwaway copies, so the
        first real windows do not pay for it. Returns the seconds it took."""
        return warm_up_loop(self.task, self.geometry, self.features, self.controller,
                            self.latency)

    # -- the parts' state, under the names it always had ---------------------------------------
    @property
    def clock(self) -> Callable[[int], int] | None:
        return self.processor.clock

    @clock.setter
    def clock(self, clock: Callable[[int], int] | None) -> None:
        # (a replay source's clock exists once it has started: the runner sets it then)
        self.processor.clock = self.channel.clock = clock

    controller = property(lambda self: self.response.controller)
    safety = property(lambda self: self.response.safety)
    machine = property(lambda self: self.stages.machine)
    retries = property(lambda self: self.channel.retries)
    on_backwards = property(lambda self: self.gate.on_backwards)
    min_sampling_windows = property(lambda self: self.calibration.min_windows)
    force_pct = property(lambda self: self.channel.force_pct,
                         doc="The force the gripper accepted last (``None`` before any).")
    thresholds = property(lambda self: self.calibration.thresholds)
    sampling_warnings = property(lambda self: self.calibration.sampling_warnings,
                                 doc="Warnings of the last sampling stage's quietness check.")
    n_windows = property(lambda self: self.processor.n_windows)
    n_events = property(lambda self: self.gate.n_events)
    dropped_backwards = property(lambda self: self.gate.dropped_backwards)
    dropped_invalid = property(lambda self: self.gate.dropped_invalid)
    dropped_before_start = property(lambda self: self.gate.dropped_before_start)
    _t_max = property(lambda self: self.gate.t_max)  # newest accepted event (tests read it)

    @property
    def stage(self) -> Stage:
        return self.stages.machine.stage

    @property
    def sampler(self) -> NoiseSampler:
        """The noise samples of the current (or last) sampling stage."""
        return self.counter.sampler()

    @property
    def open_episode(self) -> Episode | None:
        """The slip episode running now (its incipient counts are known), if any."""
        return self.counter.open_episode

    @property
    def n_slip_windows(self) -> int:
        return self.counter.n_slip_windows

    # -- control from outside ------------------------------------------------------------------
    def trigger(self, stage: Stage | str, t_us: int | None = None) -> int | None:
        """Ask for ``stage`` (``SAMPLING``, ``GRASPING``, ``MONITORING`` or ``DONE``).

        Takes effect at the first window starting at or after ``t_us`` (default: after the
        newest event); returns that time (``None``: at the first window). Raises
        :class:`~evslip.errors.ConfigError` when the transition is not allowed, e.g. monitoring
        before the noise was sampled.
        """
        return self.stages.trigger(stage, t_us)

    def recalibrate(self, duration_us: int | None = None, *, t_us: int | None = None
                    ) -> int | None:
        """Sample the noise again from the next window on (``duration_us``: default the task's
        ``sampling_us``, ``None`` = until :meth:`trigger`), then return to the current stage."""
        return self.stages.recalibrate(duration_us, t_us=t_us)

    # -- feeding -------------------------------------------------------------------------------
    def feed(self, events: np.ndarray, *, until_us: int | None = None,
             wrench: np.ndarray | None = None) -> StepResult:
        """Process a chunk of events (and optionally declare the stream complete before
        ``until_us``); returns the windows it completed with their decisions and commands."""
        if self.closed or self.finished:
            raise SourceError("this pipeline has finished; make a new one for a new task")
        start_ns = time.perf_counter_ns()
        if wrench is not None and self.log is not None and len(wrench):
            self.log.append("wrench", wrench)
        horizon = _NONE if until_us is None else int(until_us)
        events, labels = self._admit(events, None if until_us is None else horizon)
        if events.size:
            t, p = events["t"], events["p"]
            has = labels is not None
            lab = labels if has else _NO_I8
        else:
            t, p, lab, has = _NO_T, _NO_I8, _NO_I8, False
        result = self._process(t, lab, p, has, horizon, start_ns)
        # The observer after the decisions: their commands are sent, their latency taken,
        # so it never delays one (the chunk's arrays are still as they were)
        tap = self.event_tap
        if tap is not None and events.size:
            try:  # (inline, not a method: a frame less per chunk)
                tap(events, labels)
            except Exception as exc:
                self._tap_failed(events, exc)
        return result

    def _tap_failed(self, events: np.ndarray, exc: Exception) -> None:
        """An observer's failure never stops the control loop: reported once, then it is off."""
        self.event_tap = None
        self._faults.report(int(events["t"][0]), "observer",
                            f"the event tap failed and was switched off: {exc!r}")

    def advance_to(self, t_us: int) -> StepResult:
        """No event before ``t_us`` will come (a quiet or stalled sensor): close windows."""
        return self.feed(_NO_EVENTS, until_us=int(t_us))

    def finish(self) -> StepResult:
        """End of the stream (it ended just after its newest event): close the windows that
        are complete, end the task. As in ``evslip detect``, a last window cut short by the end
        of the stream is not judged (it would look like the slip stopping); an episode still
        running is reported with ``complete=False``."""
        if self.finished:
            return self.processor.empty_result()
        start_ns = time.perf_counter_ns()
        t_max = self.gate.t_max
        horizon = _NONE if t_max is None else t_max + 1
        result = self.processor.process(_NO_T, _NO_I8, _NO_I8, False, horizon, start_ns,
                                        final=True)
        self.finished = True
        return result

    # -- end -----------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Counts, the final force and the latency report of the run so far."""
        lat: LatencySummary = self.latency.summary()
        thresholds: Thresholds | None = self.thresholds
        return {
            "stage": self.stage.name,
            "events": self.n_events,
            "windows": self.n_windows,
            "slip_windows": self.n_slip_windows,
            "episodes": len(self.episodes) + (self.counter.open_episode is not None),
            "commands": sum(c.sent for c in self.commands),
            "failed_commands": sum(not c.sent for c in self.commands),
            "force_pct": self.force_pct,
            "thresholds": None if thresholds is None else thresholds.to_json(),
            "dropped_backwards": self.dropped_backwards,
            "dropped_invalid": self.dropped_invalid,
            "faults": len(self.faults),
            "sampling_warnings": list(self.sampling_warnings),
            "latency": lat.to_dict(),
        }

    def close(self, status: str = "complete") -> dict[str, Any]:
        """Write the summary and close the run log and the sink (idempotent); returns the
        summary."""
        summary = self.summary()
        if not self.closed:
            self.closed = True
            getattr(self.features, "close", lambda: None)()  # its worker thread, if any
            if self.log is not None:
                self.log.close(status=status, summary=summary)
            try:
                self.sink.close()
            except Exception as exc:
                self.faults.append(Fault(None, "gripper", f"closing the gripper sink: {exc}"))
        return summary
