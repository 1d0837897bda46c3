"""From a slip decision to the gripper: the force response (controller -> safety unit) and the
command channel (the last check, the send with its retries, the retry policy).

Force invariant: within a task the commanded force never decreases and never exceeds
``task.max_force_pct``. The safety unit enforces it; :meth:`CommandChannel.guard` checks every
command once more before it leaves (a violation is clipped or refused, a ``safety`` fault).

Retry policy: a failed command is re-sent ``retries`` times at once; if it still fails, the
gripper keeps the last force it accepted (the force is never lowered), the failure is a
``gripper`` fault (``gripper-bug`` for an exception that is no ``GripperError``), and the
command is tried again at the next window, after 10 failed windows every 100 windows, until it
goes through or a higher force replaces it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from evslip.errors import GripperError
from evslip.runtime.faults import FaultLog
from evslip.runtime.latency import LatencyRecorder
from evslip.runtime.runlog import COMMAND_FAILED, COMMAND_RETRIED, COMMAND_SENT
from evslip.runtime.sinks import GripperSink
from evslip.runtime.stages import TaskScript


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


class CommandChannel:
    """The line to the gripper sink: :attr:`force_pct` is the force it accepted last,
    :attr:`pending` the failed command waiting for its retry, as ``(force, proposed, window
    start, attempts so far, retry time us)``. ``clock(t_us) -> perf_counter_ns`` (or ``None``)
    dates the event times for the command latency."""

    __slots__ = ("task", "sink", "retries", "clock", "force_pct", "pending", "_latency",
                 "_faults")

    def __init__(self, task: TaskScript, sink: GripperSink, latency: LatencyRecorder,
                 faults: FaultLog, *, retries: int, clock: Callable[[int], int] | None) -> None:
        self.task = task
        self.sink = sink
        self.retries = retries
        self.clock = clock
        self.force_pct: float | None = None
        self.pending: tuple[float, float, int, int, int] | None = None
        self._latency = latency
        self._faults = faults

    def guard(self, force: float, t_us: int) -> float | None:
        """Last check before a command leaves: never above the cap, never below the last;
        ``None``: nothing to send."""
        cap = self.task.max_force_pct
        if not math.isfinite(force):
            self._faults.report(t_us, "safety", f"non-finite force {force!r} refused")
            return None
        if force > cap:
            self._faults.report(t_us, "safety",
                                f"force {force:.3f} % above the cap {cap} %: clipped")
            force = cap
        floor = self.force_pct
        if self.pending is not None:
            floor = max(floor or 0.0, self.pending[0])
        if floor is not None and force < floor:
            self._faults.report(t_us, "safety",
                                f"force {force:.3f} % below the current {floor:.3f} %: "
                                "refused (the force never decreases)")
            return None
        if self.force_pct is not None and force == self.force_pct:
            return None
        return force

    def send(self, force: float, proposed: float, t_us: int, window_start: int,
             out: list[GripCommand], reason: str, *, attempts_before: int = 0) -> None:
        """Send ``force`` (checked by :meth:`guard`) with the immediate retries; the command,
        sent or failed, is appended to ``out``."""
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
            self._latency.record_command(latency)
            self.pending = None
        else:
            status = COMMAND_FAILED
            # the next window at first; after 10 failed windows, every 100 windows (a gripper
            # that is down for long must not flood the log)
            w = self.task.window_us
            wait = w if total // (self.retries + 1) < 10 else 100 * w
            self.pending = (force, proposed, window_start, total, t_us + wait)
            kind = "gripper" if isinstance(error, GripperError) else "gripper-bug"
            self._faults.report(t_us, kind, f"command {force:.2f} % failed after {total} "
                                f"attempt(s): {error}; holding {self.force_pct} %")
        out.append(GripCommand(t_us, window_start, force, proposed, status, total, latency,
                               reason))

    def retry_pending(self, t_us: int, out: list[GripCommand]) -> None:
        """Re-send the failed command once its retry time is reached (``t_us``: the end of the
        newest window closed). Due times, not window counts modulo a period, so a retry is never
        skipped for good however many windows each call closes."""
        force, proposed, window_start, before, due = self.pending
        if t_us < due:
            return
        self.send(force, proposed, t_us, window_start, out, "retry", attempts_before=before)


class ForceResponse:
    """What the loop does about a grasp or a slip onset: the grasp closes with the task's
    minimal force; an onset asks the controller (``decide(edge, corner) -> force | None``) and
    passes its answer through the safety unit to the :class:`CommandChannel`. A controller or
    safety-unit error holds the force (``controller`` / ``safety`` fault)."""

    __slots__ = ("task", "controller", "safety", "channel", "_faults")

    def __init__(self, task: TaskScript, controller: Any, safety: Any, channel: CommandChannel,
                 faults: FaultLog) -> None:
        self.task = task
        self.controller = controller
        self.safety = safety
        self.channel = channel
        self._faults = faults

    def slip(self, window_start: int, edge: int, corner: int, out: list[GripCommand]) -> None:
        """The incipient slip of an episode in the window starting at ``window_start``."""
        t_end = window_start + self.task.window_us
        try:
            proposed = self.controller.decide(edge, corner)
            if proposed is not None and not math.isfinite(float(proposed)):
                raise ValueError(f"the controller returned {proposed!r}")
        except Exception as exc:  # any controller failure: hold the force, report
            self._faults.report(t_end, "controller", f"{type(exc).__name__}: {exc}; force held "
                                f"at {self.channel.force_pct} %")
            return
        if proposed is None:
            return
        proposed = float(proposed)
        try:
            command = self.safety.propose(proposed)
        except Exception as exc:
            self._faults.report(t_end, "safety", f"{type(exc).__name__}: {exc}; force held")
            return
        if command is None:
            return
        force = self.channel.guard(float(command.force_pct), t_end)
        if force is None:
            return
        self.channel.pending = None
        self.channel.send(force, proposed, t_end, window_start, out, "slip")

    def grasp(self, t_us: int, out: list[GripCommand]) -> None:
        """Algorithm 2, grasp execution: close with the minimal force g_f^min; the safety unit
        then starts its task from it (later commands only above it)."""
        force = self.channel.guard(self.task.min_force_pct, t_us)
        if force is not None:
            self.channel.send(force, force, t_us, t_us, out, "grasp")
        self.safety.reset(last_force_pct=self.task.min_force_pct)
