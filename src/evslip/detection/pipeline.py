"""Offline slip detection of a whole recording: what ``evslip detect`` runs.

:func:`detect` labels the events with a feature detector (when the approach needs features),
counts them per window, samples the noise over ``sampling`` (seconds from the first event),
runs the approach over the windows after the sampling interval and gathers the episodes. Only
complete windows are judged: the last window, cut short by the end of the recording, is left out
(an episode still running there is reported with ``complete = False``). With an
F/T series it also finds the force onsets (:mod:`groundtruth`) and classifies the recording as
one trial (:mod:`metrics`).

It streams: the recording may be an :class:`~evslip.core.EventArray`, a structured array, a path
(read chunk by chunk with :func:`evslip.io.open_events`), an open reader or any iterable of event
chunks. Each chunk is labelled (the feature detectors keep their state across chunks), counted
(:class:`~evslip.detection.windows.WindowCounter` reports the windows it completed) and let go;
what stays is per window (counts and decisions, a long silence listed compactly), so memory
does not grow with the number of events. The result is the same for every form and every
chunking (tests/detection/test_streaming_detect.py). The per-event labels are kept only when
asked (``keep_labels``; by default for an input held in memory anyway).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np

from evslip.core import DAVIS240C, EVENT_DTYPE, EventArray, SensorGeometry
from evslip.core.validate import check_events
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

#: Events per chunk when :func:`detect` reads a path: ``evslip.io``'s default (16 MiB of events),
#: so memory is bounded by one chunk and its labels whatever the recording's length.
DETECT_CHUNK_SIZE = 1 << 20

#: What :func:`detect` accepts: a recording in memory, a path, an open reader (anything with a
#: ``geometry`` that iterates event chunks) or an iterable of chunks.
EventSource = Union[EventArray, np.ndarray, str, "os.PathLike[str]", Iterable[Any]]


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


    def summary(self, name: str | None = None) -> str:
        """The text ``evslip detect`` prints (``name``: the recording, for the first line).

        Times are seconds from the first event, whose absolute time is said once
        (docs/detection.md, "Times"); at most 10 episodes are listed.
        """
        th = self.thresholds
        t0 = self.origin_us
        lines = [f"{name + ': ' if name else ''}{self.n_events} events, "
                 f"{self.windows.n_windows} windows of {self.window_us} us, approach "
                 f"{self.approach}" + (f" ({self.detector})" if self.detector else ""),
                 f"times from the first event at t0 = {t0} us",
                 f"sampling {self.sampling_s[0]:g}:{self.sampling_s[1]:g} s -> thresholds "
                 f"raw {th.raw:g}, edge {th.edge:g}, corner {th.corner:g} (S_bias {th.sbias:g}, "
                 f"floor {th.floor:g})",
                 f"{len(self.episodes)} slip episode(s), "
                 f"{int(self.decisions.slip.sum())} slip window(s)"]
        for ep in self.episodes[:10]:
            lines.append(f"  {(ep.start_us - t0) * 1e-6:.6f} s  "
                         f"{ep.n_windows} window(s)  incipient raw {ep.incipient_raw} "
                         f"edge {ep.incipient_edge} corner {ep.incipient_corner}")
        if len(self.episodes) > 10:
            lines.append(f"  ... {len(self.episodes) - 10} more")
        if self.trial is not None:
            lat = self.trial.latency_us
            onsets = ", ".join(f"{(int(o) - t0) * 1e-6:.6f} s" for o in self.force.onsets_us)
            lines.append(f"F/T onset(s) {onsets or 'none'}: trial {self.trial.label}"
                         + (f", latency {lat} us" if lat is not None else ""))
        return "\n".join(lines)

    def write_windows(self, path: str | os.PathLike[str]) -> None:
        """Write the per-window counts and decisions as CSV (``evslip detect --windows``):
        ``start_us, end_us, raw, edge, corner, on, off, slip, s_raw, s_edge, s_corner``."""
        d = self.decisions
        self.windows.write_csv(path, {"slip": d.slip.astype(int), "s_raw": d.s_raw,
                                      "s_edge": d.s_edge, "s_corner": d.s_corner})

    def plot(self, path: str | os.PathLike[str] | None = None, **options: Any):
        """Draw the paper-style figure (:func:`evslip.viz.slip_figure.plot_detection`; saved to
        ``path`` by its extension when given); returns the matplotlib Figure.

        matplotlib is imported here, on the first plot, never by the detection stage itself.
        """
        from evslip.viz.slip_figure import plot_detection  # viz is above detection: lazily

        return plot_detection(self, path, **options)


def _sampling_form(sampling) -> tuple[float, float]:
    """``(start_s, end_s)`` as floats, checked for what needs no recording (before reading)."""
    try:
        start_s, end_s = (float(v) for v in sampling)
    except (TypeError, ValueError):
        raise ConfigError(f"sampling must be (start_s, end_s), got {sampling!r}") from None
    if not (math.isfinite(start_s) and math.isfinite(end_s)) or start_s < 0 or end_s <= start_s:
        raise DetectionError(f"sampling interval {start_s:g}:{end_s:g} s is not an interval "
                             "0 <= START < END (seconds from the first event)")
    return start_s, end_s


def _check_sampling(sampling, duration_us: int) -> tuple[float, float]:
    start_s, end_s = _sampling_form(sampling)
    length_s = (duration_us + 1) * 1e-6
    if end_s * 1e6 > duration_us + 1 + 1e-3:
        raise DetectionError(f"sampling interval {start_s:g}:{end_s:g} s ends after the recording, "
                             f"which lasts {length_s:.6f} s from its first event")
    return start_s, end_s


class _Source:
    """The chunks of whatever :func:`detect` was given, with the recording's geometry and
    metadata; a path is opened here (and closed by :meth:`close`)."""

    def __init__(self, events: Any, geometry: SensorGeometry | None, chunk_size: int,
                 reader_options: Mapping[str, Any] | None) -> None:
        self._stream = None
        self._owned = False
        self.in_memory = False
        self.array: np.ndarray | None = None  # the events, when held in memory
        self._metadata: Mapping[str, Any] | Any = {}
        self._check = False  # chunks from a caller's iterable are validated here
        if isinstance(events, np.ndarray):
            if events.dtype != EVENT_DTYPE:
                raise DetectionError(f"events must have dtype {EVENT_DTYPE}, got {events.dtype}")
            problem = check_events(events, geometry or DAVIS240C)
            if problem is not None:
                raise DetectionError(problem)
            events = EventArray(events, geometry or DAVIS240C, validate=False)
        if isinstance(events, EventArray):
            self._check_geometry(events.geometry, geometry)
            self.geometry = events.geometry
            self._metadata = events.metadata
            self.in_memory, self.array = True, events.events
            self._chunks: Iterator[Any] = iter([events.events])
            return
        if reader_options is not None and not isinstance(events, (str, os.PathLike)):
            raise ConfigError("reader_options apply to a path only")
        if isinstance(events, (str, os.PathLike)):
            from evslip.io import open_events  # io is left of detection; only a path needs it

            self._stream = open_events(events, chunk_size=chunk_size, **(reader_options or {}))
            self._owned = True
        elif hasattr(events, "geometry") and hasattr(events, "__iter__"):
            self._stream = events  # an open reader (evslip.io.EventStream): the caller closes it
        elif isinstance(events, Iterable) and not isinstance(events, (bytes, Mapping)):
            self.geometry = geometry
            self._check = True
            self._chunks = iter(events)
            return
        else:
            raise DetectionError("events must be an EventArray, a structured event array, a "
                                 "path, an open reader or an iterable of event chunks, got "
                                 f"{type(events).__name__}")
        try:
            self._check_geometry(self._stream.geometry, geometry)
            self.geometry = self._stream.geometry
            self._chunks = iter(self._stream)
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _check_geometry(have: SensorGeometry, want: SensorGeometry | None) -> None:
        if want is not None and want != have:
            raise DetectionError(f"geometry={want} given for events of a {have} sensor")

    @property
    def metadata(self) -> Mapping[str, Any]:
        """The source's description (a reader's, read after its last chunk, as ``read_all``)."""
        return self._stream.metadata if self._stream is not None else self._metadata

    def chunks(self) -> Iterator[np.ndarray]:
        """Structured event arrays, each sorted and inside the sensor (a caller's chunks are
        checked: a reader's and an EventArray's are already)."""
        t_last = None
        for k, chunk in enumerate(self._chunks):
            if self._check:
                chunk = self._checked(k, chunk)
                if chunk.shape[0]:
                    if t_last is not None and int(chunk["t"][0]) < t_last:
                        raise DetectionError(f"chunk {k} starts at t={int(chunk['t'][0])} us, "
                                             f"before the previous chunk's last event at "
                                             f"t={t_last} us (chunks must be in time order)")
                    t_last = int(chunk["t"][-1])
            yield chunk

    def _checked(self, k: int, chunk: Any) -> np.ndarray:
        if isinstance(chunk, EventArray):
            if not self._metadata:
                self._metadata = chunk.metadata
            if self.geometry is None:
                self.geometry = chunk.geometry
            elif chunk.geometry != self.geometry:
                raise DetectionError(f"chunk {k} is of a {chunk.geometry} sensor, the chunks "
                                     f"before of a {self.geometry} one")
            return chunk.events
        if self.geometry is None:
            self.geometry = DAVIS240C  # as for one structured array
        problem = check_events(chunk, self.geometry)
        if problem is not None:
            raise DetectionError(f"chunk {k}: {problem}")
        return chunk

    def close(self) -> None:
        if self._owned and self._stream is not None:
            self._stream.close()
            self._owned = False


def detect(events: EventSource, *, approach: str, detector: str = "harris",
           preset: str | None = "paper", window_us: int = DEFAULT_WINDOW_US,
           step_us: int | None = None, sampling: tuple[float, float] = (0.0, 1.0),
           sbias: float = DEFAULT_SBIAS, floor: float = DEFAULT_FLOOR,
           min_sampling_windows: int = MIN_SAMPLING_WINDOWS, labels: np.ndarray | None = None,
           with_features: bool | None = None, wrench: np.ndarray | None = None,
           ft_config: WrenchOnsetConfig | None = None,
           tolerance: Tolerance | None = None, keep_labels: bool | None = None,
           geometry: SensorGeometry | None = None, chunk_size: int = DETECT_CHUNK_SIZE,
           reader_options: Mapping[str, Any] | None = None) -> DetectionResult:
    """Detect slip in a recording with Algorithm 2, chunk by chunk.

    Parameters
    ----------
    events:
        The recording: an :class:`~evslip.core.EventArray`; a structured array (of a DAVIS 240C
        unless ``geometry`` says otherwise); a path, read in chunks of ``chunk_size`` events
        with :func:`evslip.io.open_events` (and ``reader_options``, e.g. ``on_unsorted``); an
        open reader (iterated, not closed); or an iterable of chunks (EventArrays or structured
        arrays, sorted across chunks; structured ones are checked). The same result for all.
    approach:
        ``baseline``, ``feature``, ``edge`` or ``corner``.
    detector, preset:
        Feature detector (``harris``, ``fast``, ``arcstar``) and its preset, for the approaches
        that need edge / corner labels (or all of them with ``with_features=True``).
    window_us, step_us:
        Window length and step (:mod:`windows`); windows start at the first event.
    sampling:
        ``(start_s, end_s)``: the motion-free sampling interval in seconds from the first event.
        Its form is checked before reading; whether it ends inside the recording, at the end.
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
    keep_labels:
        Keep the per-event labels in :attr:`DetectionResult.labels` (1 byte per event). Default:
        for an input held in memory (an array: it costs 1/16 of the events), not for a path, a
        reader or chunks, whose memory must not grow with the recording.
    geometry:
        Sensor size of structured arrays (default DAVIS 240C); for other inputs, if given, it
        must match theirs.
    chunk_size, reader_options:
        How a path is read (events per chunk: memory; the reader's options).

    Raises
    ------
    DetectionError
        Empty recording, sampling interval outside it or with too few windows, bad labels,
        events unsorted (also across chunks) or outside the sensor.
    ConfigError
        Unknown approach / detector / preset, bad window, bias or floor.
    """
    if approach not in APPROACHES:
        raise ConfigError(f"unknown approach {approach!r}; expected one of {', '.join(APPROACHES)}")
    window_us, step_us = check_window(window_us, step_us)
    start_s, end_s = _sampling_form(sampling)
    use_features = approach in NEEDS_FEATURES if with_features is None else bool(with_features)
    if labels is not None:
        labels = np.asarray(labels)
        if labels.ndim != 1:
            raise DetectionError(f"labels must be one per event (1-D), got shape {labels.shape}")
    source = _Source(events, geometry, chunk_size, reader_options)
    try:
        return _detect(source, approach=approach, detector=detector, preset=preset,
                       window_us=window_us, step_us=step_us, sampling=(start_s, end_s),
                       sbias=sbias, floor=floor, min_sampling_windows=min_sampling_windows,
                       labels=labels, use_features=use_features, wrench=wrench,
                       ft_config=ft_config, tolerance=tolerance,
                       keep_labels=source.in_memory if keep_labels is None else bool(keep_labels))
    finally:
        source.close()


def _feature_detector(approach: str, detector: str, preset: str | None,
                      geometry: SensorGeometry, timing: dict[str, float]):
    """The feature detector labelling the chunks (its making counts as feature time)."""
    from evslip.features import make_detector  # the features stage is only needed here

    clock = time.perf_counter()
    feature_detector = make_detector(detector, preset=preset, geometry=geometry)
    check_labels_fit(approach, feature_detector)
    timing["features_s"] += time.perf_counter() - clock
    return feature_detector


def _detect(source: _Source, *, approach: str, detector: str, preset: str | None,
            window_us: int, step_us: int, sampling: tuple[float, float], sbias: float,
            floor: float, min_sampling_windows: int, labels: np.ndarray | None,
            use_features: bool, wrench: np.ndarray | None, ft_config: WrenchOnsetConfig | None,
            tolerance: Tolerance | None, keep_labels: bool) -> DetectionResult:
    """:func:`detect` over the chunks of ``source`` (checked arguments)."""
    if source.array is not None:  # all known before any work: said before any work
        n_all = source.array.shape[0]
        if labels is not None and labels.shape != (n_all,):
            raise DetectionError(f"{labels.shape} labels for {n_all} events")
        if n_all:
            _check_sampling(sampling, int(source.array["t"][-1]) - int(source.array["t"][0]))
    timing: dict[str, float] = {"features_s": 0.0, "windows_detect_s": 0.0}
    det_name = "given" if labels is not None else None
    feature_detector = None
    run_features = labels is None and use_features
    if run_features:
        det_name = detector
        if source.geometry is not None:  # else known from the first chunk (EventArray chunks)
            feature_detector = _feature_detector(approach, detector, preset, source.geometry,
                                                 timing)

    counter: WindowCounter | None = None
    parts: list[WindowCounts] = []
    kept: list[np.ndarray] = []
    n = 0
    t0 = t_last = None
    for chunk in source.chunks():
        m = chunk.shape[0]
        if m == 0:
            continue
        if counter is None:
            t0 = int(chunk["t"][0])
            if run_features and feature_detector is None:
                feature_detector = _feature_detector(approach, detector, preset,
                                                     source.geometry, timing)
            counter = WindowCounter(window_us, t0, step_us)
        if labels is not None:
            if n + m > labels.shape[0]:
                raise DetectionError(f"{labels.shape[0]} labels for more events (at least "
                                     f"{n + m})")
            lab = labels[n:n + m]
        elif feature_detector is not None:
            clock = time.perf_counter()
            lab, _ = feature_detector.process(chunk)
            timing["features_s"] += time.perf_counter() - clock
        else:
            lab = None
        clock = time.perf_counter()
        # Windows the chunk completed; the window holding its last event waits for the next.
        part = counter.push(chunk["t"], lab, chunk["p"])
        if len(part) or part.n_windows:
            parts.append(part)
        if len(parts) > 64:  # a few arrays per window, not a Python object per chunk
            parts = [WindowCounts.concatenate(parts)]
        timing["windows_detect_s"] += time.perf_counter() - clock
        if keep_labels and lab is not None:
            kept.append(lab)
        n += m
        t_last = int(chunk["t"][-1])
    if counter is None or t0 is None or t_last is None:
        raise DetectionError("the recording holds no event")
    if labels is not None and labels.shape[0] != n:
        raise DetectionError(f"{labels.shape} labels for {n} events")
    start_s, end_s = _check_sampling(sampling, t_last - t0)
    s0 = t0 + int(round(start_s * 1e6))
    s1 = t0 + int(round(end_s * 1e6))
    if not run_features:
        timing.pop("features_s")

    clock = time.perf_counter()
    # Complete windows only: the recording ends at t_last + 1, and a window cut short by the
    # end of the file would look like the slip stopping.
    windows = WindowCounts.concatenate([*parts, counter.advance_to(t_last + 1)])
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
    timing["windows_detect_s"] += time.perf_counter() - clock

    force = trial = None
    if wrench is not None:
        force = onsets_from_wrench(wrench, (s0, s1), config=ft_config)
        onset = force.slip_onset_us
        trial = classify_trial(episodes, onset, tolerance=tolerance)

    if not keep_labels:
        kept_labels = None
    elif labels is not None:
        kept_labels = labels
    else:
        kept_labels = (np.concatenate(kept) if len(kept) != 1 else kept[0]) if kept else None
    return DetectionResult(
        approach=approach, detector=det_name, preset=preset if det_name not in (None, "given")
        else None, window_us=window_us, step_us=step_us, origin_us=t0, sampling_us=(s0, s1),
        sampling_s=(start_s, end_s), thresholds=thresholds, windows=windows, decisions=decisions,
        episodes=episodes, n_events=n, t_start_us=t0, t_end_us=t_last, labels=kept_labels,
        force=force, trial=trial, metadata=dict(source.metadata), timing_s=timing,
        warnings=warnings)
