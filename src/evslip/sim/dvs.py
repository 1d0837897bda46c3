"""DVS pixel model: luminance frames in, DAVIS 240C events out.

The model follows v2e (Hu, Liu, Delbruck, "v2e: From Video Frames to Realistic DVS Events",
CVPR workshops 2021; reference code ``SensorsINI/v2e``, ``v2ecore/emulator.py``) pixel by
pixel, in physical units, and event-driven so that a static pixel costs nothing:

1. **Log intensity with a linear segment near zero.** ``x = ln I`` for ``I >= knee`` and its
   tangent ``ln knee + (I - knee) / knee`` below (v2e uses ``I ln(knee) / knee``, which depends
   on the 8-bit DN scale; the tangent is C1 and unit-free). ``I`` is the luminance proxy
   ``reflectance * irradiance`` in lux.
2. **Photoreceptor low-pass, intensity dependent.** First order, cut-off
   ``cutoff_hz * inten01`` with v2e's normalised intensity
   ``inten01 = (I + knee) / (white + knee)`` (at most 1): bright pixels are fast, dark pixels
   slow. Between two frames the input is a linear ramp of ``x``; the filter is integrated
   exactly for that ramp (v2e takes one Euler step, clamped) and interpolated linearly
   inside the step.
3. **Change detector.** Per-pixel ON/OFF thresholds ``N(pos_threshold, sigma)``,
   ``N(neg_threshold, sigma)`` clipped at ``min_threshold``. When ``lp - base`` reaches
   ``+th_on`` (``-th_off``) an ON (OFF) event fires *at the interpolated crossing time* and
   ``base`` moves by the threshold, so a change of ``k`` thresholds inside one frame gives
   ``k`` events spread over the frame interval at the times the ramp crosses each level.
4. **Refractory period.** After any event the detector is held in reset for
   ``refractory_period_us``; it follows the photoreceptor meanwhile and cannot fire, so
   changes during the refractory period are lost, as in the circuit (v2e instead keeps the
   unreported change and fires it later).
5. **Leak events.** ``base`` drifts down at ``leak_rate_hz * th_on`` per second (v2e), times
   a per-pixel log-normal factor of ``noise_rate_cov_decades`` decades, times
   ``1 + leak_jitter_fraction * N(0,1)`` redrawn after every event of the pixel; the pixel
   starts at a random phase of its leak cycle (stationary state) and leak events are ON.
6. **Shot noise, growing in the dark.** A Poisson process per pixel of rate
   ``shot_noise_rate_hz * (1 + (shot_noise_bright_factor - 1) * inten01)`` (v2e: the full
   rate in the dark, a quarter of it at white), split ON/OFF in proportion to
   ``nominal / actual`` threshold as in v2e. A shot event resets the pixel like any event.
7. **Hot pixels.** ``hot_pixel_fraction`` of the pixels fire Poisson events of one fixed
   polarity at ``hot_pixel_rate_hz``.
8. **Timestamp jitter.** Every event is reported ``|N(0, timestamp_jitter_us)|`` after it
   fired (a delay: a pixel cannot report before it fires).
9. **Readout bandwidth.** Events leave through one arbiter/readout serving at most
   ``max_event_rate_eps`` events per second (DAVIS240C: 12 Meps), first come first served:
   a busy readout *delays* events, and the timestamp is the readout time (the DAVIS
   timestamps events when they are read); an event that would wait longer than
   ``readout_max_delay_us`` is *dropped* (the readout FIFO overflows).

Event-driven evaluation (speed, not physics): a pixel is updated only when its input left a
band of ``input_tolerance_log`` (log units) around the line it is expected to follow (its
last ramp, extrapolated, on the log branch), or when an event may be due: a noise event
(drawn from its distribution at the pixel's own pace, exponential targets, never frame by
frame), the end of its refractory period, or a threshold its photoreceptor could reach (a
first-order low-pass stays in the hull of its output and its input band, so this bound is
exact). Skipped stretches are integrated at the next update as one ramp of the input. A
static scene costs almost nothing and a smoothly drifting light (the moving LED) is updated
near its thresholds only.

Determinism: all random quantities come from ``np.random.default_rng(seed)`` (mismatch) and
from per-pixel SplitMix64 streams seeded from it (noise); the same seed and the same frames
give byte-identical events.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from evslip.core.dtype import EVENT_DTYPE
from evslip.core.geometry import DAVIS240C, SensorGeometry
from evslip.errors import ConfigError, SimulationError
from evslip.sim import _dvs_kernels as k

__all__ = ["DvsParams", "DVS_PRESETS", "DvsPixelModel", "get_dvs_params"]


@dataclass(frozen=True)
class DvsParams:
    """Parameters of the DVS pixel model (defaults: the ``davis240c`` preset).

    Sources: [v2e] Hu, Liu, Delbruck 2021 and ``SensorsINI/v2e`` (``v2e_args.py`` defaults,
    ``EventEmulator.set_dvs_params`` 'clean' / 'noisy'); [DS] iniVation DAVIS240 datasheet;
    [L08] Lichtsteiner, Posch, Delbruck, IEEE JSSC 43(2), 2008; [B14] Brandli et al., IEEE
    JSSC 49(10), 2014; [ND17] Nozaki, Delbruck, IEEE TED 64(8), 2017.

    Parameters
    ----------
    pos_threshold, neg_threshold:
        Nominal ON / OFF temporal-contrast thresholds in ln units: 0.2 [v2e default; the
        paper quotes 15-50 % contrast set by biases, L08 ~15 %].
    threshold_sigma:
        Pixel-to-pixel threshold mismatch (1 sigma, ln units): 0.03 [v2e default; L08 reports
        2.1 % contrast mismatch, B14 3.5 %].
    min_threshold:
        Lower clip of a pixel's threshold: 0.01 [v2e].
    cutoff_hz:
        Photoreceptor 3 dB bandwidth at white (``inten01 = 1``); 0 = infinitely fast:
        300 Hz [v2e default, citing L08].
    white_lux:
        Luminance proxy (lux) that plays v2e's white (255 DN): 250 lux, a white card
        (reflectance 0.9) under the default 300 lux room light behind the 92 % plate.
    linlog_knee_lux:
        End of the linear segment; ``None`` = ``white_lux * 20 / 255`` [v2e: 20 DN of 255].
    leak_rate_hz:
        Nominal leak-event rate per pixel: 0.01 Hz [v2e default, "typical for normal
        illumination levels with DAVIS cameras", ND17].
    leak_jitter_fraction:
        Relative spread of each leak interval: 0.1 [v2e].
    noise_rate_cov_decades:
        Log-normal pixel-to-pixel spread of the leak rate, in decades: 0.1 [v2e].
    shot_noise_rate_hz:
        Shot-noise rate (ON + OFF) per pixel in the dark: 0.001 Hz [v2e default, "good
        lighting"].
    shot_noise_bright_factor:
        Shot-noise rate at white relative to the dark: 0.25 [v2e SHOT_NOISE_INTEN_FACTOR].
    refractory_period_us:
        Refractory period after each event: 500 us [v2e default].
    hot_pixel_fraction, hot_pixel_rate_hz:
        Share of hot pixels and their rate: 1e-4 (4 of 43200 pixels) at 100 Hz. No datasheet
        figure exists; this is an assumption of the order seen on DAVIS240C sensors (the
        reason jAER ships a hot-pixel filter).
    timestamp_jitter_us:
        Scale of the report delay: 3 us, the order of the DAVIS240 minimum latency [B14:
        3 us; DS: 12 us]; L08 shows jitter a fraction of the latency in bright light.
    max_event_rate_eps:
        Readout bandwidth: 12e6 events/s [DS].
    readout_max_delay_us:
        Longest wait in the readout before an event is dropped: 1000 us (assumption: the
        order of the readout FIFO at 12 Meps).
    input_tolerance_log, settle_tolerance_log:
        Numerical tolerances of the event-driven evaluation (ln units): 0.002 (1 % of a
        threshold) and 1e-4. Not sensor parameters.
    """

    pos_threshold: float = 0.2
    neg_threshold: float = 0.2
    threshold_sigma: float = 0.03
    min_threshold: float = 0.01
    cutoff_hz: float = 300.0
    white_lux: float = 250.0
    linlog_knee_lux: float | None = None
    leak_rate_hz: float = 0.01
    leak_jitter_fraction: float = 0.1
    noise_rate_cov_decades: float = 0.1
    shot_noise_rate_hz: float = 0.001
    shot_noise_bright_factor: float = 0.25
    refractory_period_us: float = 500.0
    hot_pixel_fraction: float = 1e-4
    hot_pixel_rate_hz: float = 100.0
    timestamp_jitter_us: float = 3.0
    max_event_rate_eps: float = 12e6
    readout_max_delay_us: float = 1000.0
    input_tolerance_log: float = 0.002
    settle_tolerance_log: float = 1e-4

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name == "linlog_knee_lux":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"DvsParams.{f.name} must be a number, got {value!r}")
            if math.isnan(value) or value < 0:
                raise ConfigError(f"DvsParams.{f.name} must be >= 0, got {value!r}")
        for name in ("pos_threshold", "neg_threshold", "min_threshold", "white_lux",
                     "max_event_rate_eps", "settle_tolerance_log"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"DvsParams.{name} must be > 0")
        if self.linlog_knee_lux is not None and not self.linlog_knee_lux > 0:
            raise ConfigError("DvsParams.linlog_knee_lux must be > 0 (or None)")
        if self.hot_pixel_fraction > 1:
            raise ConfigError("DvsParams.hot_pixel_fraction must lie in [0, 1]")
        if self.hot_pixel_fraction > 0 and not self.hot_pixel_rate_hz > 0:
            raise ConfigError("hot pixels need hot_pixel_rate_hz > 0")
        for name in ("cutoff_hz", "leak_rate_hz", "shot_noise_rate_hz", "hot_pixel_rate_hz",
                     "refractory_period_us", "timestamp_jitter_us"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"DvsParams.{name} must be finite")

    @property
    def knee_lux(self) -> float:
        """The linear-segment knee actually used."""
        if self.linlog_knee_lux is None:
            return self.white_lux * 20.0 / 255.0
        return float(self.linlog_knee_lux)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: Named parameter sets. ``clean``: v2e's 'clean' (ideal pixel: 0.02 mismatch, no noise,
#: infinite bandwidth, no refractory period or jitter). ``davis240c``: v2e's defaults with the
#: DAVIS240C readout, a few hot pixels and latency jitter. ``noisy``: v2e's 'noisy' (0.05
#: mismatch, 30 Hz photoreceptor, 0.1 Hz leak, 5 Hz shot noise) with ten times the hot pixels
#: and a dim-light jitter of 100 us (assumptions).
DVS_PRESETS: dict[str, DvsParams] = {
    "clean": DvsParams(threshold_sigma=0.02, cutoff_hz=0.0, leak_rate_hz=0.0,
                       leak_jitter_fraction=0.0, noise_rate_cov_decades=0.0,
                       shot_noise_rate_hz=0.0, refractory_period_us=0.0,
                       hot_pixel_fraction=0.0, timestamp_jitter_us=0.0),
    "davis240c": DvsParams(),
    "noisy": DvsParams(threshold_sigma=0.05, cutoff_hz=30.0, leak_rate_hz=0.1,
                       shot_noise_rate_hz=5.0, hot_pixel_fraction=1e-3,
                       timestamp_jitter_us=100.0),
}


def get_dvs_params(params: DvsParams | str | None = None, **overrides) -> DvsParams:
    """A :class:`DvsParams` from an instance, a preset name or ``None`` (``davis240c``)."""
    if params is None:
        params = "davis240c"
    if isinstance(params, str):
        if params not in DVS_PRESETS:
            raise ConfigError(f"unknown DVS preset {params!r}; choose one of "
                              f"{', '.join(DVS_PRESETS)}")
        params = DVS_PRESETS[params]
    if not isinstance(params, DvsParams):
        raise ConfigError(f"expected DvsParams or a preset name, got {type(params).__name__}")
    return replace(params, **overrides) if overrides else params


def param_vector(params: DvsParams) -> np.ndarray:
    """The parameter vector the kernels read (indices ``P_*`` of ``_dvs_kernels``)."""
    par = np.zeros(k.NP, dtype=np.float64)
    par[k.P_KNEE] = params.knee_lux
    par[k.P_WHITE] = params.white_lux
    par[k.P_CUTOFF_HZ] = params.cutoff_hz
    par[k.P_TH_NOM_ON] = params.pos_threshold
    par[k.P_TH_NOM_OFF] = params.neg_threshold
    par[k.P_SHOT_PER_US] = params.shot_noise_rate_hz * 1e-6
    par[k.P_SHOT_BRIGHT] = params.shot_noise_bright_factor
    par[k.P_HOT_PER_US] = params.hot_pixel_rate_hz * 1e-6
    par[k.P_REFRACTORY_US] = params.refractory_period_us
    par[k.P_JITTER_US] = params.timestamp_jitter_us
    par[k.P_LEAK_JITTER] = params.leak_jitter_fraction
    par[k.P_TOL] = params.input_tolerance_log
    par[k.P_SETTLE] = params.settle_tolerance_log
    return par


class DvsPixelModel:
    """The pixel array of a DVS, fed with luminance frames, holding its state across calls.

    Parameters
    ----------
    params:
        :class:`DvsParams` or a preset name (``"clean"``, ``"davis240c"``, ``"noisy"``).
    geometry:
        Sensor size (default DAVIS 240C).
    seed:
        Seed of the mismatch and noise; the same seed and frames give the same events.

    Examples
    --------
    >>> import numpy as np
    >>> from evslip.core import SensorGeometry
    >>> dvs = DvsPixelModel("clean", SensorGeometry(32, 24), seed=1)
    >>> frame = np.full((24, 32), 100.0, dtype=np.float32)
    >>> len(dvs.process(frame, 0))                    # the first frame only initialises
    0
    >>> ev = dvs.process(frame * np.float32(np.exp(0.5)), 1000)  # +0.5 ln = 2.5 thresholds
    >>> int(ev["p"].min()), round(len(ev) / (32 * 24), 1)   # ON events, about 2 per pixel
    (1, 2.0)
    """

    def __init__(self, params: DvsParams | str | None = None,
                 geometry: SensorGeometry = DAVIS240C, seed: int = 0) -> None:
        self.params = get_dvs_params(params)
        if not isinstance(geometry, SensorGeometry):
            raise ConfigError("DvsPixelModel.geometry must be a SensorGeometry")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        self.geometry = geometry
        self.seed = int(seed)
        self._par = param_vector(self.params)
        self.reset()

    # -- state ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the state right after construction (same mismatch, same noise draws)."""
        p = self.params
        n = self.geometry.num_pixels
        rng = np.random.default_rng(self.seed)
        # draw every array whatever the parameters, so switching one noise source off
        # leaves the others' draws unchanged
        th_on = np.maximum(rng.normal(p.pos_threshold, p.threshold_sigma, n), p.min_threshold)
        th_off = np.maximum(rng.normal(p.neg_threshold, p.threshold_sigma, n), p.min_threshold)
        fpn = 10.0 ** (p.noise_rate_cov_decades * rng.standard_normal(n))
        leak_phase = rng.uniform(0.0, 1.0, n)
        shot_e = rng.exponential(1.0, n)
        hot_order = rng.permutation(n)
        hot_pol = rng.integers(0, 2, n).astype(np.int8)
        hot_first = rng.exponential(1.0, n)
        seeds = rng.integers(0, np.iinfo(np.uint64).max, size=n, dtype=np.uint64, endpoint=True)

        # the kernels take the pixel-major (N, NF) array; this (NF, N) view names fields
        st_f = np.zeros((n, k.NF), dtype=np.float64).T
        st_i = np.zeros((k.NI, n), dtype=np.int8)
        st_f[k.F_TH_ON] = th_on
        st_f[k.F_TH_OFF] = th_off
        st_f[k.F_LEAK0] = p.leak_rate_hz * 1e-6 * fpn * th_on
        st_f[k.F_SHOT_E] = shot_e
        st_f[k.F_HOT_NEXT] = np.inf
        n_hot = int(round(p.hot_pixel_fraction * n))
        self.hot_pixels = np.sort(hot_order[:n_hot])
        if n_hot:
            st_f[k.F_HOT_NEXT, self.hot_pixels] = (hot_first[self.hot_pixels]
                                                   / (p.hot_pixel_rate_hz * 1e-6))
        st_i[k.I_HOT_POL] = hot_pol
        self._leak_phase = leak_phase if p.leak_rate_hz > 0 else np.zeros(n)
        self._st_f = st_f
        self._scan = np.zeros((k.NS, n), dtype=np.float64)
        self._st_i = st_i
        self._rng = seeds
        self._row_wake = np.full(self.geometry.height, -np.inf)
        self._todo = np.empty(n, dtype=np.int64)
        self._no_runs = (np.zeros(self.geometry.height + 1, dtype=np.int64),
                         np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        self._t_prev: int | None = None
        cap = 1 << 14
        self._buf = (np.empty(cap), np.empty(cap, np.int64), np.empty(cap, np.int8),
                     np.empty(cap, np.int8))
        # events that fired but whose (jittered) report time is still in the future
        self._held_t = np.empty(0)
        self._held_i = np.empty(0, np.int64)
        self._held_p = np.empty(0, np.int8)
        # events already served by the readout, to be reported at a later t_us
        self._queued_t = np.empty(0)
        self._queued_i = np.empty(0, np.int64)
        self._queued_p = np.empty(0, np.int8)
        self._t_free = -np.inf
        self.stats = {"signal": 0, "shot": 0, "hot": 0, "dropped_readout": 0, "emitted": 0,
                      "max_readout_delay_us": 0.0}

    @property
    def thresholds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel ON and OFF thresholds, (H, W) each (copies)."""
        shape = self.geometry.shape
        return (self._st_f[k.F_TH_ON].reshape(shape).copy(),
                self._st_f[k.F_TH_OFF].reshape(shape).copy())

    @property
    def t_us(self) -> int | None:
        """Time of the last processed frame (``None`` before the first)."""
        return self._t_prev

    # -- processing -----------------------------------------------------------------------
    def process(self, luminance: np.ndarray, t_us: int, *,
                dirty: tuple[int, int, int, int] | None = None,
                read_due: bool = False, dirty_runs=None) -> np.ndarray:
        """Feed the frame seen at ``t_us``; return the events reported in ``(t_prev, t_us]``.

        Parameters
        ----------
        luminance:
            ``(H, W)`` array of ``reflectance * irradiance`` (lux), >= 0 and finite.
        t_us:
            Frame time (integer microseconds), strictly increasing from call to call.
        dirty:
            ``(y0, y1, x0, x1)``: only this half-open box may differ from the previous frame
            (e.g. :attr:`evslip.sim.marker.MarkerRenderer.dirty_bbox` under steady light);
            pixels outside keep their previous input. ``None``: the whole frame is read.
        read_due:
            With ``dirty``: pixels outside the box that are due for an update anyway (a
            noise event, near a threshold) read their luminance from this frame instead of
            keeping their previous input; the others are read at a later frame and their
            input is integrated as one ramp. For a frame that is valid everywhere but
            changed only smoothly outside the box (a moving light between full frames).
        dirty_runs:
            ``(row_ptr, x0, x1)`` (int64 arrays), instead of a box: only these runs may
            differ from the previous frame - row ``y`` holds ``[x0[j], x1[j])`` for ``j`` in
            ``row_ptr[y]:row_ptr[y + 1]``, sorted and disjoint (e.g.
            :attr:`evslip.sim.marker.MarkerRenderer.dirty_runs`, the pixels along a marker's
            edges after a sub-pixel move). ``read_due`` applies to the pixels outside them.

        Returns
        -------
        Structured array of :data:`evslip.core.EVENT_DTYPE`, sorted by ``t``.
        """
        shape = self.geometry.shape
        if not isinstance(luminance, np.ndarray) or luminance.shape != shape:
            got = getattr(luminance, "shape", type(luminance).__name__)
            raise SimulationError(f"luminance must be an array of shape {shape}, got {got}")
        if isinstance(t_us, bool) or not isinstance(t_us, (int, np.integer)):
            raise SimulationError(f"t_us must be an integer (microseconds), got {t_us!r}")
        t_us = int(t_us)
        if self._t_prev is not None and t_us <= self._t_prev:
            raise SimulationError(f"frame time {t_us} us is not after the previous frame "
                                  f"({self._t_prev} us)")
        if dirty is None:
            y0, y1, x0, x1 = 0, shape[0], 0, shape[1]
        else:
            try:
                y0, y1, x0, x1 = (int(v) for v in dirty)
            except (TypeError, ValueError):
                raise SimulationError(f"dirty must be (y0, y1, x0, x1), got {dirty!r}") from None
            y0, y1 = max(y0, 0), min(y1, shape[0])
            x0, x1 = max(x0, 0), min(x1, shape[1])
        lum = np.ascontiguousarray(luminance, dtype=np.float32)
        if y1 <= y0 or x1 <= x0:
            y0 = y1 = x0 = x1 = 0
        if dirty_runs is None:
            row_ptr, run_x0, run_x1 = self._no_runs
        else:
            row_ptr, run_x0, run_x1 = self._check_runs(dirty_runs)
        if self._t_prev is None:
            if (dirty is not None and (y0, y1, x0, x1) != (0, shape[0], 0, shape[1])
                    or dirty_runs is not None):
                raise SimulationError("the first frame must be complete (dirty=None)")
            if not (lum.min() >= 0 and np.isfinite(lum.max())):
                raise SimulationError("luminance must be finite and >= 0 (lux)")
            k.init_pixels(lum, float(t_us), self._st_f.T, self._scan, self._st_i, self._par,
                          self._leak_phase)
            self._t_prev = t_us
            return np.empty(0, dtype=EVENT_DTYPE)
        out_t, out_i, out_p, out_s, n = k.step_frame(
            lum, float(self._t_prev), float(t_us), y0, y1, x0, x1, bool(read_due),
            dirty_runs is not None, row_ptr, run_x0, run_x1, self._st_f.T, self._scan,
            self._st_i, self._rng, self._par, self._row_wake, self._todo, *self._buf)
        self._buf = (out_t, out_i, out_p, out_s)
        if n < 0:
            y, x = divmod(-1 - n, shape[1])
            raise SimulationError(f"luminance must be finite and >= 0 (lux); pixel (x={x}, "
                                  f"y={y}) holds {float(lum[y, x])!r}")
        if n == 0 and not self._held_t.size and not self._queued_t.size:
            self._t_prev = t_us
            return np.empty(0, dtype=EVENT_DTYPE)
        if n:
            src = out_s[:n]
            self.stats["signal"] += int(np.count_nonzero(src == k.SRC_SIGNAL))
            self.stats["shot"] += int(np.count_nonzero(src == k.SRC_SHOT))
            self.stats["hot"] += int(np.count_nonzero(src == k.SRC_HOT))
        events = self._readout(out_t[:n].copy(), out_i[:n].copy(), out_p[:n].copy(), t_us)
        self._t_prev = t_us
        return events

    def _check_runs(self, runs):
        try:
            row_ptr, x0, x1 = runs
        except (TypeError, ValueError):
            raise SimulationError("dirty_runs must be (row_ptr, x0, x1)") from None
        h, w = self.geometry.shape
        ok = all(isinstance(a, np.ndarray) and a.dtype == np.int64 and a.ndim == 1
                 for a in (row_ptr, x0, x1))
        if not ok or row_ptr.shape[0] != h + 1 or x0.shape != x1.shape:
            raise SimulationError("dirty_runs must be int64 arrays: row_ptr (H + 1,), x0 and "
                                  "x1 of equal length")
        if not k.runs_valid(row_ptr, x0, x1, w):
            raise SimulationError("dirty_runs: row_ptr must rise from 0 to at most len(x0); "
                                  f"the runs of a row must be sorted, disjoint, in [0, {w}]")
        return row_ptr, x0, x1

    def _readout(self, new_t, new_i, new_p, t_us: int) -> np.ndarray:
        """Jitter hold, bandwidth-limited readout and integer timestamps."""
        if self._held_t.size:
            all_t = np.concatenate([self._held_t, new_t])
            all_i = np.concatenate([self._held_i, new_i])
            all_p = np.concatenate([self._held_p, new_p])
        else:
            all_t, all_i, all_p = new_t, new_i, new_p
        if self.params.timestamp_jitter_us > 0 or self._held_t.size:
            arrived = all_t <= t_us
            late = ~arrived
            self._held_t = all_t[late]
            self._held_i = all_i[late]
            self._held_p = all_p[late]
            all_t, all_i, all_p = all_t[arrived], all_i[arrived], all_p[arrived]
        order = np.argsort(all_t, kind="stable")
        a_t, a_i, a_p = all_t[order], all_i[order], all_p[order]
        t_out = np.empty_like(a_t)
        keep = np.empty(a_t.shape[0], dtype=np.bool_)
        period = 1e6 / self.params.max_event_rate_eps
        self._t_free = k.serve_readout(a_t, self._t_free, period,
                                       self.params.readout_max_delay_us, t_out, keep)
        if a_t.size:
            dropped = int(a_t.size - np.count_nonzero(keep))
            if dropped:
                self.stats["dropped_readout"] += dropped
                t_out, a_i, a_p, a_t = t_out[keep], a_i[keep], a_p[keep], a_t[keep]
            if t_out.size:
                delay = float(np.max(t_out - a_t))
                if delay > self.stats["max_readout_delay_us"]:
                    self.stats["max_readout_delay_us"] = delay
        if self._queued_t.size:
            t_out = np.concatenate([self._queued_t, t_out])
            a_i = np.concatenate([self._queued_i, a_i])
            a_p = np.concatenate([self._queued_p, a_p])
        stamps = np.ceil(t_out)
        split = int(np.searchsorted(stamps, t_us, side="right"))
        self._queued_t, self._queued_i, self._queued_p = t_out[split:], a_i[split:], a_p[split:]
        events = np.empty(split, dtype=EVENT_DTYPE)
        if split:
            width = self.geometry.width
            ts = stamps[:split].astype(np.int64)
            np.maximum(ts, self._t_prev + 1, out=ts)
            events["t"] = ts
            idx = a_i[:split]
            events["x"] = idx % width
            events["y"] = idx // width
            events["p"] = a_p[:split]
            self.stats["emitted"] += split
        return events

    def pending(self) -> int:
        """Events fired but not yet reported (jitter delay or readout queue)."""
        return int(self._held_t.size + self._queued_t.size)
