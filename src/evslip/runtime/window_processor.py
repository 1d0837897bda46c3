"""The per-window work of the online loop: count the chunk's windows, judge them, act on them.

:meth:`WindowProcessor.process` runs the fused window kernel (windows, noise sampling, slip
detection and episodes: one numba call per chunk) up to the next stage transition, applies the
transition there (:class:`~evslip.runtime.stage_clock.StageClock`), and goes on; the onsets
among the windows it closed go to the :class:`~evslip.runtime.commands.ForceResponse` within
the processing of the same call. Per window it only writes the force in force and the
processing time and latency (shared by the windows a call closes), then hands a
:class:`StepResult` of views back and the rows to the run log.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from evslip.detection import _kernels as DK
from evslip.detection.calibration import Thresholds
from evslip.detection.episodes import Episode
from evslip.detection.fused import COUNT, JUDGE, SAMPLE, FusedWindowDetector
from evslip.detection.windows import WindowCounts
from evslip.runtime.commands import CommandChannel, ForceResponse, GripCommand
from evslip.runtime.latency import LatencyRecorder
from evslip.runtime.noise_calibration import NoiseCalibration
from evslip.runtime.runlog import WINDOW_DTYPE, episode_rows
from evslip.runtime.stage_clock import StageClock
from evslip.runtime.stages import Stage, StageChange

_INF = np.iinfo(np.int64).max
_NONE = DK.F_NONE
_NO_T = np.zeros(0, dtype=np.int64)
_NO_I8 = np.zeros(0, dtype=np.int8)
_NAN = float("nan")
_SAMPLING, _MONITORING, _DONE = Stage.SAMPLING, Stage.MONITORING, Stage.DONE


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

    def columns(self) -> tuple[np.ndarray, np.ndarray, int, int]:
        """``(block, floats, a, b)``: the pipeline's window block (int64, one row per
        ``FusedWindowDetector`` output column ``O_*``), its float block (force_pct,
        processing_us, latency_us) and this call's column range ``[a, b)`` in both.

        No copy: for an observer that keeps the range rather than the arrays (the live view).
        The block is written once per window and replaced, not overwritten, when it is full,
        so the range stays valid after the next feed too; a new block is a new object
        (compare with ``is``). Read the columns, never write them."""
        return self._out, self._floats, self._a, self._b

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


class WindowProcessor:
    """Closes and acts on windows (see the module docstring); :attr:`episodes` and
    :attr:`commands` are every ended episode and command of the run, :attr:`n_windows` the
    windows closed. ``clock(t_us) -> perf_counter_ns`` (or ``None``) dates the window ends for
    the latency figures."""

    def __init__(self, task: Any, windows: FusedWindowDetector, stages: StageClock,
                 calibration: NoiseCalibration, response: ForceResponse,
                 channel: CommandChannel, latency: LatencyRecorder, gate: Any, log: Any,
                 clock: Any) -> None:
        self.task = task
        self.windows = windows
        self.stages = stages
        self.calibration = calibration
        self.response = response
        self.channel = channel
        self.latency = latency
        self.gate = gate
        self.log = log
        self.clock = clock
        self._out = windows.out
        self._floats = np.empty((3, self._out.shape[1]))  # force, processing, latency
        self._carry_ns = 0
        self.n_windows = 0
        self.episodes: list[Episode] = []
        self.commands: list[GripCommand] = []

    # -- stage changes -------------------------------------------------------------------------
    def _entered(self, changes: list[StageChange], step: StepResult) -> None:
        fd = self.windows
        for change in changes:
            step.stage_changes.append(change)
            if self.log is not None:
                self.log.append("stages", (change.t_us, int(change.stage), int(change.previous),
                                           change.reason.encode()[:16]))
            if change.previous == Stage.SAMPLING and change.stage != Stage.SAMPLING:
                self.calibration.calibrate(change.t_us, step.thresholds)
            if change.stage == Stage.SAMPLING:
                fd.reset_sampler()
                step.episodes.extend(self._end_episodes())
            if change.stage == Stage.GRASPING:
                self.response.grasp(change.t_us, step.commands)
            if change.stage == Stage.MONITORING:
                fd.reset()
            if change.stage == Stage.DONE:
                step.episodes.extend(self._end_episodes())

    def _end_episodes(self) -> list[Episode]:
        ended = self.windows.flush_episode()
        self.windows.reset()
        return ended

    def _apply_due(self, window_start: int, step: StepResult) -> None:
        self.stages.apply_due(window_start, lambda changes: self._entered(changes, step))

    # -- the loop ------------------------------------------------------------------------------
    def process(self, t: np.ndarray, lab: np.ndarray, p: np.ndarray, has: bool, horizon: int,
                start_ns: int, *, final: bool = False) -> StepResult:
        """Count the chunk, close the windows it completes and act on them, stage by stage.

        The fused kernel stops before the first window at or after the next transition
        (``StageClock.bound``); the transition is applied there and the kernel goes on (with no
        events). A transition due at the start of the first window still open is applied at
        the end of the call (its time is reached: every window before it is closed).
        """
        fd = self.windows
        state = fd.state
        stages, machine, channel, calibration = (self.stages, self.stages.machine, self.channel,
                                                 self.calibration)
        w = self.task.window_us
        # the result collects the call's lists as it goes; its columns are set at the end
        step = StepResult(self._out, self._floats, 0, 0, w, [], [], [], [])
        a0 = -1
        bound = stages.bound
        while True:
            st = machine.stage
            action = (SAMPLE if st == _SAMPLING else
                      JUDGE if st == _MONITORING and calibration.armed else COUNT)
            a, b, stopped = fd._run(t, lab, p, has, horizon, bound, action, int(st))
            if a0 < 0:
                a0 = a
                if fd.out is not self._out:  # a new window block; the old one stays valid
                    self._out = fd.out
                    self._floats = np.empty((3, self._out.shape[1]))
            out, floats = self._out, self._floats
            if b > a:
                force = _NAN if channel.force_pct is None else channel.force_pct
                if b - a == 1:  # (a scalar store is ~8x cheaper than a 1-element slice fill)
                    floats[0, a] = force
                else:
                    floats[0, a:b] = force
                if action == JUDGE:
                    if state[DK.F_N_EP]:
                        step.episodes.extend(fd.ended())
                    if state[DK.F_N_ONSET]:
                        for k in np.flatnonzero(out[DK.O_ONSET, a:b]).tolist():
                            c = a + k
                            self.response.slip(int(out[DK.O_START, c]), int(out[DK.O_S_EDGE, c]),
                                               int(out[DK.O_S_CORNER, c]), step.commands)
                            if channel.force_pct is not None:
                                floats[0, c:b] = channel.force_pct
                if channel.pending is not None and st != _DONE:
                    channel.retry_pending(int(out[DK.O_START, b - 1]) + w, step.commands)
                    if channel.force_pct is not None:
                        floats[0, b - 1] = channel.force_pct
            if not stopped:
                # Every window before the first open one is closed: a transition due at its
                # start is applied now, not once that window is complete (a grasp command then
                # leaves at the end of the chunk that reached its time, not a window later).
                # (The horizon is checked too: a task's start_us can put the origin ahead of
                # the stream.)
                # (Nothing to read on the common path: no transition pending.)
                if stages.bound < _INF:
                    origin, hz = state[DK.F_ORIGIN], state[DK.F_HORIZON]
                    ws = origin + state[DK.F_FIRST] * w
                    if origin != _NONE and hz != _NONE and hz >= ws and stages.bound <= ws:
                        self._apply_due(int(ws), step)
                break
            t, lab, p, has, horizon = _NO_T, _NO_I8, _NO_I8, False, _NONE
            ws = int(state[DK.F_ORIGIN] + state[DK.F_FIRST] * w)
            self._apply_due(ws, step)
            # at least this window goes on in the stage now in force (as a transition that
            # could not take place leaves it)
            bound = stages.bound if stages.bound > ws else ws + 1
        b0 = fd.col
        n = b0 - a0
        if n and (step.stage_changes or machine.stage is Stage.SAMPLING):
            calibration.keep(self._out, a0, b0)
        if step.thresholds:
            calibration.check()
        if final:
            gate = self.gate
            end_t = (int(self._out[DK.O_START, b0 - 1]) + w if n else
                     max(gate.t_max or 0, gate.horizon or 0))
            self._entered(machine.finish(end_t), step)
        if step.episodes:
            self.episodes.extend(step.episodes)
        if step.commands:
            self.commands.extend(step.commands)
        self.n_windows += n
        result = step
        result._out, result._floats, result._a, result._b = self._out, self._floats, a0, b0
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
            if step.episodes:
                self.log.append("episodes", episode_rows(step.episodes))
            for c in step.commands:
                self.log.append("commands", (c.t_us, c.window_start_us, c.force_pct,
                                             c.proposed_pct, c.status, c.attempts, c.latency_us))
        return result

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

    def empty_result(self) -> StepResult:
        col = self.windows.col
        return StepResult(self._out, self._floats, col, col, self.task.window_us, [], [], [], [])
