"""The faults of a run: each one recorded in order and mirrored to the run log.

The policies that raise them live with the part that meets them (the event gate, the command
channel, the stage clock, the calibration, the observer hook); see
:mod:`evslip.runtime.pipeline` for the list.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Fault:
    """One fault: event time (us, ``None`` when it has none), kind, what happened."""

    t_us: int | None
    kind: str
    message: str


class FaultLog:
    """Every fault of a run (:attr:`faults`, the list ``Pipeline.faults`` is), written to the
    run log's ``faults`` table as it happens (``log``: a ``RunLogWriter`` or ``None``), so a
    run cut short still has them."""

    __slots__ = ("faults", "log")

    def __init__(self, log: Any = None) -> None:
        self.faults: list[Fault] = []
        self.log = log

    def report(self, t_us: int | None, kind: str, message: str) -> None:
        self.faults.append(Fault(t_us, kind, message))
        if self.log is not None:
            self.log.fault(t_us, kind, message)
