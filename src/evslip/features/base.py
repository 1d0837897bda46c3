"""The detector interface: a frozen config, an explicit state, ``process`` and ``reset``."""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np

from evslip.core import DAVIS240C, EVENT_DTYPE, EventArray, SensorGeometry
from evslip.errors import ConfigError, EventFormatError
from evslip.events import as_events

#: Most bytes a detector's state (its per-pixel arrays) may take: 2 GiB. e-Harris needs about
#: 16 bytes per pixel (32 with two threads), e-FAST 16 and ARC* 32, so this admits sensors up
#: to 8192 x 8192 (ARC*: 8192 x 4096); a 65535 x 65535 sensor (a mistyped --width/--height or a
#: corrupt header) would need 64 to 128 GiB. Raise it with the environment variable
#: :data:`STATE_BYTES_ENV`.
MAX_STATE_BYTES = 2 << 30
#: Environment variable overriding :data:`MAX_STATE_BYTES` (bytes, a positive integer).
STATE_BYTES_ENV = "EVSLIP_MAX_STATE_BYTES"


def max_state_bytes() -> int:
    """The state limit in force: ``$EVSLIP_MAX_STATE_BYTES`` if set, else
    :data:`MAX_STATE_BYTES`."""
    text = os.environ.get(STATE_BYTES_ENV, "").strip()
    if not text:
        return MAX_STATE_BYTES
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        value = 0
    if value <= 0:
        raise ConfigError(f"{STATE_BYTES_ENV}={text!r} is not a positive integer (bytes)")
    return value


def _split_checked(*args):
    # numba is imported with the first chunk, not with the package (cold start)
    global _split_checked
    from evslip.features._kernels import split_checked

    _split_checked = split_checked
    return split_checked(*args)


_REASONS = {1: "is outside the {geometry} sensor", 2: "has a polarity other than 0/1",
            3: "is older than the event before it (events must be sorted by t)"}


class FeatureDetector(ABC):
    """An event-by-event feature detector holding its state (SAEs, counters) across calls.

    Subclasses set :attr:`name` and implement :meth:`_new_state` and :meth:`_bind` (or the
    plainer :meth:`_run`).
    ``process`` labels every event of a chunk in order; results never depend on how the
    stream is split into chunks, because all the state lives in :attr:`state`.
    """

    #: Detector name used by :func:`evslip.features.make_detector`.
    name: str = "?"
    #: Whether :meth:`process` returns meaningful scores (NaN everywhere otherwise).
    has_score: bool = False
    #: Whether the detector can label an event as an edge.
    emits_edges: bool = False
    #: The parameter dataclass the detector takes (checked by the constructor).
    config_type: type | None = None
    #: The parameters used when none are given.
    default_config: Any = None
    #: Threads labelling a chunk (only e-Harris offers 2).
    threads: int = 1

    def __init__(self, config: Any = None, geometry: SensorGeometry = DAVIS240C) -> None:
        if config is None:
            config = self.default_config
        if not isinstance(geometry, SensorGeometry):
            raise ConfigError(f"geometry must be a SensorGeometry, got {type(geometry).__name__}")
        if self.config_type is not None and not isinstance(config, self.config_type):
            raise ConfigError(f"config must be {self.config_type.__name__}, got "
                              f"{type(config).__name__}")
        cls = type(self)
        if cls._run is FeatureDetector._run and cls._bind is FeatureDetector._bind:
            raise TypeError(f"{cls.__name__} implements neither _bind nor _run")
        self._config = config
        self._geometry = geometry
        self.reset()

    @property
    def config(self) -> Any:
        """The frozen parameter dataclass."""
        return self._config

    def state_nbytes(self, geometry: SensorGeometry | None = None) -> int:
        """Bytes of the state for ``geometry`` (default: the detector's), without making it.

        Measured on four small states (16 and 32 pixels a side) and extended to the sensor:
        a state is arrays over the pixels, padded and per polarity, whose size is bilinear in
        width and height (exact for e-FAST and ARC*; e-Harris's 8 x 8 cell table rounds, within
        a few bytes per cell row).
        """
        g = self._geometry if geometry is None else geometry
        saved = self._geometry

        def size(w: int, h: int) -> int:
            self._geometry = SensorGeometry(w, h)
            try:
                return sum(int(a.nbytes) for a in self._new_state().values())
            finally:
                self._geometry = saved

        b11, b12, b21, b22 = size(16, 16), size(32, 16), size(16, 32), size(32, 32)
        d = (b22 - b12 - b21 + b11) / 256.0          # per pixel
        bw = (b12 - b11) / 16.0 - 16.0 * d           # per column
        bh = (b21 - b11) / 16.0 - 16.0 * d           # per row
        a = b11 - 16.0 * (bw + bh) - 256.0 * d
        return max(0, int(round(a + bw * g.width + bh * g.height + d * g.width * g.height)))

    def _check_state_size(self) -> None:
        g = self._geometry
        need = self.state_nbytes()
        limit = max_state_bytes()
        if need > limit:
            raise ConfigError(
                f"the {self.name} detector's state for a {g.width} x {g.height} sensor needs "
                f"{need} bytes ({need / 2**30:.1f} GiB), more than the limit of {limit} bytes "
                f"({limit / 2**30:.1f} GiB): check the sensor size (--width / --height, or the "
                f"file's header), or raise the limit with {STATE_BYTES_ENV}=<bytes>")

    @property
    def geometry(self) -> SensorGeometry:
        """Sensor size the state is allocated for."""
        return self._geometry

    def reset(self) -> None:
        """Forget every event seen: a fresh state, as after construction.

        Raises
        ------
        ConfigError
            The state for this sensor size would take more than :func:`max_state_bytes`
            (checked before anything is allocated).
        """
        self._check_state_size()
        self.state: dict[str, np.ndarray] = self._new_state()
        self._bound: Callable[..., None] | None = None  # _bind() on the first chunk
        self._bound_to: dict[str, np.ndarray] | None = None
        self._t_last = np.iinfo(np.int64).min
        self.events_seen = 0
        self._label_buf = np.zeros(1024, dtype=np.int8)  # label()'s reused output
        self._score_buf = np.empty(1024)

    def process(self, events: EventArray | np.ndarray | str | os.PathLike[str]
                ) -> tuple[np.ndarray, np.ndarray]:
        """Label a chunk of events, continuing from the previous chunks.

        Parameters
        ----------
        events:
            :class:`~evslip.core.EventArray` or structured array of ``EVENT_DTYPE`` of shape
            (n,), sorted by ``t`` and not older than the previous chunk; or the path of a
            recording, read whole (:func:`evslip.events.as_events`).

        Returns
        -------
        labels : ndarray of int8, shape (n,)
            0 flat / no feature, 1 edge, 2 corner, in input order.
        scores : ndarray of float64, shape (n,)
            The detector's score where it computed one, NaN elsewhere.

        Raises
        ------
        EventFormatError
            Wrong dtype, an event outside the sensor, a polarity other than 0/1, or unsorted
            time; the detector state is left as it was before the call.
        """
        if isinstance(events, (str, os.PathLike)):
            events = as_events(events)
        if isinstance(events, EventArray):
            geometry = events.geometry
            if geometry is not self._geometry and geometry != self._geometry:
                raise EventFormatError(f"events of a {geometry} sensor given to a "
                                       f"detector built for {self._geometry}")
            events = events.events
        if not isinstance(events, np.ndarray) or events.dtype != EVENT_DTYPE or events.ndim != 1:
            got = getattr(events, "dtype", type(events).__name__)
            raise EventFormatError(f"events must be a 1-D array of dtype {EVENT_DTYPE}, got {got}")
        n = events.shape[0]
        labels = np.zeros(n, dtype=np.int8)
        scores = np.empty(n)
        if not self.has_score:
            scores.fill(np.nan)
        if n:
            self._label_into(events, self._t_last, labels, scores)
        return labels, scores

    @property
    def t_last(self) -> int:
        """Time of the newest event seen (the int64 minimum before the first)."""
        return int(self._t_last)

    def label(self, events: np.ndarray, t_floor: int | None = None) -> np.ndarray:
        """:meth:`process` for the online loop: the labels only, in an array the next call
        reuses, without process's argument checks.

        ``events`` must be a 1-D structured array of ``EVENT_DTYPE`` (the caller checked);
        its events are checked as by :meth:`process`, and none may be older than ``t_floor``
        either (the caller's own floor: one check for both). An invalid one raises
        :class:`~evslip.errors.EventFormatError` and changes nothing. Saves the two array
        allocations and the checks of a call (~2 us of a 500 us window's budget).
        """
        n = events.shape[0]
        if n > self._label_buf.shape[0]:
            self._label_buf = np.zeros(max(n, 2 * self._label_buf.shape[0]), dtype=np.int8)
            self._score_buf = np.empty(self._label_buf.shape[0])
        labels = self._label_buf[:n]
        if n == 0:
            return labels
        labels.fill(0)
        t_prev = self._t_last if t_floor is None or t_floor < self._t_last else t_floor
        self._label_into(events, t_prev, labels, self._score_buf[:n])
        return labels

    def _label_into(self, events: np.ndarray, t_prev: int, labels: np.ndarray,
                    scores: np.ndarray) -> None:
        """The kernel call of a non-empty chunk (``labels`` zero): bind if the state is new,
        label, raise on an invalid event (nothing changed then), advance."""
        flags = events.flags
        if not (flags.c_contiguous and flags.writeable):
            # one array type for the kernels: a strided or read-only one (np.frombuffer, a
            # memory map) would be compiled apart, a few seconds each on a fresh install
            events = np.array(events, order="C")
        bad, reason, last = self._ensure_bound()(events, t_prev, labels, scores)
        if bad >= 0:
            self._refuse(events, bad, reason)
        self._t_last = last
        self.events_seen += events.shape[0]

    def _ensure_bound(self) -> Callable[..., tuple[int, int, int]]:
        """The kernel call of the current state (bound on first use after a new state)."""
        if self._bound is None or self._bound_to is not self.state:
            # a subclass's own _run wins over an inherited _bind
            self._bound = (self._run_checked if type(self)._run is not FeatureDetector._run
                           else self._bind())
            self._bound_to = self.state
        return self._bound

    def _refuse(self, events: np.ndarray, bad: int, reason: int) -> None:
        e = events[bad]
        what = _REASONS[reason].format(geometry=self._geometry)
        raise EventFormatError(
            f"event {bad} of the chunk (t={int(e['t'])} us, x={int(e['x'])}, y={int(e['y'])}, "
            f"p={int(e['p'])}) {what}")

    def spare(self) -> FeatureDetector:
        """A fresh detector with the same settings (config, geometry and the like)."""
        return type(self)(self._config, self._geometry)

    def start(self) -> None:  # noqa: B027 (an optional hook)
        """Get ready for a stream (a detector with a worker thread starts it): nothing here."""

    def close(self) -> None:  # noqa: B027 (an optional hook)
        """Release threads and the like (a later chunk gets them back): nothing here."""

    def __getstate__(self) -> dict[str, Any]:
        # copies and pickles get their own kernel call (the bound one holds this object's
        # arrays)
        state = self.__dict__.copy()
        state.update(_bound=None, _bound_to=None)
        return state

    def _run_checked(self, events, t_prev, labels, scores):
        """The :meth:`_bind` contract for a detector written as :meth:`_run`: check and copy the
        fields (one numba pass), then ``_run`` on them."""
        n = events.shape[0]
        t, x, y, p = (np.empty(n, np.int64), np.empty(n, np.uint16), np.empty(n, np.uint16),
                      np.empty(n, np.int8))
        bad, reason, last = _split_checked(events, self._geometry.width, self._geometry.height,
                                           t_prev, t, x, y, p)
        if bad < 0:
            self._run(t, x, y, p, labels, scores)
        return bad, reason, last

    @abstractmethod
    def _new_state(self) -> dict[str, np.ndarray]:
        """Arrays of a detector that has seen no event."""

    def _bind(self) -> Callable[..., tuple[int, int, int]]:
        """The kernel call of this state: ``run(events, t_prev, labels, scores) -> (bad,
        reason, last)``.

        ``events`` is the chunk (contiguous, ``EVENT_DTYPE``), ``t_prev`` the last time of the
        previous chunk. The call checks every event first (``_kernels._first_invalid``: returns
        the first invalid one's index and reason, having changed nothing) and then labels the
        chunk; ``last`` is its newest time. One numba call per chunk: a live camera's small
        chunks pay one dispatch and no field copies. Built on the first chunk after each reset
        or replacement of :attr:`state` (numba is imported then, not with the package: cold
        start), with the state arrays and parameters bound. The arrays of :attr:`state` are
        updated in place; replacing one of them (rather than the whole dict, or calling
        :meth:`reset`) is not seen by the bound call. A subclass's own :meth:`_run` is used
        even when a base class binds."""
        return self._run_checked

    def _run(self, t, x, y, p, labels, scores) -> None:
        """Run the kernel on validated, contiguous field arrays; fill labels (zero on entry)
        and, if :attr:`has_score`, every score (``scores`` is uninitialised then; NaN
        otherwise). Subclasses implement this or :meth:`_bind`."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._config!r}, geometry={self._geometry})"
