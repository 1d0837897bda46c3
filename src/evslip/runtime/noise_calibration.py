"""The noise thresholds of the online loop: set when a sampling stage ends, from the windows it
sampled, and the check that the sampling was quiet.

When a sampling stage ends, the thresholds come from its windows (``calibrate``'s rule,
through the fused window detector's running maxima); a failed re-calibration keeps the
previous thresholds (``calibration`` fault). The counts of the stage's windows are kept (up to
:attr:`NoiseCalibration.MAX_SAMPLING_KEPT`) for the quietness check
(:func:`evslip.detection.calibration.sampling_warnings`): each finding is a ``sampling``
fault and a line of :attr:`NoiseCalibration.sampling_warnings`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from evslip.detection import _kernels as DK
from evslip.detection.calibration import Thresholds, sampling_warnings
from evslip.detection.fused import FusedWindowDetector
from evslip.detection.windows import WindowCounts
from evslip.errors import DetectionError
from evslip.runtime.faults import FaultLog
from evslip.runtime.stages import Stage, TaskScript


class NoiseCalibration:
    """The thresholds in force (:attr:`thresholds`; :attr:`armed` once there are some, so
    MONITORING windows are judged) and the sampling windows kept for the quietness check."""

    #: Sampling windows kept for the quietness check (2**20: about 9 min of 0.5 ms windows).
    MAX_SAMPLING_KEPT = 1 << 20

    def __init__(self, task: TaskScript, windows: FusedWindowDetector, faults: FaultLog,
                 log: Any, min_windows: int) -> None:
        self.task = task
        self.min_windows = int(min_windows)
        self._windows = windows
        self._faults = faults
        self._log = log
        self.thresholds: Thresholds | None = None
        self.armed = False
        #: Warnings of the last sampling stage's quietness check.
        self.sampling_warnings: list[str] = []
        self._blocks: list[np.ndarray] = []
        self._kept = 0

    def calibrate(self, t_us: int, out: list[Thresholds]) -> None:
        """The sampling stage ended at ``t_us``: set the thresholds (appended to ``out``)."""
        fd = self._windows
        try:
            th = fd.sampled_thresholds(sbias=self.task.sbias, min_windows=self.min_windows)
        except DetectionError as exc:
            if self.thresholds is None:
                raise
            self._faults.report(t_us, "calibration", f"{exc}; keeping the previous thresholds")
            self._blocks, self._kept = [], 0
            return
        self.thresholds = th
        fd.set_thresholds(th)
        fd.reset()
        self.armed = True
        out.append(th)
        if self._log is not None:
            self._log.append("thresholds", (t_us, th.raw, th.edge, th.corner, th.sbias, th.floor,
                                            fd.n_sampled))

    def keep(self, out: np.ndarray, a: int, b: int) -> None:
        """Keep the counts of the sampling-stage windows among ``a:b`` of the block ``out``."""
        sel = out[DK.O_TAG, a:b] == int(Stage.SAMPLING)
        if sel.any() and self._kept < self.MAX_SAMPLING_KEPT:
            block = out[DK.O_START:DK.O_CORNER + 1, a:b][:, sel].copy()
            self._blocks.append(block)
            self._kept += block.shape[1]

    def check(self) -> None:
        """The sampling stage just ended with new thresholds: was it quiet? (faults,
        warnings)"""
        blocks, self._blocks, self._kept = self._blocks, [], 0
        if not blocks:
            return
        rows = np.concatenate(blocks, axis=1)
        zeros = np.zeros(rows.shape[1], dtype=rows.dtype)
        counts = WindowCounts(rows[0], rows[1], rows[2], rows[3], zeros, zeros,
                              self.task.window_us)
        self.sampling_warnings = sampling_warnings(counts)
        t_end = int(rows[0, -1]) + self.task.window_us
        for message in self.sampling_warnings:
            self._faults.report(t_end, "sampling", message)
