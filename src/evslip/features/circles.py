"""The detectors' common base for e-FAST and ARC* (no numba here); the circles themselves
are in :mod:`evslip.features.layout`, shared with the kernels."""

from __future__ import annotations

from evslip.core import DAVIS240C, SensorGeometry
from evslip.features.base import FeatureDetector
from evslip.features.layout import (  # noqa: F401  (the circles' names, as before)
    CIRCLE3,
    CIRCLE4,
    NEVER,
    both_circle_offsets,
    circle_offsets,
)


class CircleDetector(FeatureDetector):
    """What e-FAST and ARC* share: corners only (labels 0 or 2), no score (NaN), both circles
    read through flat offsets into an SAE of ``geometry.width`` columns."""

    def __init__(self, config=None, geometry: SensorGeometry = DAVIS240C) -> None:
        super().__init__(config, geometry)
        self._offsets = both_circle_offsets(geometry.width)
