"""The sampling stage of Algorithm 2: noise thresholds from a motion-free interval.

While the grasp is planned nothing moves in front of the finger, so every event is noise. The
noise threshold of each count is the largest count of any window of the sampling interval
(``Th_rmax``, ``Th_emax``, ``Th_cmax``); slip turns on at ``Th + S_bias * Th`` and off below
``Th`` (Algorithm 2, paper Section III-C and the "Sampling Stage" of Section IV).

The floor
---------
A sampling interval can be silent: a clean sensor in steady light, or the corner count, which
noise seldom produces. The paper's rule then gives ``Th = 0``: every window satisfies
``C >= 0``, slip would be on from the first window and never turn off (``C < 0`` never holds).
So the noise threshold used by the detectors is ``max(Th, floor)``, with ``floor = 1`` event by
default. After a silent sampling, slip turns on at ``C >= 1 * (1 + S_bias)``, i.e. two events in
a window for the default bias, and off at ``C < 1``, an empty window. A single event in a window
cannot be told from noise whose rate was simply too low to show during sampling. A floor at or
below 1 never changes a non-zero threshold (counts are integers), so it only acts on silent
channels. The floor must be positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from evslip.detection.windows import WindowCounts
from evslip.errors import ConfigError, DetectionError

#: The paper's sampling bias: "the margin of threshold is increased by ... 10 %".
DEFAULT_SBIAS = 0.10
#: Minimum noise threshold in events per window (see the module docstring).
DEFAULT_FLOOR = 1.0
#: Fewest sampling windows accepted: the maximum of fewer windows says little about the noise.
MIN_SAMPLING_WINDOWS = 5

CHANNELS = ("raw", "edge", "corner")


def _check_number(name: str, value, *, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ConfigError(f"{name} must be a finite {'positive' if positive else 'non-negative'} "
                          f"number, got {value!r}")
    return value


@dataclass(frozen=True)
class Thresholds:
    """Noise thresholds of the three counts, with the sampling bias and the floor.

    Parameters
    ----------
    raw, edge, corner:
        Sampled noise maxima ``Th_rmax``, ``Th_emax``, ``Th_cmax`` (events per window), as measured.
    sbias:
        Sampling bias ``S_bias`` (default 0.10): slip turns on at ``Th * (1 + S_bias)``.
    floor:
        Least noise threshold (events per window, > 0, default 1): see the module docstring.

    Examples
    --------
    >>> th = Thresholds(raw=20, edge=0, corner=3, sbias=0.1)
    >>> th.on("raw"), th.off("raw"), th.on("edge"), th.off("edge")
    (22.0, 20.0, 1.1, 1.0)
    """

    raw: float
    edge: float
    corner: float
    sbias: float = DEFAULT_SBIAS
    floor: float = DEFAULT_FLOOR

    def __post_init__(self) -> None:
        for name in CHANNELS:
            object.__setattr__(self, name, _check_number(f"threshold {name}", getattr(self, name),
                                                         positive=False))
        object.__setattr__(self, "sbias", _check_number("sbias", self.sbias, positive=False))
        object.__setattr__(self, "floor", _check_number("floor", self.floor, positive=True))

    def off(self, channel: str) -> float:
        """Noise threshold after the floor: slip turns off below it (``C < Th``)."""
        return max(float(getattr(self, _channel(channel))), self.floor)

    def on(self, channel: str) -> float:
        """Biased threshold ``Th + S_bias * Th``: slip turns on at or above it."""
        return self.off(channel) * (1.0 + self.sbias)

    def on_array(self) -> np.ndarray:
        """float64[3] of :meth:`on` for raw, edge, corner (the kernels' layout)."""
        return np.array([self.on(c) for c in CHANNELS], dtype=np.float64)

    def off_array(self) -> np.ndarray:
        """float64[3] of :meth:`off` for raw, edge, corner."""
        return np.array([self.off(c) for c in CHANNELS], dtype=np.float64)

    def with_sbias(self, sbias: float) -> Thresholds:
        """The same noise maxima with another bias (the paper's "decreased sensitivity by 10 %")."""
        return replace(self, sbias=sbias)

    def to_json(self) -> dict:
        return {"raw": self.raw, "edge": self.edge, "corner": self.corner, "sbias": self.sbias,
                "floor": self.floor, "on": {c: self.on(c) for c in CHANNELS},
                "off": {c: self.off(c) for c in CHANNELS}}


def _channel(name: str) -> str:
    if name not in CHANNELS:
        raise ConfigError(f"unknown count {name!r}; expected one of {', '.join(CHANNELS)}")
    return name


class NoiseSampler:
    """Running maxima of the counts over sampling windows: the online form of :func:`calibrate`.

    Feed it the windows of the motion-free interval with :meth:`update` (in any chunks), then
    read :meth:`thresholds`. Start a new one (or :meth:`reset`) to recalibrate.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.n_windows = 0
        self._max = np.zeros(3, dtype=np.int64)

    def update(self, counts: WindowCounts) -> None:
        # every window stood for counts (a long silence is listed compactly; its windows
        # left out are empty, below any maximum)
        if len(counts):
            self._max = np.maximum(self._max, [counts.raw.max(), counts.edge.max(),
                                               counts.corner.max()])
        self.n_windows += counts.n_windows

    def thresholds(self, *, sbias: float = DEFAULT_SBIAS, floor: float = DEFAULT_FLOOR,
                   min_windows: int = MIN_SAMPLING_WINDOWS) -> Thresholds:
        """The thresholds of the windows seen so far; :class:`DetectionError` if too few."""
        if self.n_windows < min_windows:
            raise DetectionError(f"the sampling interval holds {self.n_windows} complete "
                                 f"window(s); at least {min_windows} are needed to sample the "
                                 "noise (lengthen the interval or shorten the window)")
        raw, edge, corner = (int(v) for v in self._max)
        return Thresholds(raw, edge, corner, sbias=sbias, floor=floor)


def calibrate(counts: WindowCounts, sbias: float = DEFAULT_SBIAS, floor: float = DEFAULT_FLOOR, *,
              t_start_us: int | None = None, t_end_us: int | None = None,
              min_windows: int = MIN_SAMPLING_WINDOWS) -> Thresholds:
    """Noise thresholds from the windows of a sampling interval (Algorithm 2, sampling stage).

    Parameters
    ----------
    counts:
        Window counts; with ``t_start_us``/``t_end_us`` only the windows lying entirely in
        ``[t_start_us, t_end_us)`` are used, otherwise all of them.
    sbias, floor:
        See :class:`Thresholds`.
    min_windows:
        Fewest windows accepted (default :data:`MIN_SAMPLING_WINDOWS`).

    Examples
    --------
    >>> from evslip.detection.windows import count_windows
    >>> import numpy as np
    >>> t = np.array([0, 1, 2, 700, 1200, 1300, 2100], dtype=np.int64)
    >>> w = count_windows(t, None, np.ones(7, dtype=np.int8), window_us=500, origin_us=0)
    >>> w.raw.tolist()
    [3, 1, 2, 0, 1]
    >>> calibrate(w).raw
    3.0
    """
    if t_start_us is not None or t_end_us is not None:
        lo = np.iinfo(np.int64).min if t_start_us is None else int(t_start_us)
        hi = np.iinfo(np.int64).max if t_end_us is None else int(t_end_us)
        counts = counts.within(lo, hi)
    sampler = NoiseSampler()
    sampler.update(counts)
    return sampler.thresholds(sbias=sbias, floor=floor, min_windows=min_windows)


# -- is the sampling interval quiet? -------------------------------------------------------------
#: A count is "far above" a reference when it exceeds ``QUIET_FACTOR * (reference + 1)``. For
#: Poisson noise the largest of thousands of windows stays within about 2x the 99th percentile
#: (mean >= 1; within p99 + 3 for sparse noise, mean << 1); 4x leaves room for the
#: overdispersion of real noise (flicker, a moving light) while a motion burst (tens to hundreds
#: of events in one window) stands out. The "+ 1" keeps a silent reference meaningful.
QUIET_FACTOR = 4.0
#: Fewest windows for a percentile that says something (0.5 ms windows: 50 ms).
MIN_QUIET_WINDOWS = 100


def sampling_warnings(sampling: WindowCounts, rest: WindowCounts | None = None) -> list[str]:
    """Why the sampling interval looks not quiet: warnings for the user, empty when it does.

    Two checks per count (raw, edge, corner), each against :data:`QUIET_FACTOR`:

    - a **burst inside** the interval: its largest window far above the interval's own 99th
      percentile (one window of motion sets the threshold, and the detector is blind to
      anything smaller);
    - **thresholds far above the rest** of the stream (``rest``, the windows after sampling,
      offline only): the interval's largest window far above the 90th percentile of the rest
      (the interval saw more than the noise of the recording: motion, or the light changing).

    Examples
    --------
    >>> from evslip.detection.windows import count_windows
    >>> t = np.arange(0, 200_000, 250, dtype=np.int64)       # 2 events per 0.5 ms window
    >>> burst = np.full(300, 150_100, dtype=np.int64)          # 300 events at once
    >>> tt = np.sort(np.concatenate([t, burst]))
    >>> w = count_windows(tt, None, np.ones(tt.size, np.int8), window_us=500, origin_us=0)
    >>> sampling_warnings(w)[0][:44]
    'the sampling interval holds a burst: 302 raw'
    >>> sampling_warnings(count_windows(t, None, np.ones(t.size, np.int8), window_us=500,
    ...                                 origin_us=0))
    []
    """
    out: list[str] = []
    if len(sampling) == 0:
        return out
    # percentiles over every window stood for (those a long silence leaves out are zeros)
    for c in CHANNELS:
        x = getattr(sampling, c)
        peak = int(x.max())
        if peak == 0:
            continue
        if sampling.n_windows >= MIN_QUIET_WINDOWS:
            p99 = sampling.percentile(c, 99)
            if peak > QUIET_FACTOR * (p99 + 1):
                t = int(sampling.start_us[int(np.argmax(x))])
                out.append(f"the sampling interval holds a burst: {peak} {c} events in the "
                           f"window at {t} us, {peak / (p99 + 1):.0f}x (its 99th percentile "
                           f"{p99:g} + 1); the {c} threshold is set by it (motion during "
                           "sampling?)")
        if rest is not None and rest.n_windows >= MIN_QUIET_WINDOWS:
            p90 = rest.percentile(c, 90)
            if peak > QUIET_FACTOR * (p90 + 1):
                out.append(f"the sampled {c} threshold ({peak} events per window) is "
                           f"{peak / (p90 + 1):.0f}x (the 90th percentile {p90:g} + 1) of the "
                           "windows after sampling: the sampling interval was not quiet, and "
                           "slips smaller than it will be missed")
    return out
