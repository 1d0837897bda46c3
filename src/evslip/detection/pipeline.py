"""Offline slip detection of a whole recording: what ``evslip detect`` runs.

:func:`detect` labels the events with a feature detector (when the approach needs features),
counts them per window, samples the noise over ``sampling`` (seconds from the first event),
runs the approach over the windows after the sampling interval and gathers the episodes. Only
complete windows are judged: the last window, cut short by the end of the recording, is left out
(an episode still running there is reported with ``complete = False``). With an
F/T series it also finds the force onsets (:mod:`groundtruth`) and classifies the recording as
one trial (:mod:`metrics`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evslip.core import DAVIS240C, EVENT_DTYPE, EventArray
from evslip.detection.calibration import (
    DEFAULT_FLOOR,
    DEFAULT_SBIAS,
    MIN_SAMPLING_WINDOWS,
    Thresholds,
    calibrate,
    sampling_warnings,
)
from evslip.detection.detectors import (
    APPROACHES,
    NEEDS_FEATURES,
    SlipDecisions,
    check_labels_fit,
    make_slip_detector,
)
from evslip.detection.episodes import Episode, find_episodes
from evslip.detection.groundtruth import ForceOnsets, WrenchOnsetConfig, onsets_from_wrench
from evslip.detection.metrics import Tolerance, TrialOutcome, classify_trial
from evslip.detection.windows import DEFAULT_WINDOW_US, WindowCounter, WindowCounts, check_window
from evslip.errors import ConfigError, DetectionError


@dataclass(frozen=True)
class DetectionResult:
    """Everything :func:`detect` found; :meth:`to_json` gives the ``result.json`` of the CLI."""

    approach: str
    detector: str | None
    preset: str | None
    window_us: int
    step_us: int
    origin_us: int
    sampling_us: tuple[int, int]
    sampling_s: tuple[float, float]
    thresholds: Thresholds
    windows: WindowCounts
    decisions: SlipDecisions
    episodes: list[Episode]
    n_events: int
    t_start_us: int
    t_end_us: int
    labels: np.ndarray | None = field(default=None, repr=False)
    force: ForceOnsets | None = field(default=None, repr=False)
    trial: TrialOutcome | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    timing_s: Mapping[str, float] = field(default_factory=dict)
    #: Why the sampling interval looks not quiet (:func:`~evslip.detection.calibration.
    #: sampling_warnings`); empty when it does.
    warnings: tuple[str, ...] = ()

    @property
    def monitored(self) -> np.ndarray:
        """Mask of the windows the detector judged (those starting at or after sampling end)."""
        return self.windows.start_us >= self.sampling_us[1]

    def to_json(self) -> dict:
        """A JSON-ready dict; times absolute, in the recording's microseconds."""
        out: dict[str, Any] = {
            "approach": self.approach,
            "detector": self.detector,
            "preset": self.preset,
            "window_us": self.window_us,
            "step_us": self.step_us,
            "origin_us": self.origin_us,
            "sampling": {"start_s": self.sampling_s[0], "end_s": self.sampling_s[1],
                         "start_us": self.sampling_us[0], "end_us": self.sampling_us[1],
                         "n_windows": self.windows.within(*self.sampling_us).n_windows,
                         "quiet": not self.warnings},
            "warnings": list(self.warnings),
            "thresholds": self.thresholds.to_json(),
            "n_events": self.n_events,
            "t_start_us": self.t_start_us,
            "t_end_us": self.t_end_us,
            "n_windows": self.windows.n_windows,
            "n_monitored_windows": self.windows.count_starts(self.sampling_us[1]),
            "n_slip_windows": int(np.count_nonzero(self.decisions.slip)),
            "episodes": [e.to_json() for e in self.episodes],
            "source": {k: v for k, v in self.metadata.items() if isinstance(v, (str, int, float))},
        }
        if self.force is not None:
            out["ft"] = {"onsets_us": self.force.onsets_us.tolist(),
                         "reference_n": self.force.reference_n, "band_n": self.force.band_n,
                         "slip_onset_us": self.force.slip_onset_us,
                         "jumps_n": ([] if self.force.jumps_n is None
                                     else self.force.jumps_n.tolist()),
                         "n_samples": int(self.force.t_us.size)}
        if self.trial is not None:
            out["trial"] = self.trial.to_json()
        return out


def _check_sampling(sampling, duration_us: int, window_us: int) -> tuple[float, float]:
    try:
        start_s, end_s = (float(v) for v in sampling)
    except (TypeError, ValueError):
        raise ConfigError(f"sampling must be (start_s, end_s), got {sampling!r}") from None
    if not (math.isfinite(start_s) and math.isfinite(end_s)) or start_s < 0 or end_s <= start_s:
        raise DetectionError(f"sampling interval {start_s:g}:{end_s:g} s is not an interval "
                             "0 <= START < END (seconds from the first event)")
    length_s = (duration_us + 1) * 1e-6
    if end_s * 1e6 > duration_us + 1 + 1e-3:
        raise DetectionError(f"sampling interval {start_s:g}:{end_s:g} s ends after the recording, "
                             f"which lasts {length_s:.6f} s from its first event")
    return start_s, end_s


def detect(events: EventArray | np.ndarray, *, approach: str, detector: str = "harris",
           preset: str | None = "paper", window_us: int = DEFAULT_WINDOW_US,
           step_us: int | None = None, sampling: tuple[float, float] = (0.0, 1.0),
           sbias: float = DEFAULT_SBIAS, floor: float = DEFAULT_FLOOR,
           min_sampling_windows: int = MIN_SAMPLING_WINDOWS, labels: np.ndarray | None = None,
           with_features: bool | None = None, wrench: np.ndarray | None = None,
           ft_config: WrenchOnsetConfig | None = None,
           tolerance: Tolerance | None = None) -> DetectionResult:
    """Detect slip in a recording with Algorithm 2.

    Parameters
    ----------
    events:
        The recording (an :class:`~evslip.core.EventArray`, or a structured array of a DAVIS 240C).
    approach:
        ``baseline``, ``feature``, ``edge`` or ``corner``.
    detector, preset:
        Feature detector (``harris``, ``fast``, ``arcstar``) and its preset, for the approaches
        that need edge / corner labels (or all of them with ``with_features=True``).
    window_us, step_us:
        Window length and step (:mod:`windows`); windows start at the first event.
    sampling:
        ``(start_s, end_s)``: the motion-free sampling interval in seconds from the first event.
    sbias, floor, min_sampling_windows:
        Calibration (:mod:`calibration`).
    labels:
        Precomputed int8 labels (0 flat, 1 edge, 2 corner), one per event; skips the detector.
    with_features:
        Run the feature detector even for the baseline (to plot edge/corner counts). Default: only
        when the approach needs it.
    wrench:
        Optional F/T series (``evslip.io.rosbag.read_wrench``) for the force onsets and the trial.
    ft_config, tolerance:
        Settings of :func:`~evslip.detection.groundtruth.onsets_from_wrench` and of
        :func:`~evslip.detection.metrics.classify_trial`.

    Raises
    ------
    DetectionError
        Empty recording, sampling interval outside it or with too few windows, bad labels.
    ConfigError
        Unknown approach / detector / preset, bad window, bias or floor.
    """
    if approach not in APPROACHES:
        raise ConfigError(f"unknown approach {approach!r}; expected one of {', '.join(APPROACHES)}")
    window_us, step_us = check_window(window_us, step_us)
    if isinstance(events, np.ndarray):
        if events.dtype != EVENT_DTYPE:
            raise DetectionError(f"events must have dtype {EVENT_DTYPE}, got {events.dtype}")
        events = EventArray(events, DAVIS240C)
    if not isinstance(events, EventArray):
        raise DetectionError(f"events must be an EventArray, got {type(events).__name__}")
    if len(events) == 0:
        raise DetectionError("the recording holds no event")
    ev = events.events
    t0, t_last = int(ev["t"][0]), int(ev["t"][-1])
    start_s, end_s = _check_sampling(sampling, t_last - t0, window_us)
    s0 = t0 + int(round(start_s * 1e6))
    s1 = t0 + int(round(end_s * 1e6))
    timing: dict[str, float] = {}

    det_name = None
    use_features = approach in NEEDS_FEATURES if with_features is None else bool(with_features)
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != (len(events),):
            raise DetectionError(f"{labels.shape} labels for {len(events)} events")
    elif use_features:
        from evslip.features import make_detector  # the features stage is only needed here

        clock = time.perf_counter()
        feature_detector = make_detector(detector, preset=preset, geometry=events.geometry)
        check_labels_fit(approach, feature_detector)
        labels, _ = feature_detector.process(events)
        timing["features_s"] = time.perf_counter() - clock
        det_name = detector
    if labels is not None and det_name is None:
        det_name = "given"

    clock = time.perf_counter()
    # Complete windows only: the recording ends at t_last + 1, and a window cut short by the
    # end of the file would look like the slip stopping.
    counter = WindowCounter(window_us, t0, step_us)
    windows = WindowCounts.concatenate([counter.push(ev["t"], labels, ev["p"]),
                                        counter.advance_to(t_last + 1)])
    thresholds = calibrate(windows, sbias, floor, t_start_us=s0, t_end_us=s1,
                           min_windows=min_sampling_windows)
    slip_detector = make_slip_detector(approach, thresholds)
    first = int(np.searchsorted(windows.start_us, s1, side="left"))
    warnings = tuple(sampling_warnings(windows.within(s0, s1),
                                       windows.select(slice(first, None))))
    decisions = SlipDecisions.concatenate([
        SlipDecisions.off(windows.select(slice(0, first))),
        slip_detector.update(windows.select(slice(first, None)))])
    episodes = find_episodes(decisions)
    timing["windows_detect_s"] = time.perf_counter() - clock

    force = trial = None
    if wrench is not None:
        force = onsets_from_wrench(wrench, (s0, s1), config=ft_config)
        onset = force.slip_onset_us
        trial = classify_trial(episodes, onset, tolerance=tolerance)

    return DetectionResult(
        approach=approach, detector=det_name, preset=preset if det_name not in (None, "given")
        else None, window_us=window_us, step_us=step_us, origin_us=t0, sampling_us=(s0, s1),
        sampling_s=(start_s, end_s), thresholds=thresholds, windows=windows, decisions=decisions,
        episodes=episodes, n_events=len(events), t_start_us=t0, t_end_us=t_last, labels=labels,
        force=force, trial=trial, metadata=dict(events.metadata), timing_s=timing,
        warnings=warnings)
