"""The event model and the operations on events (to the right of ``evslip.io``).

The model itself (``EVENT_DTYPE``, :class:`SensorGeometry`, :class:`EventArray`, validation)
lives in :mod:`evslip.core` and is re-exported here; :mod:`evslip.events.ops` adds slicing,
concatenation, re-chunking by time windows, polarity selection and event-count images.
:func:`as_events` is the one place where a path given for events becomes an
:class:`EventArray` (the stages to the right of ``io`` accept either through it).
"""

from evslip.core import (
    DAVIS240C,
    DAVIS346,
    EVENT_DTYPE,
    EventArray,
    SensorGeometry,
    check_events,
    empty_events,
    make_events,
    validate_events,
)
from evslip.events.ops import (
    TimeWindow,
    TimeWindowRechunker,
    concatenate,
    event_frame,
    rechunk_by_time,
    select_polarity,
    slice_time,
)
from evslip.events.source import as_events

__all__ = [
    "as_events",
    "DAVIS240C",
    "DAVIS346",
    "EVENT_DTYPE",
    "EventArray",
    "SensorGeometry",
    "TimeWindow",
    "TimeWindowRechunker",
    "check_events",
    "concatenate",
    "empty_events",
    "event_frame",
    "make_events",
    "rechunk_by_time",
    "select_polarity",
    "slice_time",
    "validate_events",
]
