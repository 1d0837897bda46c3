"""Which events of a chunk the online loop takes, and their feature labels.

The gate keeps the stream's floor (the newest accepted event, the time declared complete by
``advance_to``, the window origin) and applies the policies of the module docstring of
:mod:`evslip.runtime.pipeline`: events older than the floor are dropped (``backwards`` fault)
or refused (``on_backwards="error"``), events outside the sensor are dropped (``invalid``
fault), events before the task's start are counted apart. The common case, a clean chunk, is
one check fused with the labelling (``FeatureDetector.label`` given the floor).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.detection import _kernels as DK
from evslip.detection.fused import FusedWindowDetector
from evslip.errors import ConfigError, EventFormatError, SourceError
from evslip.runtime import _kernels as K
from evslip.runtime.faults import FaultLog

BACKWARDS_POLICIES = ("drop", "error")
_MIN = np.iinfo(np.int64).min
_NONE = DK.F_NONE


class EventGate:
    """The events the loop takes (:meth:`admit`), with the counts of those it did not.

    ``features``: the feature detector (``None`` for an approach without features); its
    ``label`` method (``process`` without its argument checks and allocations), when it has
    one, labels a clean chunk in the same pass as the gate's check. ``windows``: the fused
    window detector, whose origin is part of the floor.
    """

    __slots__ = ("geometry", "on_backwards", "features", "_label", "_windows", "_faults",
                 "t_max", "horizon", "n_events", "dropped_backwards", "dropped_invalid",
                 "dropped_before_start")

    def __init__(self, geometry: SensorGeometry, features: Any, windows: FusedWindowDetector,
                 faults: FaultLog, *, on_backwards: str = "drop") -> None:
        if on_backwards not in BACKWARDS_POLICIES:
            raise ConfigError(f"on_backwards must be one of {BACKWARDS_POLICIES}, "
                              f"got {on_backwards!r}")
        self.geometry = geometry
        self.on_backwards = on_backwards
        self.features = features
        self._label = (features.label if hasattr(features, "label")
                       and hasattr(features, "t_last") else None)
        self._windows = windows
        self._faults = faults
        self.t_max: int | None = None  # newest accepted event
        self.horizon: int | None = None  # advance_to time: events before it come too late
        self.n_events = 0
        self.dropped_backwards = 0
        self.dropped_invalid = 0
        self.dropped_before_start = 0

    def close_before(self, until_us: int) -> None:
        """No event before ``until_us`` will be taken any more (``advance_to``)."""
        if self.horizon is None or until_us > self.horizon:
            self.horizon = until_us

    def admit(self, events: np.ndarray, until_us: int | None = None
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """The events of the chunk the loop takes and their int8 labels (``None`` without a
        feature detector); the labels are valid until the next chunk. ``until_us``: after
        this chunk no event before it is taken any more (as :meth:`close_before`).

        The common case in one check: every event of the chunk is acceptable, and the
        detector labels it (``FeatureDetector.label`` given the floor). If any event is not
        (``EventFormatError``: nothing changed), :meth:`_accept` sorts the chunk out first.
        (One Python call per chunk on the hot path: this body is the fast path itself.)
        """
        lab = None
        if (self._label is not None and isinstance(events, np.ndarray) and events.size
                and (events.dtype is EVENT_DTYPE or events.dtype == EVENT_DTYPE)):
            try:
                lab = self._label(events, self.floor()[0])
                self.t_max = self.features.t_last
            except EventFormatError:
                lab = None
        if lab is None:
            events = self._accept(events)
            if events.size and self.features is not None:
                if self._label is not None:
                    lab = self._label(events)
                else:
                    lab = self.features.process(events)[0]
                    if lab.dtype != np.int8:
                        lab = lab.astype(np.int8)
        self.n_events += events.size
        if until_us is not None and (self.horizon is None or until_us > self.horizon):
            self.horizon = until_us
        return events, lab

    def floor(self) -> tuple[int, bool]:
        """Events older than this are refused: the newest accepted one, the horizon or the
        window origin; and whether it is the origin (the events before it are counted apart)."""
        floor = _MIN if self.t_max is None else self.t_max
        if self.horizon is not None and self.horizon > floor:
            floor = self.horizon
        origin = int(self._windows.state[DK.F_ORIGIN])
        if origin != _NONE and origin > floor:
            return origin, True
        return floor, False

    def _accept(self, events: np.ndarray) -> np.ndarray:
        """The events of a chunk the pipeline can take (see the policies in the module doc)."""
        if not isinstance(events, np.ndarray) or (events.dtype is not EVENT_DTYPE
                                                  and events.dtype != EVENT_DTYPE):
            raise SourceError(f"a source gave {type(events).__name__} "
                              f"{getattr(events, 'dtype', '')}, not events of {EVENT_DTYPE}")
        if events.size == 0:
            return events
        floor, from_origin = self.floor()
        before = int(np.count_nonzero(events["t"] < floor)) if from_origin else 0
        w, h = self.geometry.width, self.geometry.height
        bad, _, newest = K.check_chunk(events, floor, w, h)
        if bad < 0:
            self.t_max = newest
            return events
        t, x, y, p = events["t"], events["x"], events["y"], events["p"]
        keep = np.empty(events.size, dtype=np.bool_)
        last = K.accept_mask(t, x, y, p, floor, w, h, keep)
        inside = (x < w) & (y < h) & ((p == 0) | (p == 1))
        n_invalid = int(np.count_nonzero(~inside))
        n_back = max(0, int(np.count_nonzero(~keep)) - n_invalid - before)
        if n_back and self.on_backwards == "error":
            raise SourceError(f"timestamps go backwards: event {bad} of the chunk has "
                              f"t={int(t[bad])} us, older than an event or a time already "
                              "processed")
        self.dropped_before_start += before
        if n_back > 0:
            self.dropped_backwards += n_back
            self._faults.report(
                int(t[bad]), "backwards",
                f"dropped {n_back} event(s) older than the newest accepted one or than a time "
                f"already closed (first at t={int(t[bad])} us, newest {floor} us before the "
                "chunk)")
        if n_invalid:
            self.dropped_invalid += n_invalid
            self._faults.report(
                int(t[bad]), "invalid",
                f"dropped {n_invalid} event(s) outside the {self.geometry} sensor or with a "
                "polarity other than 0/1")
        events = events[keep]
        if events.size:
            self.t_max = int(last)
        return events
