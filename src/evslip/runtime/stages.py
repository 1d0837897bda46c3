"""The three stages of the paper's online method as an explicit state machine.

Algorithm 2 of the paper runs a task in three steps: *grasp planned* (sample the sensor noise
while nothing moves, to set the thresholds), *grasp execution* (close the gripper with the
minimal force :math:`g_f^{min}`) and *task execution* (monitor slip and raise the force). Here
they are the stages ``SAMPLING -> GRASPING -> MONITORING -> DONE`` (plus ``IDLE`` before the
task starts), driven either by the durations of a :class:`TaskScript` or by external triggers
(method calls, ROS services), with re-calibration on demand (back to ``SAMPLING``, then back to
the stage the task was in).

Stage boundaries are in event time and snap to window boundaries: a window belongs to the stage
in force at its start, so a task gives the same windows per stage however the stream is chunked.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from enum import IntEnum
from pathlib import Path
from typing import Any

from evslip.detection.windows import MAX_WINDOW_US
from evslip.errors import ConfigError

#: Event times are int64 microseconds: a stage time or duration beyond it cannot be reached.
INT64_MAX = (1 << 63) - 1


class Stage(IntEnum):
    """Stage of a task; the integer is what the run log and the ROS messages carry."""

    IDLE = 0
    SAMPLING = 1
    GRASPING = 2
    MONITORING = 3
    DONE = 4


#: The order of a task; a trigger to a later stage passes through the stages between.
STAGE_ORDER = (Stage.IDLE, Stage.SAMPLING, Stage.GRASPING, Stage.MONITORING, Stage.DONE)

APPROACHES = ("baseline", "feature", "edge", "corner")


@dataclass(frozen=True)
class TaskScript:
    """What a task does and when: the parameters of Algorithm 2 and the stage durations.

    A duration of ``None`` means "until an external trigger". All times are event time, in
    microseconds.

    Parameters
    ----------
    name:
        Free label, written to the run log.
    approach:
        Slip detection approach: ``"feature"`` (edges AND corners, the paper's), ``"baseline"``
        (raw counts), ``"edge"`` or ``"corner"``.
    detector:
        Feature detector (``"harris"``, ``"fast"``, ``"arcstar"``) and its ``preset``.
    window_us:
        Counting window :math:`\\Delta t` (paper: 500 us, the 2 kHz sampling rate).
    sbias:
        Sampling bias :math:`S_{bias}` raising the noise thresholds (paper: 10 %).
    start_us:
        Event time at which sampling starts; ``None`` = the first event (timed tasks) or the
        first trigger (external tasks).
    sampling_us, grasp_us, monitoring_us:
        Durations of the three stages (``None`` = wait for a trigger).
    min_force_pct, max_force_pct:
        Grasp force :math:`g_f^{min}` and cap :math:`g_f^{max}` of the safety unit (Algorithm 3),
        in percent of the gripper's holding force.
    edge_range, corner_range:
        ``(min, max)`` of the incipient edge / corner counts for the paper controller's input
        fuzzy sets; ``None`` = taken from the controller file or the controller's defaults.
    controller:
        Path of a controller TOML (``evslip.control.load_controller``); ``None`` = the paper
        controller.
    deadline_us:
        Real-time deadline of one window (``None`` = ``window_us``: the command must leave
        within the window in which the slip was seen).

    Examples
    --------
    >>> task = TaskScript(sampling_us=200_000, grasp_us=50_000)
    >>> task.window_us, task.approach
    (500, 'feature')
    """

    name: str = "task"
    approach: str = "feature"
    detector: str = "harris"
    preset: str | None = "paper"
    window_us: int = 500
    sbias: float = 0.1
    start_us: int | None = None
    sampling_us: int | None = 1_000_000
    grasp_us: int | None = 200_000
    monitoring_us: int | None = None
    min_force_pct: float = 10.0
    max_force_pct: float = 100.0
    edge_range: tuple[float, float] | None = None
    corner_range: tuple[float, float] | None = None
    controller: str | None = None
    deadline_us: int | None = None

    def __post_init__(self) -> None:
        if self.approach not in APPROACHES:
            raise ConfigError(f"task approach must be one of {APPROACHES}, got {self.approach!r}")
        if not isinstance(self.window_us, int) or isinstance(self.window_us, bool) \
                or not 0 < self.window_us <= MAX_WINDOW_US:
            raise ConfigError(f"task window_us must be a positive integer of at most "
                              f"{MAX_WINDOW_US} us (2**40), got {self.window_us!r}")
        if not (0.0 <= float(self.sbias) < 10.0):
            raise ConfigError(f"task sbias must be in [0, 10), got {self.sbias!r}")
        for name in ("sampling_us", "grasp_us", "monitoring_us", "deadline_us"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool)
                                      or not 0 <= value <= INT64_MAX):
                raise ConfigError(f"task {name} must be None or an integer from 0 to "
                                  f"{INT64_MAX} us (int64), got {value!r}")
        if self.start_us is not None and (
                not isinstance(self.start_us, int) or isinstance(self.start_us, bool)
                or not -INT64_MAX <= self.start_us <= INT64_MAX - self.window_us):
            raise ConfigError(f"task start_us must be None or an integer from {-INT64_MAX} to "
                              f"{INT64_MAX - self.window_us} us (its first window must end "
                              f"within int64), got {self.start_us!r}")
        if self.sampling_us is not None and self.sampling_us < self.window_us:
            raise ConfigError(f"task sampling_us={self.sampling_us} is shorter than one window "
                              f"({self.window_us} us): no noise could be sampled")
        if not (0.0 <= self.min_force_pct < self.max_force_pct <= 100.0):
            raise ConfigError("task forces must satisfy 0 <= min_force_pct < max_force_pct <= "
                              f"100, got {self.min_force_pct} and {self.max_force_pct}")
        for name in ("edge_range", "corner_range"):
            value = getattr(self, name)
            if value is not None:
                if len(value) != 2 or not float(value[0]) < float(value[1]):
                    raise ConfigError(f"task {name} must be [min, max] with min < max, "
                                      f"got {value!r}")
                object.__setattr__(self, name, (float(value[0]), float(value[1])))

    @property
    def deadline(self) -> int:
        """The per-window deadline in microseconds."""
        return self.window_us if self.deadline_us is None else self.deadline_us

    @property
    def timed(self) -> bool:
        """True when every stage ends by itself (no trigger needed to reach MONITORING)."""
        return self.sampling_us is not None and self.grasp_us is not None

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: Named task presets. ``paper``: 1 s of noise sampling, 0.2 s grasp, monitor until the end,
#: with the paper controller's default input ranges (edges 0-100, corners 0-30: the paper gives
#: no numbers; see docs/control.md); ``evslip/data/task_paper.toml`` is this preset written out
#: (tested equal). ``external``: every stage waits for a trigger (the ROS services or
#: :meth:`Pipeline.trigger`).
TASK_PRESETS: dict[str, TaskScript] = {
    "paper": TaskScript(name="paper"),
    "external": TaskScript(name="external", sampling_us=None, grasp_us=None),
}

# TOML layout: section -> {toml key: TaskScript field}.
_TOML_KEYS: dict[str, dict[str, str]] = {
    "task": {"name": "name", "preset": "__preset__"},
    "detection": {"approach": "approach", "detector": "detector", "preset": "preset",
                  "window_us": "window_us", "sbias": "sbias", "deadline_us": "deadline_us"},
    "stages": {"start_us": "start_us", "sampling_us": "sampling_us", "grasp_us": "grasp_us",
               "monitoring_us": "monitoring_us"},
    "force": {"min_pct": "min_force_pct", "max_pct": "max_force_pct"},
    "controller": {"file": "controller", "edge_range": "edge_range",
                   "corner_range": "corner_range"},
}


def _line_of(text: str, key: str, *, section: bool = False) -> int | None:
    pattern = rf"^\s*\[\s*{re.escape(key)}\s*\]" if section else rf"^\s*{re.escape(key)}\s*="
    match = re.search(pattern, text, flags=re.MULTILINE)
    return None if match is None else text.count("\n", 0, match.start()) + 1


def load_task(path: str | os.PathLike[str]) -> TaskScript:
    """Read a task script (TOML) into a :class:`TaskScript`.

    The file has sections ``[task]`` (``name``, ``preset`` to start from), ``[detection]``
    (``approach``, ``detector``, ``preset``, ``window_us``, ``sbias``, ``deadline_us``),
    ``[stages]`` (``start_us``, ``sampling_us``, ``grasp_us``, ``monitoring_us``; the string
    ``"trigger"`` means "wait for an external trigger"), ``[force]`` (``min_pct``, ``max_pct``)
    and ``[controller]`` (``file`` relative to the task file, ``edge_range``, ``corner_range``).
    Unknown sections or keys are a :class:`~evslip.errors.ConfigError` with the line.

    Examples
    --------
    >>> from importlib.resources import files
    >>> load_task(files("evslip") / "data" / "task_paper.toml").window_us
    500
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read task script: {exc.strerror or exc}", path=path) from exc
    except UnicodeDecodeError:
        raise ConfigError("not a task script: not UTF-8 text (a TOML file is)", path=path) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        raise ConfigError(f"invalid TOML: {exc}", path=path,
                          line=int(match.group(1)) if match else None) from exc
    values: dict[str, Any] = {}
    base = TASK_PRESETS["paper"]
    for section, content in doc.items():
        if section not in _TOML_KEYS:
            raise ConfigError(f"unknown section [{section}]; known: {sorted(_TOML_KEYS)}",
                              path=path, line=_line_of(text, section, section=True))
        if not isinstance(content, dict):
            raise ConfigError(f"'{section}' must be a section", path=path,
                              line=_line_of(text, section))
        for key, value in content.items():
            target = _TOML_KEYS[section].get(key)
            if target is None:
                raise ConfigError(f"unknown key '{key}' in [{section}]; known: "
                                  f"{sorted(_TOML_KEYS[section])}", path=path,
                                  line=_line_of(text, key))
            if target == "__preset__":
                if value not in TASK_PRESETS:
                    raise ConfigError(f"unknown task preset {value!r}; known: "
                                      f"{sorted(TASK_PRESETS)}", path=path,
                                      line=_line_of(text, key))
                base = TASK_PRESETS[value]
                continue
            if section == "stages" and value == "trigger":
                value = None
            if target == "controller" and value is not None:
                value = os.fspath((path.parent / value).resolve())
            if target in ("edge_range", "corner_range") and isinstance(value, list):
                value = tuple(value)
            values[target] = value
    try:
        return replace(base, **values)
    except ConfigError as exc:
        raise ConfigError(exc.reason, path=path) from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc), path=path) from exc


@dataclass(frozen=True)
class StageChange:
    """One transition: at event time ``t_us`` (snapped to ``window_start_us`` when known)."""

    t_us: int
    stage: Stage
    previous: Stage
    reason: str  # "time", "trigger", "recalibrate", "end"


@dataclass
class StageMachine:
    """The stage state of one task. Pure bookkeeping: no I/O, no detection.

    Timed transitions are computed from the stage durations of ``task``; external ones come
    from :meth:`trigger` and :meth:`recalibrate`. :meth:`advance_to` applies every timed
    transition due at or before ``t_us`` and returns them, so the caller (the pipeline) asks
    "which stage is the window starting at ``t_us`` in?".

    Examples
    --------
    >>> m = StageMachine(TaskScript(sampling_us=1000, grasp_us=500, window_us=500))
    >>> [c.stage.name for c in m.advance_to(0)]
    ['SAMPLING']
    >>> [c.stage.name for c in m.advance_to(1500)]
    ['GRASPING', 'MONITORING']
    """

    task: TaskScript
    stage: Stage = Stage.IDLE
    stage_start_us: int | None = None
    history: list[StageChange] = field(default_factory=list)
    _resume: Stage | None = None
    _sampling_us: int | None = None

    def _enter(self, stage: Stage, t_us: int, reason: str) -> StageChange:
        change = StageChange(int(t_us), stage, self.stage, reason)
        self.stage = stage
        self.stage_start_us = int(t_us)
        self.history.append(change)
        return change

    def _duration(self) -> int | None:
        if self.stage == Stage.SAMPLING:
            return self._sampling_us if self._sampling_us is not None else self.task.sampling_us
        if self.stage == Stage.GRASPING:
            return self.task.grasp_us
        if self.stage == Stage.MONITORING:
            return self.task.monitoring_us
        return None

    def next_due_us(self) -> int | None:
        """Event time of the next timed transition, or ``None`` if the stage waits."""
        if self.stage == Stage.IDLE:
            return self.task.start_us if self.task.sampling_us is not None else None
        duration = self._duration()
        if duration is None or self.stage_start_us is None:
            return None
        # (a time past int64 is never reached by an event: int64's end stands for it)
        return min(self.stage_start_us + duration, INT64_MAX)

    def _next_stage(self) -> Stage:
        if self.stage == Stage.SAMPLING and self._resume is not None:
            return self._resume
        return STAGE_ORDER[STAGE_ORDER.index(self.stage) + 1]

    def advance_to(self, t_us: int) -> list[StageChange]:
        """Apply the timed transitions due at or before ``t_us``; return them in order.

        A timed task with ``start_us=None`` starts sampling at the first time it is asked about.
        """
        changes: list[StageChange] = []
        if self.stage == Stage.IDLE and self.task.sampling_us is not None \
                and self.task.start_us is None:
            changes.append(self._enter(Stage.SAMPLING, t_us, "time"))
        while self.stage != Stage.DONE:
            due = self.next_due_us()
            if due is None or due > t_us:
                break
            target = self._next_stage() if self.stage != Stage.IDLE else Stage.SAMPLING
            if self.stage == Stage.SAMPLING:
                self._resume = None
                self._sampling_us = None
            changes.append(self._enter(target, due, "time"))
        return changes

    def trigger(self, target: Stage, t_us: int) -> list[StageChange]:
        """Move to ``target`` now (at ``t_us``), passing through the stages in between.

        Going back is refused (use :meth:`recalibrate`); asking for the current stage is a no-op.
        """
        target = Stage(target)
        if target == self.stage:
            return []
        if self.stage == Stage.DONE:
            raise ConfigError("the task is DONE; it cannot be triggered again")
        if self.stage == Stage.SAMPLING and self._resume is not None:
            # Re-calibrating with the object held: go straight back, the grasp is kept.
            if STAGE_ORDER.index(target) < STAGE_ORDER.index(self._resume):
                raise ConfigError(f"cannot trigger {target.name}: re-calibration returns to "
                                  f"{self._resume.name}")
            self._resume = None
            self._sampling_us = None
            return [self._enter(target, t_us, "trigger")]
        if STAGE_ORDER.index(target) < STAGE_ORDER.index(self.stage):
            raise ConfigError(f"cannot go back from {self.stage.name} to {target.name} "
                              "(use recalibrate to sample the noise again)")
        changes = []
        while self.stage != target:
            changes.append(self._enter(STAGE_ORDER[STAGE_ORDER.index(self.stage) + 1], t_us,
                                       "trigger"))
        return changes

    def recalibrate(self, t_us: int, *, duration_us: int | None = None) -> list[StageChange]:
        """Sample the noise again from ``t_us`` for ``duration_us`` (default: the task's
        ``sampling_us``; ``None`` and no task duration = until a trigger), then go back to the
        stage the task was in (a task in GRASPING or MONITORING keeps its grasp)."""
        if self.stage == Stage.DONE:
            raise ConfigError("the task is DONE; it cannot be re-calibrated")
        if duration_us is not None and (
                not isinstance(duration_us, int) or isinstance(duration_us, bool)
                or not 0 <= duration_us <= INT64_MAX):
            raise ConfigError(f"recalibration duration must be an integer from 0 to "
                              f"{INT64_MAX} us (int64), got {duration_us!r}")
        if duration_us is not None and duration_us < self.task.window_us:
            raise ConfigError(f"recalibration of {duration_us} us is shorter than one window "
                              f"({self.task.window_us} us)")
        resume = self.stage if self.stage in (Stage.GRASPING, Stage.MONITORING) else None
        if self.stage == Stage.SAMPLING:
            resume = self._resume
        self._resume = resume
        self._sampling_us = duration_us
        return [self._enter(Stage.SAMPLING, t_us, "recalibrate")]

    def finish(self, t_us: int) -> list[StageChange]:
        """End the task (the source ended or it was stopped)."""
        if self.stage == Stage.DONE:
            return []
        return [self._enter(Stage.DONE, t_us, "end")]
