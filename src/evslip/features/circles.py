"""The Bresenham circles of e-FAST and ARC*, their flat SAE offsets and the detectors' common
base (no numba here)."""

from __future__ import annotations

import numpy as np

from evslip.core import DAVIS240C, SensorGeometry
from evslip.features.base import FeatureDetector

#: "This pixel never fired": older than every real timestamp or arrival counter.
NEVER = np.iinfo(np.int64).min

# Bresenham circles of radius 3 (16 pixels) and 4 (20 pixels), as (dx, dy), clockwise from
# straight below (+y), in the order used by e-FAST (Mueggler et al. 2017) and ARC*
# (Alzugaray & Chli 2018); the order matters for ARC*'s arc growth and e-FAST's arc starts.
CIRCLE3 = np.array(
    [[0, 3], [1, 3], [2, 2], [3, 1], [3, 0], [3, -1], [2, -2], [1, -3],
     [0, -3], [-1, -3], [-2, -2], [-3, -1], [-3, 0], [-3, 1], [-2, 2], [-1, 3]],
    dtype=np.int64,
)
CIRCLE4 = np.array(
    [[0, 4], [1, 4], [2, 3], [3, 2], [4, 1], [4, 0], [4, -1], [3, -2], [2, -3], [1, -4],
     [0, -4], [-1, -4], [-2, -3], [-3, -2], [-4, -1], [-4, 0], [-4, 1], [-3, 2], [-2, 3],
     [-1, 4]],
    dtype=np.int64,
)


def circle_offsets(circle: np.ndarray, width: int) -> np.ndarray:
    """Flat offsets ``dy * width + dx`` of a circle in a row-major SAE plane ``width`` wide.

    >>> circle_offsets(CIRCLE3, 240)[:3].tolist()
    [720, 721, 482]
    """
    return np.ascontiguousarray(circle[:, 1] * width + circle[:, 0], dtype=np.int64)


def both_circle_offsets(width: int) -> tuple[np.ndarray, np.ndarray]:
    """The offsets of the radius-3 and radius-4 circles, the pair e-FAST and ARC* test."""
    return circle_offsets(CIRCLE3, width), circle_offsets(CIRCLE4, width)


class CircleDetector(FeatureDetector):
    """What e-FAST and ARC* share: corners only (labels 0 or 2), no score (NaN), both circles
    read through flat offsets into an SAE of ``geometry.width`` columns."""

    def __init__(self, config=None, geometry: SensorGeometry = DAVIS240C) -> None:
        super().__init__(config, geometry)
        self._offsets = both_circle_offsets(geometry.width)
