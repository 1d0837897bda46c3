"""When the online loop changes stage: the task's timed transitions and the requests from
outside (:meth:`StageClock.trigger`, :meth:`StageClock.recalibrate`), each applied at a window
boundary.

A request takes effect at the first window starting at or after its time (default: after the
newest event seen), so a window always belongs to one stage, the one in force at its start.
:attr:`StageClock.bound` is the start of the next transition: the fused window kernel runs
freely up to it, and only there does the loop stop to apply it (:meth:`apply_due`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from evslip.detection.fused import FusedWindowDetector
from evslip.errors import ConfigError
from evslip.runtime.faults import FaultLog
from evslip.runtime.stages import Stage, StageChange, StageMachine, TaskScript

_INF = np.iinfo(np.int64).max


class StageClock:
    """The stage machine of a task and the queue of requested transitions.

    ``gate`` (the :class:`~evslip.runtime.event_gate.EventGate`) and ``windows`` (the fused
    window detector) tell where the stream is; ``calibration`` (the
    :class:`~evslip.runtime.noise_calibration.NoiseCalibration`) whether grasping and
    monitoring may start.
    """

    def __init__(self, task: TaskScript, windows: FusedWindowDetector, gate: Any,
                 calibration: Any, faults: FaultLog) -> None:
        self.task = task
        self.machine = StageMachine(task)
        self._windows = windows
        self._gate = gate
        self._calibration = calibration
        self._faults = faults
        # requested transitions, in order: (kind, target stage, effective time, duration)
        self._requests: list[tuple[str, Stage | None, int | None, int | None]] = []
        #: Next transition time: windows before it need no stage check.
        self.bound = -_INF

    @property
    def stage(self) -> Stage:
        return self.machine.stage

    def next_boundary(self, t_us: int | None) -> int | None:
        """First window start at or after ``t_us`` (default: after the newest event). A
        ``t_us`` the stream has passed already is refused (it would backdate the change)."""
        origin = self._windows.origin_us
        t_max, horizon = self._gate.t_max, self._gate.horizon
        known = [v for v in (None if t_max is None else t_max + 1, horizon,
                             self._windows.next_start_us) if v is not None]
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

    def projected_stage(self) -> Stage:
        """The stage once every request queued is applied."""
        stage = self.machine.stage
        for kind, target, _, _ in self._requests:
            stage = Stage.SAMPLING if kind == "recalibrate" else target
        return stage

    def trigger(self, stage: Stage | str, t_us: int | None = None) -> int | None:
        """See :meth:`evslip.runtime.pipeline.Pipeline.trigger`."""
        try:
            target = Stage[stage.upper()] if isinstance(stage, str) else Stage(stage)
        except (KeyError, ValueError):
            raise ConfigError(f"unknown stage {stage!r}; known: "
                              f"{[s.name for s in Stage]}") from None
        current = self.projected_stage()
        if target == Stage.SAMPLING and current != Stage.IDLE:
            return self.recalibrate(t_us=t_us)
        if target == current:
            return None
        if target == Stage.IDLE or (target < current and target != Stage.DONE):
            raise ConfigError(f"cannot go back from {current.name} to {target.name}")
        if current == Stage.DONE:
            raise ConfigError("the task is DONE")
        calibration = self._calibration
        if target in (Stage.GRASPING, Stage.MONITORING) and calibration.thresholds is None:
            # the sampling still running (a GRASPING asked for and not yet applied ends it:
            # its windows count), else none
            sampled = (self._windows.sampler().n_windows
                       if self.machine.stage == Stage.SAMPLING else 0)
            if sampled < calibration.min_windows:
                raise ConfigError(
                    f"cannot start {target.name}: the noise has not been sampled yet "
                    f"({sampled} of at least {calibration.min_windows} windows)")
        t_eff = self.next_boundary(t_us)
        self._requests.append(("trigger", target, t_eff, None))
        self.bound = -_INF
        return t_eff

    def recalibrate(self, duration_us: int | None = None, *, t_us: int | None = None
                    ) -> int | None:
        """See :meth:`evslip.runtime.pipeline.Pipeline.recalibrate`."""
        if self.projected_stage() == Stage.DONE:
            raise ConfigError("the task is DONE; it cannot be re-calibrated")
        t_eff = self.next_boundary(t_us)
        self._requests.append(("recalibrate", None, t_eff, duration_us))
        self.bound = -_INF
        return t_eff

    def apply_due(self, window_start: int, entered: Callable[[list[StageChange]], None]
                  ) -> None:
        """Apply, in time order, the requests and timed transitions due at or before
        ``window_start`` (a timed transition first when both fall on the same time); each
        batch of stage changes goes to ``entered``. A request the machine refuses is a
        ``trigger`` fault."""
        machine = self.machine
        while True:
            due = machine.next_due_us()
            if (machine.stage == Stage.IDLE and self.task.sampling_us is not None
                    and self.task.start_us is None):
                due = window_start  # a timed task starts with its first window
            trig = None
            if self._requests:
                trig = self._requests[0][2]
                trig = window_start if trig is None else trig
            if due is not None and due <= window_start and (trig is None or due <= trig):
                entered(machine.advance_to(due))
            elif trig is not None and trig <= window_start:
                kind, target, _, duration = self._requests.pop(0)
                try:
                    if kind == "recalibrate":
                        new = machine.recalibrate(trig, duration_us=duration)
                    else:
                        new = machine.trigger(target, trig)
                except ConfigError as exc:
                    self._faults.report(trig, "trigger", str(exc))
                    continue
                entered(new)
            else:
                break
        self.bound = self._next_bound()

    def _next_bound(self) -> int:
        """Start time of the next transition (windows before it keep the current stage)."""
        due = self.machine.next_due_us()
        bound = _INF if due is None else due
        if self._requests:
            t_eff = self._requests[0][2]
            bound = min(bound, -_INF if t_eff is None else t_eff)
        return bound
