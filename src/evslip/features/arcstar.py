"""ARC*: asynchronous corner detection on the SAE (Alzugaray & Chli, RA-L 2018).

A same-polarity refractory filter first drops an event that follows the previous event of
its pixel and polarity within ``filter_us`` (50 ms) unless an opposite-polarity event came in
between. On the two Bresenham circles (radius 3 and 4) the arc of newest timestamps grows
from the newest element, one side at a time; the event is a corner if the arc length is a
minority (3..6 of 16, 4..8 of 20) or a majority (10..13 of 16, 12..16 of 20) of both circles.
Reference: ``ialzugaray/arc_star_ros``, ``arc_star/src/arc_star_detector.cc``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evslip.errors import ConfigError
from evslip.features.circles import CircleDetector
from evslip.features.fast import _check_arcs
from evslip.features.layout import NEVER


@dataclass(frozen=True)
class ArcStarConfig:
    """Parameters of ARC* (defaults: the reference ``arc_star_detector.cc``).

    Attributes
    ----------
    filter_us:
        Same-polarity refractory period in microseconds (reference ``filter_threshold_`` =
        0.050 s): an event is kept if it is more than this after its pixel's previous event of
        the same polarity, or if that pixel's last opposite-polarity event is newer.
    small_arc_min, small_arc_max:
        ``kSmallMinThresh`` / ``kSmallMaxThresh`` (3, 6) on the 16-pixel circle.
    large_arc_min, large_arc_max:
        ``kLargeMinThresh`` / ``kLargeMaxThresh`` (4, 8) on the 20-pixel circle.
    border_px:
        Border without corners (reference ``kBorderLimit`` = 4).

    Examples
    --------
    >>> ArcStarConfig().filter_us
    50000
    """

    filter_us: int = 50_000
    small_arc_min: int = 3
    small_arc_max: int = 6
    large_arc_min: int = 4
    large_arc_max: int = 8
    border_px: int = 4

    def __post_init__(self) -> None:
        if not isinstance(self.filter_us, (int, np.integer)) or isinstance(self.filter_us, bool) \
                or not 0 <= self.filter_us < 2**62:
            raise ConfigError(f"filter_us must be a non-negative integer, got {self.filter_us!r}")
        _check_arcs(self)


#: ``reference`` = the reference; ``paper`` uses ARC* unchanged, so it is the same.
ARCSTAR_PRESETS: dict[str, ArcStarConfig] = {"reference": ArcStarConfig()}
ARCSTAR_PRESETS["paper"] = ARCSTAR_PRESETS["reference"]


class ArcStarDetector(CircleDetector):
    """ARC* (:class:`ArcStarConfig`): the refractory filter, then the arc test on both circles.

    Examples
    --------
    >>> from evslip.core import make_events
    >>> ArcStarDetector().process(make_events([5], [100], [100], [0]))[0].tolist()
    [0]
    """

    name = "arcstar"
    config_type = ArcStarConfig
    default_config = ARCSTAR_PRESETS["reference"]

    def _new_state(self) -> dict[str, np.ndarray]:
        shape = (2, *self._geometry.shape)
        return {"sae": np.full(shape, NEVER, dtype=np.int64),
                "sae_latest": np.full(shape, NEVER, dtype=np.int64)}

    def _bind(self):
        from evslip.features._kernels import arcstar_kernel

        c = self._config
        g = self._geometry
        args = (self.state["sae"].reshape(-1), self.state["sae_latest"].reshape(-1), g.width,
                g.height, np.int64(c.filter_us), c.border_px, *self._offsets, c.small_arc_min,
                c.small_arc_max, c.large_arc_min, c.large_arc_max)

        def run(events, t_prev, labels, scores):
            return arcstar_kernel(events, t_prev, *args, labels)

        return run
