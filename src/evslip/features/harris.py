"""Spatially adaptive e-Harris on the Surface of Active Events (Mueggler et al., BMVC 2017).

For each event, the patch is the ``queue_size`` most recent distinct pixels that fired with the
event's polarity inside the ``patch_size`` x ``patch_size`` window centred on it (the event's own
pixel included), binarised; the Harris score of that binary patch classifies the event.
Reference: ``rpg_corner_events`` (``harris_detector.cpp``, ``distinct_queue.cpp``,
``fixed_distinct_queue.cpp``). The paper (Algorithm 1 and its Sec. "Spatially Adaptive
e-Harris") keeps the method and changes the parameters: N = 20, 9 x 9, C_th = 10, E_th = -0.01.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from evslip.core import DAVIS240C, SensorGeometry
from evslip.errors import ConfigError
from evslip.features.base import FeatureDetector
from evslip.features.layout import FIELD_BIAS, GUESS_CELL_SHIFT, NEVER

#: Binomial smoothing and derivative taps of the 5x5 Sobel kernel (outer product, max 12).
SOBEL_SMOOTH = np.array([1, 4, 6, 4, 1], dtype=np.int64)
SOBEL_DERIV = np.array([1, 2, 0, -2, -1], dtype=np.int64)


@dataclass(frozen=True)
class HarrisConfig:
    """Parameters of e-Harris.

    Attributes
    ----------
    queue_size:
        N, the number of most recent distinct pixels that make the binary patch
        (reference ``queue_size_ = 25``; paper N = 20). No score until the window holds N.
    patch_size:
        L, side of the square window in pixels, odd, 5..15 (reference ``2 * window_size_ + 1 =
        9``; paper 9 x 9). The 5x5 Sobel gives (L-4) x (L-4) gradients. At most 11: the
        kernel packs a row of L-4 gradients into one 64-bit word.
    harris_k:
        k of ``det - k trace^2`` (reference 0.04).
    gaussian_sigma:
        Sigma in pixels of the (L-4) x (L-4) Gaussian weighting the gradient products,
        normalised to sum 1 (reference 1).
    corner_threshold:
        Corner if score > this (reference ``harris_threshold_ = 8``; paper C_th = 10).
    edge_threshold:
        Edge if score < this (paper E_th = -0.01); ``None``: no edge class (the reference).

    Examples
    --------
    >>> HARRIS_PRESETS["paper"].queue_size, HARRIS_PRESETS["rpg"].edge_threshold
    (20, None)
    """

    queue_size: int = 20
    patch_size: int = 9
    harris_k: float = 0.04
    gaussian_sigma: float = 1.0
    corner_threshold: float = 10.0
    edge_threshold: float | None = -0.01

    def __post_init__(self) -> None:
        L = self.patch_size
        if not isinstance(L, (int, np.integer)) or isinstance(L, bool) or L % 2 == 0 \
                or not 5 <= L <= 11:
            raise ConfigError(f"patch_size must be an odd integer in 5..11, got {L!r}")
        N = self.queue_size
        if not isinstance(N, (int, np.integer)) or isinstance(N, bool) or not 1 <= N <= L * L:
            raise ConfigError(f"queue_size must be an integer in 1..{L * L}, got {N!r}")
        for name in ("harris_k", "gaussian_sigma", "corner_threshold"):
            if not math.isfinite(float(getattr(self, name))):
                raise ConfigError(f"{name} must be finite, got {getattr(self, name)!r}")
        if self.gaussian_sigma <= 0:
            raise ConfigError(f"gaussian_sigma must be > 0, got {self.gaussian_sigma!r}")
        if self.edge_threshold is not None:
            if not math.isfinite(float(self.edge_threshold)):
                raise ConfigError(f"edge_threshold must be finite or None, got "
                                  f"{self.edge_threshold!r}")
            if self.edge_threshold > self.corner_threshold:
                raise ConfigError("edge_threshold must not exceed corner_threshold "
                                  f"({self.edge_threshold} > {self.corner_threshold})")

    @property
    def radius(self) -> int:
        """Half the window side: the reference's ``window_size_`` (4 for 9 x 9)."""
        return (self.patch_size - 1) // 2


#: ``rpg``: rpg_corner_events exactly (N 25, 9x9, k 0.04, corner > 8, no edge class).
#: ``paper``: the paper's choice (N 20, 9x9, corner > C_th = 10, edge < E_th = -0.01).
HARRIS_PRESETS: dict[str, HarrisConfig] = {
    "rpg": HarrisConfig(queue_size=25, corner_threshold=8.0, edge_threshold=None),
    "paper": HarrisConfig(queue_size=20, corner_threshold=10.0, edge_threshold=-0.01),
}
HARRIS_PRESETS["reference"] = HARRIS_PRESETS["rpg"]


def gaussian_weights(size: int, sigma: float) -> np.ndarray:
    """``size`` x ``size`` Gaussian of ``sigma`` pixels, centred, normalised to sum 1."""
    half = size // 2
    r = np.arange(-half, half + 1, dtype=np.float64)
    g = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2.0 * sigma * sigma))
    return g / g.sum()


def row_tables(patch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Valid 5-tap correlations of every binary row: ``smooth[mask, v]``, ``deriv[mask, v]``.

    Bit ``q`` of ``mask`` is column ``q`` of the row; entry ``v`` is the correlation at output
    column ``v`` (taps over columns ``v..v+4``), for the smoothing [1,4,6,4,1] and derivative
    [1,2,0,-2,-1] taps.
    """
    masks = np.arange(1 << patch_size, dtype=np.int64)
    bits = (masks[:, None] >> np.arange(patch_size)) & 1
    windows = np.lib.stride_tricks.sliding_window_view(bits, 5, axis=1)
    return windows @ SOBEL_SMOOTH, windows @ SOBEL_DERIV


def packed_row_tables(patch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`row_tables` packed into 8-bit fields of one int64 per mask (field ``v`` at bit
    ``8 v``): the smoothing as is (0..16), the derivative + ``FIELD_BIAS / 16`` (2..14), so that
    the kernel's vertical passes leave every field in 0..255 (see ``docs/features.md``)."""
    smooth, deriv = row_tables(patch_size)
    shifts = 8 * np.arange(smooth.shape[1], dtype=np.int64)
    packed_smooth = (smooth << shifts).sum(axis=1)
    packed_deriv = ((deriv + FIELD_BIAS // 16) << shifts).sum(axis=1)
    return np.ascontiguousarray(packed_smooth), np.ascontiguousarray(packed_deriv)


class HarrisDetector(FeatureDetector):
    """e-Harris, one SAE per polarity. See :class:`HarrisConfig` and ``docs/features.md``.

    Examples
    --------
    >>> from evslip.core import make_events
    >>> det = HarrisDetector(HARRIS_PRESETS["paper"])
    >>> labels, scores = det.process(make_events([1, 2], [50, 51], [60, 60], [1, 1]))
    >>> labels.tolist(), bool(np.isnan(scores).all())   # queue not full yet: no score
    ([0, 0], True)
    """

    name = "harris"
    config_type = HarrisConfig
    default_config = HARRIS_PRESETS["paper"]
    has_score = True
    emits_edges = True

    def __init__(self, config: HarrisConfig | None = None,
                 geometry: SensorGeometry = DAVIS240C, *, threads: int = 1,
                 spin_us: float = 2000.0) -> None:
        if (isinstance(threads, bool) or not isinstance(threads, (int, np.integer))
                or threads not in (1, 2)):
            raise ConfigError(f"threads must be 1 or 2, got {threads!r}")
        if not (isinstance(spin_us, (int, float)) and not isinstance(spin_us, bool)
                and math.isfinite(spin_us)
                and 0 < spin_us <= 1e6):
            raise ConfigError(f"spin_us must be in (0, 1e6], got {spin_us!r}")
        #: 1, or 2: the caller and a worker thread share the labelling of each chunk
        #: (:mod:`evslip.features.threads`); same labels and scores.
        self.threads = int(threads)
        #: With 2 threads: how long the worker spins for the next chunk before it sleeps.
        self.spin_us = float(spin_us)
        self._worker = None
        super().__init__(config, geometry)
        config = self._config
        self._smooth, self._deriv = packed_row_tables(config.patch_size)
        self._gauss = gaussian_weights(config.patch_size - 4, config.gaussian_sigma)
        self.emits_edges = config.edge_threshold is not None

    def _new_state(self) -> dict[str, np.ndarray]:
        r = self._config.radius
        h, w = self._geometry.shape
        state = {
            # arrival order of the newest event per pixel and polarity, padded by r
            "arrival": np.full((2, h + 2 * r, w + 2 * r), NEVER, dtype=np.int64),
            "counter": np.zeros(2, dtype=np.int64),  # next arrival number per polarity
            # last age threshold per polarity and 8 x 8 cell: a search start only
            "guess": np.zeros((2, (h >> GUESS_CELL_SHIFT) + 1, (w >> GUESS_CELL_SHIFT) + 1),
                              dtype=np.int64),
        }
        if self.threads == 2:  # the worker thread's copy (its labels come from it)
            state.update({f"{k}_1": v.copy() for k, v in state.items()})
        return state

    def _bind(self):
        from evslip.features._kernels import harris_kernel

        cfg = self._config
        has_edge = cfg.edge_threshold is not None
        st = self.state
        params = (cfg.queue_size, cfg.radius, self._geometry.width, self._geometry.height,
                  self._smooth, self._deriv, self._gauss, float(cfg.harris_k),
                  float(cfg.corner_threshold),
                  float(cfg.edge_threshold) if has_edge else 0.0, has_edge)
        args = (st["arrival"], st["counter"], st["guess"]) + params
        if self.threads == 1:
            def run(events, t_prev, labels, scores):
                return harris_kernel(events, t_prev, *args, labels, scores)

            return run
        from evslip.features.threads import HarrisWorker

        self.close()  # a worker bound to a previous state
        worker = HarrisWorker(args, (st["arrival_1"], st["counter_1"], st["guess_1"]) + params,
                              self._geometry.width, self._geometry.height, self.spin_us)
        self._worker = worker
        return worker.process

    def reset(self) -> None:
        self.close()  # (a worker bound to the old state would spin on for nothing)
        super().reset()

    def start(self) -> None:
        """With 2 threads: start the worker thread now and wait until it spins, waiting for
        chunks (its kernel loads first: a few ms, a few s if it compiles) rather than on the
        first chunk. Nothing with 1."""
        if self.threads == 2:
            self._ensure_bound()
            self._worker.start(wait_s=120.0)

    def close(self) -> None:
        """Stop the worker thread, if any (a later chunk starts a new one)."""
        worker, self._worker = self._worker, None
        if worker is not None:
            worker.close()
            self._bound = None

    def spare(self) -> HarrisDetector:
        """A fresh detector with the same config, geometry and threads."""
        return HarrisDetector(self._config, self._geometry, threads=self.threads,
                              spin_us=self.spin_us)

    def __getstate__(self):
        state = super().__getstate__()
        state["_worker"] = None  # a copy starts its own thread
        return state

    def __repr__(self) -> str:
        extra = f", threads={self.threads}" if self.threads != 1 else ""
        return f"{type(self).__name__}({self._config!r}, geometry={self._geometry}{extra})"
