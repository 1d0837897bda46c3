"""The event model shared by every stage: dtype, sensor geometry, container.

Events are a NumPy structured array with fields ``t`` (int64, microseconds),
``x``, ``y`` (uint16, column and row, row 0 at the top) and ``p`` (int8, 1 = ON,
0 = OFF), sorted by ``t`` (non-decreasing). Per-pixel arrays have shape
``(height, width)`` and are indexed ``[y, x]``.
"""

from evslip.core.columns import (
    ColumnError,
    column_dtype_problem,
    coordinate_column,
    polarity_column,
    time_column_us,
)
from evslip.core.container import EventArray
from evslip.core.dtype import EVENT_DTYPE, empty_events, make_events
from evslip.core.geometry import (
    DAVIS240C,
    DAVIS346,
    MAX_COORD,
    MAX_SENSOR_SIZE,
    SensorGeometry,
    geometry_from_values,
)
from evslip.core.validate import check_events, validate_events

__all__ = [
    "EVENT_DTYPE",
    "DAVIS240C",
    "DAVIS346",
    "MAX_COORD",
    "MAX_SENSOR_SIZE",
    "ColumnError",
    "EventArray",
    "SensorGeometry",
    "check_events",
    "column_dtype_problem",
    "coordinate_column",
    "geometry_from_values",
    "empty_events",
    "make_events",
    "polarity_column",
    "time_column_us",
    "validate_events",
]
