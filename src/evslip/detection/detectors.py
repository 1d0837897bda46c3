"""Slip detectors of Algorithm 2 (task-execution stage) as streaming state machines over windows.

Every approach has hysteresis between the biased threshold ``Th * (1 + S_bias)`` (on) and the
noise threshold ``Th`` (off), both after the floor of :mod:`calibration`:

``baseline``
    on when ``C_raw >= Th_r (1 + S)``, off when ``C_raw < Th_r``, else the state is held.
``feature``
    on when ``C_edge >= Th_e (1 + S)`` AND ``C_corner >= Th_c (1 + S)``; off when
    ``C_edge < Th_e`` AND ``C_corner < Th_c``; else held. (Both features must rise together; both
    must fall back into the noise for the slip to end.)
``edge`` / ``corner``
    The single-feature variants of the paper's "single vs multiple features" study: the baseline
    rule applied to ``C_edge`` or ``C_corner`` alone.

The slip measure of a window is its counts (``s_raw, s_edge, s_corner``) while slip is on and 0
otherwise (Algorithm 2 sets ``s_r = C_raw``, ``s_e = C_edge``, ``s_c = C_corner``). The state
starts off and survives calls to :meth:`SlipDetector.update`, so any chunking of the windows
gives the same decisions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evslip.detection import _kernels as K
from evslip.detection.calibration import Thresholds
from evslip.detection.windows import WindowCounts
from evslip.errors import ConfigError

APPROACHES = {"baseline": K.MODE_BASELINE, "feature": K.MODE_FEATURE, "edge": K.MODE_EDGE,
              "corner": K.MODE_CORNER}
#: Approaches that need a feature detector's labels.
NEEDS_FEATURES = frozenset({"feature", "edge", "corner"})
#: Approaches that count edge events: a detector without an edge class can never fire them.
NEEDS_EDGES = frozenset({"feature", "edge"})


def check_labels_fit(approach: str, detector) -> None:
    """Refuse an approach that counts edges with a feature detector that labels none.

    e-FAST, ARC* and e-Harris without an edge threshold (the ``rpg`` preset) label corners and
    flat events only, so the edge count stays 0 and ``feature`` (edge AND corner) or ``edge``
    could never flag a slip: a silent, always-negative detector, refused here instead.
    ``detector`` is a feature detector (its ``emits_edges``); anything without that attribute
    is trusted.
    """
    if approach in NEEDS_EDGES and getattr(detector, "emits_edges", True) is False:
        name = getattr(detector, "name", type(detector).__name__)
        what = ("edge AND corner counts" if approach == "feature" else "edge counts")
        raise ConfigError(f"the {approach} approach needs {what}, and the {name} detector labels "
                          "no edges (it could never flag a slip): use harris with an edge "
                          "threshold (preset paper), or the corner approach")


@dataclass(frozen=True)
class SlipDecisions:
    """Per-window output of a detector (arrays of equal length).

    Attributes
    ----------
    start_us:
        Window starts (copied from the counts); windows are ``[start, start + window_us)``.
    slip:
        bool, the detector's state after the window.
    s_raw, s_edge, s_corner:
        int64 slip measures: the window's counts where ``slip``, else 0.
    """

    start_us: np.ndarray
    slip: np.ndarray
    s_raw: np.ndarray
    s_edge: np.ndarray
    s_corner: np.ndarray
    window_us: int
    step_us: int

    def __len__(self) -> int:
        return int(self.start_us.shape[0])

    @classmethod
    def concatenate(cls, parts: list[SlipDecisions]) -> SlipDecisions:
        if not parts:
            raise ValueError("concatenate needs at least one SlipDecisions")
        cols = {n: np.concatenate([getattr(p, n) for p in parts])
                for n in ("start_us", "slip", "s_raw", "s_edge", "s_corner")}
        return cls(**cols, window_us=parts[0].window_us, step_us=parts[0].step_us)

    @classmethod
    def off(cls, counts: WindowCounts) -> SlipDecisions:
        """All-off decisions for ``counts`` (windows where no detector runs, e.g. sampling)."""
        z = np.zeros(len(counts), dtype=np.int64)
        return cls(counts.start_us.copy(), np.zeros(len(counts), dtype=bool), z, z.copy(),
                   z.copy(), counts.window_us, counts.step_us)


class SlipDetector:
    """One approach of Algorithm 2 with its thresholds and its on/off state.

    Parameters
    ----------
    approach:
        ``"baseline"``, ``"feature"``, ``"edge"`` or ``"corner"``.
    thresholds:
        From :func:`evslip.detection.calibration.calibrate`.

    Examples
    --------
    >>> import numpy as np
    >>> from evslip.detection.windows import WindowCounts
    >>> c = np.array([5, 12, 10, 10, 9, 12])     # Th_r = 10, on at 11, off below 10
    >>> z = np.zeros(6, dtype=np.int64)
    >>> w = WindowCounts(np.arange(6) * 500, c, z, z, c, z)
    >>> det = SlipDetector("baseline", Thresholds(10, 0, 0, sbias=0.1))
    >>> det.update(w).slip.astype(int).tolist()
    [0, 1, 1, 1, 0, 1]
    """

    def __init__(self, approach: str, thresholds: Thresholds) -> None:
        if approach not in APPROACHES:
            raise ConfigError(f"unknown approach {approach!r}; expected one of "
                              f"{', '.join(APPROACHES)}")
        if not isinstance(thresholds, Thresholds):
            raise ConfigError(f"thresholds must be a Thresholds, got {type(thresholds).__name__}")
        self.approach = approach
        self._mode = APPROACHES[approach]
        self.recalibrate(thresholds)

    @property
    def needs_features(self) -> bool:
        return self.approach in NEEDS_FEATURES

    def recalibrate(self, thresholds: Thresholds, *, reset: bool = True) -> None:
        """Use new thresholds (a new sampling stage); by default the state turns off too."""
        self.thresholds = thresholds
        self._on = thresholds.on_array()
        self._off = thresholds.off_array()
        if reset:
            self.reset()

    def reset(self) -> None:
        self.state = False

    def update(self, counts: WindowCounts) -> SlipDecisions:
        """Decide each window of ``counts``, in order, continuing from the current state."""
        slip = np.zeros(len(counts), dtype=np.bool_)
        if len(counts):
            self.state = bool(K.run_detector(self._mode, counts.raw, counts.edge, counts.corner,
                                             self._on, self._off, self.state, slip))
        return SlipDecisions(counts.start_us.copy(), slip, np.where(slip, counts.raw, 0),
                             np.where(slip, counts.edge, 0), np.where(slip, counts.corner, 0),
                             counts.window_us, counts.step_us)


def make_slip_detector(approach: str, thresholds: Thresholds) -> SlipDetector:
    """Build the detector of ``approach`` (``baseline``/``feature``/``edge``/``corner``)."""
    return SlipDetector(approach, thresholds)
