"""e-FAST on the Surface of Active Events (Mueggler et al., BMVC 2017).

An event is a corner if, on the circle of radius 3 (16 pixels) around it, an arc of 3..6
contiguous pixels is strictly newer than all the others, and on the circle of radius 4
(20 pixels) an arc of 4..8 is. One SAE of timestamps per polarity. Reference:
``rpg_corner_events/corner_event_detector/src/fast_detector.cpp``, except its SAE, which it
allocates transposed (so pixels alias); here every pixel has its own entry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evslip.errors import ConfigError
from evslip.features.circles import CircleDetector
from evslip.features.layout import NEVER


def _check_arcs(cfg, n_small: int = 16, n_large: int = 20) -> None:
    for name, lo, hi, n in (("small", cfg.small_arc_min, cfg.small_arc_max, n_small),
                            ("large", cfg.large_arc_min, cfg.large_arc_max, n_large)):
        for value in (lo, hi):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
                raise ConfigError(f"{name} arc lengths must be integers, got {value!r}")
        if not 1 <= lo <= hi < n:
            raise ConfigError(f"{name} arc lengths must satisfy 1 <= min <= max < {n}, "
                              f"got {lo}..{hi}")
    if not isinstance(cfg.border_px, (int, np.integer)) or cfg.border_px < 4:
        raise ConfigError(f"border_px must be an integer >= 4 (the large circle's radius), "
                          f"got {cfg.border_px!r}")


@dataclass(frozen=True)
class FastConfig:
    """Parameters of e-FAST (defaults: the reference ``fast_detector.cpp``).

    Attributes
    ----------
    small_arc_min, small_arc_max:
        Accepted arc lengths on the radius-3 circle (reference 3..6).
    large_arc_min, large_arc_max:
        Accepted arc lengths on the radius-4 circle (reference 4..8).
    border_px:
        Events with ``x < border`` or ``x >= width - border`` (same in y) are never corners
        (reference 4).

    Examples
    --------
    >>> FAST_PRESETS["rpg"] == FastConfig()
    True
    """

    small_arc_min: int = 3
    small_arc_max: int = 6
    large_arc_min: int = 4
    large_arc_max: int = 8
    border_px: int = 4

    def __post_init__(self) -> None:
        _check_arcs(self)


#: ``rpg`` = ``reference`` = the reference; ``paper`` uses e-FAST unchanged, so it is the same.
FAST_PRESETS: dict[str, FastConfig] = {"rpg": FastConfig()}
FAST_PRESETS["reference"] = FAST_PRESETS["rpg"]
FAST_PRESETS["paper"] = FAST_PRESETS["rpg"]


class FastDetector(CircleDetector):
    """e-FAST (:class:`FastConfig`), on the SAE of timestamps per polarity.

    Examples
    --------
    >>> from evslip.core import make_events
    >>> FastDetector().process(make_events([5], [0], [0], [1]))[0].tolist()   # border
    [0]
    """

    name = "fast"
    config_type = FastConfig
    default_config = FAST_PRESETS["rpg"]

    def _new_state(self) -> dict[str, np.ndarray]:
        return {"sae": np.full((2, *self._geometry.shape), NEVER, dtype=np.int64)}

    def _bind(self):
        from evslip.features._kernels import fast_kernel

        c = self._config
        g = self._geometry
        args = (self.state["sae"].reshape(-1), g.width, g.height, c.border_px, *self._offsets,
                c.small_arc_min, c.small_arc_max, c.large_arc_min, c.large_arc_max)

        def run(events, t_prev, labels, scores):
            return fast_kernel(events, t_prev, *args, labels)

        return run
