"""Slip detection (the paper's Algorithm 2): windows, noise calibration, detectors, episodes,
ground truth and metrics.

The core works on per-event times, labels (0 flat, 1 edge, 2 corner, from any feature detector,
or none for the baseline) and polarities, and on the per-window counts made from them:

>>> import numpy as np
>>> from evslip.detection import count_windows, calibrate, make_slip_detector, find_episodes
>>> rng = np.random.default_rng(0)
>>> t = np.sort(np.concatenate([rng.integers(0, 20_000, 40),          # noise, 2 per ms
...                             rng.integers(20_000, 22_000, 400)]))   # motion from 20 ms on
>>> w = count_windows(t, None, np.ones(t.size, dtype=np.int8), window_us=500, origin_us=0)
>>> th = calibrate(w, t_start_us=0, t_end_us=10_000)                  # sampling: first 10 ms
>>> decisions = make_slip_detector("baseline", th).update(w.select(w.start_us >= 10_000))
>>> [(e.start_us, e.end_us) for e in find_episodes(decisions)]
[(20000, 22000)]
"""

from evslip.detection.calibration import (
    DEFAULT_FLOOR,
    DEFAULT_SBIAS,
    MIN_SAMPLING_WINDOWS,
    NoiseSampler,
    Thresholds,
    calibrate,
    sampling_warnings,
)
from evslip.detection.detectors import (
    APPROACHES,
    SlipDecisions,
    SlipDetector,
    check_labels_fit,
    make_slip_detector,
)
from evslip.detection.episodes import Episode, EpisodeTracker, find_episodes
from evslip.detection.fused import FusedWindowDetector
from evslip.detection.groundtruth import (
    ForceOnsets,
    WrenchOnsetConfig,
    onsets_from_truth,
    onsets_from_wrench,
)
from evslip.detection.metrics import (
    ConfusionMatrix,
    Tolerance,
    TrialOutcome,
    classify_trial,
    confusion_matrix,
    detection_latency_us,
    false_slips_per_second,
    slip_free_intervals,
)
from evslip.detection.online import Incipient, OnlineDetector, OnlineStep
from evslip.detection.pipeline import DetectionResult, detect
from evslip.detection.windows import (
    DEFAULT_WINDOW_US,
    WindowCounter,
    WindowCounts,
    count_windows,
)

__all__ = [
    "FusedWindowDetector",
    "APPROACHES",
    "DEFAULT_FLOOR",
    "DEFAULT_SBIAS",
    "DEFAULT_WINDOW_US",
    "MIN_SAMPLING_WINDOWS",
    "ConfusionMatrix",
    "DetectionResult",
    "Episode",
    "EpisodeTracker",
    "ForceOnsets",
    "Incipient",
    "NoiseSampler",
    "OnlineDetector",
    "OnlineStep",
    "SlipDecisions",
    "SlipDetector",
    "Thresholds",
    "Tolerance",
    "TrialOutcome",
    "WindowCounter",
    "WindowCounts",
    "WrenchOnsetConfig",
    "calibrate",
    "check_labels_fit",
    "classify_trial",
    "confusion_matrix",
    "count_windows",
    "detect",
    "detection_latency_us",
    "false_slips_per_second",
    "find_episodes",
    "make_slip_detector",
    "onsets_from_truth",
    "onsets_from_wrench",
    "sampling_warnings",
    "slip_free_intervals",
]
