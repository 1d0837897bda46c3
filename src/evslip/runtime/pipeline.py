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
    the safety unit enforces it, and :meth:`_guard` checks every command once more before it
    leaves (a violation is clipped and reported as a ``safety`` fault).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.detection import _kernels as DK
from evslip.detection.calibration import (
    MIN_SAMPLING_WINDOWS,
    NoiseSampler,
    Thresholds,
    sampling_warnings,
)
from evslip.detection.detectors import NEEDS_FEATURES, check_labels_fit
from evslip.detection.episodes import Episode
from evslip.detection.fused import COUNT, JUDGE, SAMPLE, FusedWindowDetector
from evslip.detection.windows import WindowCounts
from evslip.errors import ConfigError, DetectionError, EventFormatError, GripperError, SourceError
from evslip.runtime import _kernels as K
from evslip.runtime.latency import LatencyRecorder, LatencySummary
from evslip.runtime.runlog import (
    COMMAND_FAILED,
    COMMAND_RETRIED,
    COMMAND_SENT,
    WINDOW_DTYPE,
    RunLogWriter,
    episode_rows,
)
from evslip.runtime.sinks import GripperSink, NullSink
from evslip.runtime.stages import Stage, StageChange, StageMachine, TaskScript

BACKWARDS_POLICIES = ("drop", "error")
_INF = np.iinfo(np.int64).max
_MIN = np.iinfo(np.int64).min
_NONE = DK.F_NONE
_NO_T = np.zeros(0, dtype=np.int64)
_NO_I8 = np.zeros(0, dtype=np.int8)
_NAN = float("nan")
_SAMPLING, _MONITORING, _DONE = Stage.SAMPLING, Stage.MONITORING, Stage.DONE


@dataclass(frozen=True)
class GripCommand:
    """One grip command (times in event time, us)."""

    t_us: int
    window_start_us: int
    force_pct: float
    proposed_pct: float
    status: int  # runlog.COMMAND_SENT / COMMAND_FAILED / COMMAND_RETRIED
    attempts: int
    latency_us: float
    reason: str = "slip"

    @property
    def sent(self) -> bool:
        return self.status != COMMAND_FAILED


class StepResult:
    """What one :meth:`Pipeline.feed` / :meth:`Pipeline.advance_to` call completed.

    The per-window columns are views of the pipeline's window block, built when first read (a
    live loop that only looks at the commands pays nothing for them): ``counts``
    (:class:`WindowCounts`), ``stage`` (uint8 Stage codes), ``slip``, ``onset`` (bool: first
    window of an episode), ``s_edge``, ``s_corner`` (slip measures), ``force_pct`` (force in
    force after each window), ``processing_us``, ``latency_us``. The lists hold the commands,
    stage changes, ended episodes and new thresholds of the call.
    """

    __slots__ = ("_out", "_floats", "_a", "_b", "window_us", "commands", "stage_changes",
                 "episodes", "thresholds", "_counts")

    def __init__(self, out: np.ndarray, floats: np.ndarray, a: int, b: int, window_us: int,
                 commands: list[GripCommand], stage_changes: list[StageChange],
                 episodes: list[Episode], thresholds: list[Thresholds]) -> None:
        self._out, self._floats, self._a, self._b = out, floats, a, b
        self.window_us = window_us
        self.commands = commands
        self.stage_changes = stage_changes
        self.episodes = episodes
        self.thresholds = thresholds
        self._counts: WindowCounts | None = None

    def __len__(self) -> int:
        return self._b - self._a

    def _row(self, row: int) -> np.ndarray:
        return self._out[row, self._a:self._b]

    @property
    def counts(self) -> WindowCounts:
        if self._counts is None:
            r = self._row
            self._counts = WindowCounts(r(DK.O_START), r(DK.O_RAW), r(DK.O_EDGE), r(DK.O_CORNER),
                                        r(DK.O_ON), r(DK.O_OFF), self.window_us)
        return self._counts

    @property
    def stage(self) -> np.ndarray:
        return self._row(DK.O_TAG).astype(np.uint8)

    @property
    def slip(self) -> np.ndarray:
        return self._row(DK.O_SLIP).astype(bool)

    @property
    def onset(self) -> np.ndarray:
        return self._row(DK.O_ONSET).astype(bool)

    @property
    def s_raw(self) -> np.ndarray:
        return self._row(DK.O_S_RAW)

    @property
    def s_edge(self) -> np.ndarray:
        return self._row(DK.O_S_EDGE)

    @property
    def s_corner(self) -> np.ndarray:
        return self._row(DK.O_S_CORNER)

    @property
    def force_pct(self) -> np.ndarray:
        return self._floats[0, self._a:self._b]

    @property
    def processing_us(self) -> np.ndarray:
        return self._floats[1, self._a:self._b]

    @property
    def latency_us(self) -> np.ndarray:
        return self._floats[2, self._a:self._b]

    def rows(self) -> np.ndarray:
        """The windows as rows of the run log's ``windows`` table."""
        rows = np.empty(len(self), dtype=WINDOW_DTYPE)
        r = self._row
        rows["start_us"] = r(DK.O_START)
        rows["end_us"] = r(DK.O_START) + self.window_us
        for name, row in (("raw", DK.O_RAW), ("edge", DK.O_EDGE), ("corner", DK.O_CORNER),
                          ("on", DK.O_ON), ("off", DK.O_OFF), ("stage", DK.O_TAG),
                          ("slip", DK.O_SLIP), ("onset", DK.O_ONSET), ("s_raw", DK.O_S_RAW),
                          ("s_edge", DK.O_S_EDGE), ("s_corner", DK.O_S_CORNER)):
            rows[name] = r(row)
        rows["force_pct"] = self.force_pct
        rows["processing_us"] = self.processing_us
        rows["latency_us"] = self.latency_us
        return rows


@dataclass(frozen=True)
class Fault:
    t_us: int | None
    kind: str
    message: str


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
    feature_threads:
        Threads of the default feature detector: 2 runs e-Harris on the caller and a worker
        thread, same labels, ~1.6x less time per window, a second core kept busy while the
        stream flows (:mod:`evslip.features.threads`). Only for ``harris``.
    event_tap:
        ``event_tap(events, labels)`` is called with every chunk's accepted events and their
        labels (``None`` for an approach without features) before its windows are processed,
        on the caller's thread: for observers such as a live view. Both arrays are only valid
        during the call (copy what you keep); keep it short, it runs inside the loop.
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
        self.task = task
        self.geometry = geometry
        self.sink: GripperSink = sink if sink is not None else NullSink()
        self.controller = controller if controller is not None else _default_controller(task)
        self.safety = safety if safety is not None else _default_safety(task)
        self.uses_features = task.approach in NEEDS_FEATURES
        if feature_threads != 1:
            if not self.uses_features:
                raise ConfigError(f"feature_threads={feature_threads!r}: the {task.approach!r} "
                                  "approach uses no feature detector")
            if feature_detector is not None:
                raise ConfigError("feature_threads is for the default feature detector; build "
                                  "the one you give with threads=...")
        if feature_detector is None and self.uses_features:
            from evslip.features import make_detector

            feature_detector = make_detector(task.detector, preset=task.preset, geometry=geometry,
                                             threads=feature_threads)
        if self.uses_features:
            check_labels_fit(task.approach, feature_detector)
        self.features = feature_detector
        # FeatureDetector.label: process() without its argument checks and allocations
        self._label = (feature_detector.label if hasattr(feature_detector, "label")
                       and hasattr(feature_detector, "t_last") else None)
        self.log = log
        self.clock = clock
        self.retries = retries
        self.on_backwards = on_backwards
        self.min_sampling_windows = int(min_sampling_windows)
        if (task.sampling_us is not None
                and task.sampling_us // task.window_us < self.min_sampling_windows):
            # refused now rather than when the sampling ends, mid-run
            raise ConfigError(
                f"sampling_us={task.sampling_us} holds {task.sampling_us // task.window_us} "
                f"window(s) of {task.window_us} us; calibrating needs at least "
                f"{self.min_sampling_windows} (sampling_us >= "
                f"{self.min_sampling_windows * task.window_us})")

        self.machine = StageMachine(task)
        # Windows, noise sampling, slip detection and episodes: one kernel call per chunk.
        self.counter = FusedWindowDetector(task.approach, task.window_us, task.start_us)
        self._out = self.counter.out
        self._floats = np.empty((3, self._out.shape[1]))  # force, processing, latency
        self._armed = False  # thresholds are known: MONITORING windows are judged
        self.thresholds: Thresholds | None = None
        self.latency = LatencyRecorder(task.deadline)

        self.force_pct: float | None = None  # force the gripper accepted last
        # failed command to retry: (force, proposed, window start, attempts, next retry time)
        self._pending: tuple[float, float, int, int, int] | None = None
        self._t_max: int | None = None
        self._carry_ns = 0
        self._triggers: list[tuple[str, Stage | None, int | None, int | None]] = []
        self._bound = -_INF  # next transition time: windows before it need no stage check

        self.episodes: list[Episode] = []
        self.commands: list[GripCommand] = []
        self.faults: list[Fault] = []
        #: Warnings of the last sampling stage's quietness check (see the module docstring).
        self.sampling_warnings: list[str] = []
        self._sampling_blocks: list[np.ndarray] = []
        self._sampling_kept = 0
        self.n_windows = 0
        self.n_events = 0
        self.dropped_backwards = 0
        self.dropped_invalid = 0
        self.dropped_before_start = 0
        self._horizon: int | None = None  # advance_to time: events before it come too late
        self.closed = False
        self.finished = False
        if event_tap is not None and not callable(event_tap):
            raise ConfigError(f"event_tap must be callable, got {type(event_tap).__name__}")
        self.event_tap = event_tap

    def warmup(self) -> float:
        """Load (or compile) every numba kernel the loop calls, on throwaway copies, so the
        first real windows do not pay for it. Returns the seconds it took."""
        start = time.perf_counter()
        rng = np.random.default_rng(0)
        n = 64
        ev = np.zeros(n, dtype=EVENT_DTYPE)
        ev["t"] = np.sort(rng.integers(0, 4 * self.task.window_us, n))
        ev["x"] = rng.integers(0, self.geometry.width, n)
        ev["y"] = rng.integers(0, self.geometry.height, n)
        ev["p"] = rng.integers(0, 2, n)
        read_only = ev.copy()
        read_only.flags.writeable = False  # (e.g. np.frombuffer chunks: compiled apart)
        for chunk in (ev, ev[::2], read_only):
            K.check_chunk(chunk, _MIN, self.geometry.width, self.geometry.height)
        K.accept_mask(ev["t"], ev["x"], ev["y"], ev["p"], _MIN, self.geometry.width,
                      self.geometry.height, np.empty(n, dtype=np.bool_))
        labels = None
        if self.features is not None:
            spare_of = getattr(self.features, "spare", None)
            spare = (spare_of() if spare_of is not None
                     else type(self.features)(self.features.config, self.geometry))
            getattr(spare, "start", lambda: None)()  # (a worker thread, if it has one)
            labels = spare.process(ev)[0]
            spare.process(ev[-1:])  # a small chunk too (may take another path)
            getattr(spare, "close", lambda: None)()
            getattr(self.features, "start", lambda: None)()  # a worker thread, if it has one
        from evslip.detection.fused import warm_up

        warm_up()
        spare = FusedWindowDetector(self.task.approach, self.task.window_us, 0)
        spare.set_thresholds(Thresholds(1, 1, 1))
        spare.push(ev["t"], labels, ev["p"], bound_us=self.task.window_us, action=SAMPLE)
        spare.close(horizon_us=8 * self.task.window_us, action=JUDGE)
        self.latency.record_window(0.0, _NAN)
        self.latency.clear()
        try:
            self.controller.decide(1.0, 1.0)
        except Exception:  # a faulty controller is reported when it is really used
            pass
        return time.perf_counter() - start

    # -- control from outside ------------------------------------------------------------------
    @property
    def stage(self) -> Stage:
        return self.machine.stage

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

    def _next_boundary(self, t_us: int | None) -> int | None:
        """First window start at or after ``t_us`` (default: after the newest event). A
        ``t_us`` the stream has passed already is refused (it would backdate the change)."""
        origin = self.counter.origin_us
        known = [v for v in (None if self._t_max is None else self._t_max + 1,
                             self._horizon, self.counter.next_start_us) if v is not None]
        if t_us is None:
            if not known:
                return None
            t_us = max(known)
        elif known and int(t_us) < max(known):
            raise ConfigError(f"t_us={int(t_us)} is in the past: the stream is at "
                              f"{max(known)} us; give a later time, or none for the next window")
        if origin is None:
            return int(t_us)
        w = self.task.window_us
        return origin + -(-(int(t_us) - origin) // w) * w

    def trigger(self, stage: Stage | str, t_us: int | None = None) -> int | None:
        """Ask for ``stage`` (``SAMPLING``, ``GRASPING``, ``MONITORING`` or ``DONE``).

        Takes effect at the first window starting at or after ``t_us`` (default: after the
        newest event); returns that time (``None``: at the first window). Raises
        :class:`~evslip.errors.ConfigError` when the transition is not allowed, e.g. monitoring
        before the noise was sampled.
        """
        try:
            target = Stage[stage.upper()] if isinstance(stage, str) else Stage(stage)
        except (KeyError, ValueError):
            raise ConfigError(f"unknown stage {stage!r}; known: "
                              f"{[s.name for s in Stage]}") from None
        current = self._projected_stage()
        if target == Stage.SAMPLING and current != Stage.IDLE:
            return self.recalibrate(t_us=t_us)
        if target == current:
            return None
        if target == Stage.IDLE or (target < current and target != Stage.DONE):
            raise ConfigError(f"cannot go back from {current.name} to {target.name}")
        if current == Stage.DONE:
            raise ConfigError("the task is DONE")
        if target in (Stage.GRASPING, Stage.MONITORING) and self.thresholds is None:
            sampled = self.sampler.n_windows if current == Stage.SAMPLING else 0
            if sampled < self.min_sampling_windows:
                raise ConfigError(
                    f"cannot start {target.name}: the noise has not been sampled yet "
                    f"({sampled} of at least {self.min_sampling_windows} windows)")
        t_eff = self._next_boundary(t_us)
        self._triggers.append(("trigger", target, t_eff, None))
        self._bound = -_INF
        return t_eff

    def recalibrate(self, duration_us: int | None = None, *, t_us: int | None = None
                    ) -> int | None:
        """Sample the noise again from the next window on (``duration_us``: default the task's
        ``sampling_us``, ``None`` = until :meth:`trigger`), then return to the current stage."""
        if self._projected_stage() == Stage.DONE:
            raise ConfigError("the task is DONE; it cannot be re-calibrated")
        t_eff = self._next_boundary(t_us)
        self._triggers.append(("recalibrate", None, t_eff, duration_us))
        self._bound = -_INF
        return t_eff

    def _projected_stage(self) -> Stage:
        stage = self.machine.stage
        for kind, target, _, _ in self._triggers:
            stage = Stage.SAMPLING if kind == "recalibrate" else target
        return stage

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
        lab = None
        if self._label is not None and events.size:
            lab = self._label_accepted(events)  # (the labels: valid until the next chunk)
        if lab is None:
            events = self._accept(events)
        if events.size:
            t, p = events["t"], events["p"]
            if self.uses_features:
                if lab is not None:
                    has = True
                elif self._label is not None:
                    lab, has = self._label(events), True
                else:
                    lab, has = self.features.process(events)[0], True
                    if lab.dtype != np.int8:
                        lab = lab.astype(np.int8)
            else:
                lab, has = _NO_I8, False
            self.n_events += events.size
            if self.event_tap is not None:
                self._tap(events, lab if has else None)
        else:
            t, p, lab, has = _NO_T, _NO_I8, _NO_I8, False
        horizon = _NONE
        if until_us is not None:
            horizon = until_us = int(until_us)
            if self._horizon is None or until_us > self._horizon:
                self._horizon = until_us
        return self._process(t, lab, p, has, horizon, start_ns)

    def _tap(self, events: np.ndarray, labels: np.ndarray | None) -> None:
        """An observer's failure never stops the control loop: reported once, then it is off."""
        try:
            self.event_tap(events, labels)
        except Exception as exc:
            self.event_tap = None
            self._fault(int(events["t"][0]), "observer",
                        f"the event tap failed and was switched off: {exc!r}")

    def advance_to(self, t_us: int) -> StepResult:
        """No event before ``t_us`` will come (a quiet or stalled sensor): close windows."""
        return self.feed(np.zeros(0, dtype=EVENT_DTYPE), until_us=int(t_us))

    def finish(self) -> StepResult:
        """End of the stream (it ended just after its newest event): close the windows that
        are complete, end the task. As in ``evslip detect``, a last window cut short by the end
        of the stream is not judged (it would look like the slip stopping); an episode still
        running is reported with ``complete=False``."""
        if self.finished:
            return self._empty_result()
        start_ns = time.perf_counter_ns()
        horizon = _NONE if self._t_max is None else self._t_max + 1
        result = self._process(_NO_T, _NO_I8, _NO_I8, False, horizon, start_ns, final=True)
        self.finished = True
        return result

    def _floor(self) -> tuple[int, bool]:
        """Events older than this are refused: the newest accepted one, the horizon or the
        window origin; and whether it is the origin (the events before it are counted apart)."""
        floor = _MIN if self._t_max is None else self._t_max
        if self._horizon is not None and self._horizon > floor:
            floor = self._horizon
        origin = int(self.counter.state[DK.F_ORIGIN])
        if origin != _NONE and origin > floor:
            return origin, True
        return floor, False

    def _label_accepted(self, events: np.ndarray) -> np.ndarray | None:
        """The common case in one check: every event of the chunk is acceptable, and the
        detector labels it (``FeatureDetector.label`` with the pipeline's floor). ``None`` if
        any event is not (nothing changed: ``_accept`` then sorts the chunk out)."""
        if not isinstance(events, np.ndarray) or (events.dtype is not EVENT_DTYPE
                                                  and events.dtype != EVENT_DTYPE):
            return None  # (_accept names the problem)
        try:
            lab = self._label(events, self._floor()[0])
        except EventFormatError:
            return None
        self._t_max = self.features.t_last
        return lab

    def _accept(self, events: np.ndarray) -> np.ndarray:
        """The events of a chunk the pipeline can take (see the policies in the module doc)."""
        if not isinstance(events, np.ndarray) or (events.dtype is not EVENT_DTYPE
                                                  and events.dtype != EVENT_DTYPE):
            raise SourceError(f"a source gave {type(events).__name__} "
                              f"{getattr(events, 'dtype', '')}, not events of {EVENT_DTYPE}")
        if events.size == 0:
            return events
        floor, from_origin = self._floor()
        before = int(np.count_nonzero(events["t"] < floor)) if from_origin else 0
        w, h = self.geometry.width, self.geometry.height
        bad, _, newest = K.check_chunk(events, floor, w, h)
        if bad < 0:
            self._t_max = newest
            return events
        t, x, y, p = events["t"], events["x"], events["y"], events["p"]
        keep = np.empty(events.size, dtype=np.bool_)
        last = K.accept_mask(t, x, y, p, floor, w, h, keep)
        inside = (x < w) & (y < h) & ((p == 0) | (p == 1))
        n_invalid = int(np.count_nonzero(~inside))
        n_back = max(0, int(np.count_nonzero(~keep)) - n_invalid - before)
        if n_back and self.on_backwards == "error":
            raise SourceError(f"timestamps go backwards: event {bad} of the chunk has "
                              f"t={int(t[bad])} us, older than an event or a time already "
                              "processed")
        self.dropped_before_start += before
        if n_back > 0:
            self.dropped_backwards += n_back
            self._fault(int(t[bad]), "backwards",
                        f"dropped {n_back} event(s) older than the newest accepted one or than "
                        f"a time already closed (first at t={int(t[bad])} us, newest {floor} us "
                        "before the chunk)")
        if n_invalid:
            self.dropped_invalid += n_invalid
            self._fault(int(t[bad]), "invalid",
                        f"dropped {n_invalid} event(s) outside the {self.geometry} sensor or with "
                        "a polarity other than 0/1")
        events = events[keep]
        if events.size:
            self._t_max = int(last)
        return events

    # -- the per-window work -------------------------------------------------------------------
    def _apply_due(self, window_start: int, changes: list[StageChange],
                   thresholds: list[Thresholds], commands: list[GripCommand],
                   episodes: list[Episode]) -> None:
        """Apply, in time order, the triggers and timed transitions due at or before
        ``window_start`` (a timed transition first when both fall on the same time)."""
        while True:
            due = self.machine.next_due_us()
            if (self.machine.stage == Stage.IDLE and self.task.sampling_us is not None
                    and self.task.start_us is None):
                due = window_start  # a timed task starts with its first window
            trig = None
            if self._triggers:
                trig = self._triggers[0][2]
                trig = window_start if trig is None else trig
            if due is not None and due <= window_start and (trig is None or due <= trig):
                self._entered(self.machine.advance_to(due), changes, thresholds, commands,
                              episodes)
            elif trig is not None and trig <= window_start:
                kind, target, _, duration = self._triggers.pop(0)
                try:
                    if kind == "recalibrate":
                        new = self.machine.recalibrate(trig, duration_us=duration)
                    else:
                        new = self.machine.trigger(target, trig)
                except ConfigError as exc:
                    self._fault(trig, "trigger", str(exc))
                    continue
                self._entered(new, changes, thresholds, commands, episodes)
            else:
                break
        self._bound = self._next_bound()

    def _next_bound(self) -> int:
        """Start time of the next transition (windows before it keep the current stage)."""
        due = self.machine.next_due_us()
        bound = _INF if due is None else due
        if self._triggers:
            t_eff = self._triggers[0][2]
            bound = min(bound, -_INF if t_eff is None else t_eff)
        return bound

    def _entered(self, changes: list[StageChange], out_changes: list[StageChange],
                 out_thresholds: list[Thresholds], commands: list[GripCommand],
                 episodes: list[Episode]) -> None:
        for change in changes:
            out_changes.append(change)
            if self.log is not None:
                self.log.append("stages", (change.t_us, int(change.stage), int(change.previous),
                                           change.reason.encode()[:16]))
            if change.previous == Stage.SAMPLING and change.stage != Stage.SAMPLING:
                self._calibrate(change.t_us, out_thresholds)
            if change.stage == Stage.SAMPLING:
                self.counter.reset_sampler()
                episodes.extend(self._end_episodes(change.t_us))
            if change.stage == Stage.GRASPING:
                self._grasp(change.t_us, commands)
            if change.stage == Stage.MONITORING:
                self.counter.reset()
            if change.stage == Stage.DONE:
                episodes.extend(self._end_episodes(change.t_us))

    def _end_episodes(self, t_us: int) -> list[Episode]:
        ended = self.counter.flush_episode()
        self.counter.reset()
        return ended

    def _calibrate(self, t_us: int, out: list[Thresholds]) -> None:
        try:
            th = self.counter.sampled_thresholds(sbias=self.task.sbias,
                                                 min_windows=self.min_sampling_windows)
        except DetectionError as exc:
            if self.thresholds is None:
                raise
            self._fault(t_us, "calibration", f"{exc}; keeping the previous thresholds")
            self._sampling_blocks, self._sampling_kept = [], 0
            return
        self.thresholds = th
        self.counter.set_thresholds(th)
        self.counter.reset()
        self._armed = True
        out.append(th)
        if self.log is not None:
            self.log.append("thresholds", (t_us, th.raw, th.edge, th.corner, th.sbias, th.floor,
                                           self.counter.n_sampled))

    def _process(self, t: np.ndarray, lab: np.ndarray, p: np.ndarray, has: bool, horizon: int,
                 start_ns: int, *, final: bool = False) -> StepResult:
        """Count the chunk, close the windows it completes and act on them, stage by stage.

        The fused kernel stops before the first window at or after the next transition
        (``_bound``); the transition is applied there and the kernel goes on (with no events).
        A transition due at the start of the first window still open is applied at the end of
        the call (its time is reached: every window before it is closed).
        """
        fd = self.counter
        state = fd.state
        w = self.task.window_us
        changes: list[StageChange] = []
        thresholds: list[Thresholds] = []
        commands: list[GripCommand] = []
        episodes: list[Episode] = []
        a0 = -1
        bound = self._bound
        while True:
            st = self.machine.stage
            action = (SAMPLE if st == _SAMPLING else
                      JUDGE if st == _MONITORING and self._armed else COUNT)
            a, b, stopped = fd._run(t, lab, p, has, horizon, bound, action, int(st))
            if a0 < 0:
                a0 = a
                if fd.out is not self._out:  # a new window block; the old one stays valid
                    self._out = fd.out
                    self._floats = np.empty((3, self._out.shape[1]))
            out, floats = self._out, self._floats
            if b > a:
                force = _NAN if self.force_pct is None else self.force_pct
                if b - a == 1:  # (a scalar store is ~8x cheaper than a 1-element slice fill)
                    floats[0, a] = force
                else:
                    floats[0, a:b] = force
                if action == JUDGE:
                    if state[DK.F_N_EP]:
                        episodes.extend(fd.ended())
                    if state[DK.F_N_ONSET]:
                        for k in np.flatnonzero(out[DK.O_ONSET, a:b]).tolist():
                            c = a + k
                            self._decide(int(out[DK.O_START, c]), int(out[DK.O_S_EDGE, c]),
                                         int(out[DK.O_S_CORNER, c]), commands)
                            if self.force_pct is not None:
                                floats[0, c:b] = self.force_pct
                if self._pending is not None and st != _DONE:
                    self._retry_pending(int(out[DK.O_START, b - 1]) + w, commands)
                    if self.force_pct is not None:
                        floats[0, b - 1] = self.force_pct
            if not stopped:
                # Every window before the first open one is closed: a transition due at its
                # start is applied now, not once that window is complete (a grasp command then
                # leaves at the end of the chunk that reached its time, not a window later).
                # (The horizon is checked too: a task's start_us can put the origin ahead of
                # the stream.)
                # (Nothing to read on the common path: no transition pending.)
                if self._bound < _INF:
                    origin, hz = state[DK.F_ORIGIN], state[DK.F_HORIZON]
                    ws = origin + state[DK.F_FIRST] * w
                    if origin != _NONE and hz != _NONE and hz >= ws and self._bound <= ws:
                        self._apply_due(int(ws), changes, thresholds, commands, episodes)
                break
            t, lab, p, has, horizon = _NO_T, _NO_I8, _NO_I8, False, _NONE
            ws = int(state[DK.F_ORIGIN] + state[DK.F_FIRST] * w)
            self._apply_due(ws, changes, thresholds, commands, episodes)
            # at least this window goes on in the stage now in force (as a transition that
            # could not take place leaves it)
            bound = self._bound if self._bound > ws else ws + 1
        b0 = fd.col
        n = b0 - a0
        if n and (changes or self.machine.stage is Stage.SAMPLING):
            self._keep_sampling(a0, b0)
        if thresholds:
            self._check_sampling(thresholds[-1])
        if final:
            end_t = (int(self._out[DK.O_START, b0 - 1]) + w if n else
                     max(self._t_max or 0, self._horizon or 0))
            self._entered(self.machine.finish(end_t), changes, thresholds, commands, episodes)
        if episodes:
            self.episodes.extend(episodes)
        if commands:
            self.commands.extend(commands)
        self.n_windows += n
        result = StepResult(self._out, self._floats, a0, b0, w, commands, changes, episodes,
                            thresholds)
        # Timing: all the work since the last closed window, shared by the windows closed now.
        done_ns = time.perf_counter_ns()
        elapsed = done_ns - start_ns + self._carry_ns
        if n == 0:
            self._carry_ns = elapsed
        else:
            self._carry_ns = 0
            self._account(a0, b0, elapsed / n / 1000.0, done_ns)
        if self.log is not None:
            if n:
                self.log.append("windows", result.rows())
            if episodes:
                self.log.append("episodes", episode_rows(episodes))
            for c in commands:
                self.log.append("commands", (c.t_us, c.window_start_us, c.force_pct,
                                             c.proposed_pct, c.status, c.attempts, c.latency_us))
        return result

    #: Sampling windows kept for the quietness check (2**20: about 9 min of 0.5 ms windows).
    MAX_SAMPLING_KEPT = 1 << 20

    def _keep_sampling(self, a: int, b: int) -> None:
        """Keep the counts of the sampling-stage windows among ``a:b`` of the block."""
        tags = self._out[DK.O_TAG, a:b]
        sel = tags == int(Stage.SAMPLING)
        if sel.any() and self._sampling_kept < self.MAX_SAMPLING_KEPT:
            block = self._out[DK.O_START:DK.O_CORNER + 1, a:b][:, sel].copy()
            self._sampling_blocks.append(block)
            self._sampling_kept += block.shape[1]

    def _check_sampling(self, th: Thresholds) -> None:
        """The sampling stage just ended with ``th``: was it quiet? (faults, warnings)"""
        blocks, self._sampling_blocks, self._sampling_kept = self._sampling_blocks, [], 0
        if not blocks:
            return
        rows = np.concatenate(blocks, axis=1)
        zeros = np.zeros(rows.shape[1], dtype=rows.dtype)
        counts = WindowCounts(rows[0], rows[1], rows[2], rows[3], zeros, zeros,
                              self.task.window_us)
        self.sampling_warnings = sampling_warnings(counts)
        t_end = int(rows[0, -1]) + self.task.window_us
        for message in self.sampling_warnings:
            self._fault(t_end, "sampling", message)

    def _account(self, a: int, b: int, proc_us: float, done_ns: int) -> None:
        """Processing time and latency of windows ``a:b`` of the block, to the recorder."""
        floats, w, clock = self._floats, self.task.window_us, self.clock
        if b - a == 1:
            floats[1, a] = proc_us
            lat = (_NAN if clock is None else
                   (done_ns - clock(int(self._out[DK.O_START, a]) + w)) / 1e3)
            floats[2, a] = lat
            self.latency.record_window(proc_us, lat)
            return
        floats[1, a:b] = proc_us
        if clock is None:
            floats[2, a:b] = _NAN
        else:
            floats[2, a:b] = [(done_ns - clock(s + w)) / 1e3
                              for s in self._out[DK.O_START, a:b].tolist()]
        self.latency.record(floats[1, a:b], floats[2, a:b])

    def _empty_result(self) -> StepResult:
        col = self.counter.col
        return StepResult(self._out, self._floats, col, col, self.task.window_us, [], [], [], [])

    # -- control -------------------------------------------------------------------------------
    def _decide(self, window_start: int, edge: int, corner: int,
                commands: list[GripCommand]) -> None:
        t_end = window_start + self.task.window_us
        try:
            proposed = self.controller.decide(edge, corner)
            if proposed is not None and not math.isfinite(float(proposed)):
                raise ValueError(f"the controller returned {proposed!r}")
        except Exception as exc:  # any controller failure: hold the force, report
            self._fault(t_end, "controller", f"{type(exc).__name__}: {exc}; force held at "
                        f"{self.force_pct} %")
            return
        if proposed is None:
            return
        self._command(float(proposed), t_end, window_start, commands, reason="slip")

    def _grasp(self, t_us: int, commands: list[GripCommand]) -> None:
        """Algorithm 2, grasp execution: close with the minimal force g_f^min; the safety unit
        then starts its task from it (later commands only above it)."""
        force = self._guard(self.task.min_force_pct, t_us)
        if force is not None:
            self._send(force, force, t_us, t_us, commands, "grasp")
        self.safety.reset(last_force_pct=self.task.min_force_pct)

    def _command(self, proposed: float, t_us: int, window_start: int,
                 commands: list[GripCommand], *, reason: str) -> None:
        try:
            command = self.safety.propose(proposed)
        except Exception as exc:
            self._fault(t_us, "safety", f"{type(exc).__name__}: {exc}; force held")
            return
        if command is None:
            return
        force = float(command.force_pct)
        force = self._guard(force, t_us)
        if force is None:
            return
        self._pending = None
        self._send(force, proposed, t_us, window_start, commands, reason)

    def _guard(self, force: float, t_us: int) -> float | None:
        """Last check before a command leaves: never above the cap, never below the last."""
        cap = self.task.max_force_pct
        if not math.isfinite(force):
            self._fault(t_us, "safety", f"non-finite force {force!r} refused")
            return None
        if force > cap:
            self._fault(t_us, "safety", f"force {force:.3f} % above the cap {cap} %: clipped")
            force = cap
        floor = self.force_pct
        if self._pending is not None:
            floor = max(floor or 0.0, self._pending[0])
        if floor is not None and force < floor:
            self._fault(t_us, "safety", f"force {force:.3f} % below the current {floor:.3f} %: "
                        "refused (the force never decreases)")
            return None
        if self.force_pct is not None and force == self.force_pct:
            return None
        return force

    def _send(self, force: float, proposed: float, t_us: int, window_start: int,
              commands: list[GripCommand], reason: str, *, attempts_before: int = 0) -> None:
        attempts = 0
        error: Exception | None = None
        while attempts <= self.retries:
            attempts += 1
            try:
                self.sink.send(force, t_us)
                error = None
                break
            except Exception as exc:  # GripperError or a sink bug: same policy
                error = exc
        sent_ns = time.perf_counter_ns()
        latency = (sent_ns - self.clock(t_us)) / 1e3 if self.clock is not None else float("nan")
        total = attempts_before + attempts
        if error is None:
            self.force_pct = force
            status = COMMAND_SENT if total == 1 else COMMAND_RETRIED
            self.latency.record_command(latency)
            self._pending = None
        else:
            status = COMMAND_FAILED
            # the next window at first; after 10 failed windows, every 100 windows (a gripper
            # that is down for long must not flood the log)
            w = self.task.window_us
            wait = w if total // (self.retries + 1) < 10 else 100 * w
            self._pending = (force, proposed, window_start, total, t_us + wait)
            kind = "gripper" if isinstance(error, GripperError) else "gripper-bug"
            self._fault(t_us, kind, f"command {force:.2f} % failed after {total} attempt(s): "
                        f"{error}; holding {self.force_pct} %")
        commands.append(GripCommand(t_us, window_start, force, proposed, status, total, latency,
                                    reason))

    def _retry_pending(self, t_us: int, commands: list[GripCommand]) -> None:
        """Re-send the failed command once its retry time is reached (``t_us``: the end of the
        newest window closed). Due times, not window counts modulo a period, so a retry is never
        skipped for good however many windows each call closes."""
        force, proposed, window_start, before, due = self._pending
        if t_us < due:
            return
        self._send(force, proposed, t_us, window_start, commands, "retry",
                   attempts_before=before)

    def _fault(self, t_us: int | None, kind: str, message: str) -> None:
        self.faults.append(Fault(t_us, kind, message))
        if self.log is not None:
            self.log.fault(t_us, kind, message)

    # -- end -----------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Counts, the final force and the latency report of the run so far."""
        lat: LatencySummary = self.latency.summary()
        return {
            "stage": self.stage.name,
            "events": self.n_events,
            "windows": self.n_windows,
            "slip_windows": self.n_slip_windows,
            "episodes": len(self.episodes) + (self.counter.open_episode is not None),
            "commands": sum(c.sent for c in self.commands),
            "failed_commands": sum(not c.sent for c in self.commands),
            "force_pct": self.force_pct,
            "thresholds": None if self.thresholds is None else self.thresholds.to_json(),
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
