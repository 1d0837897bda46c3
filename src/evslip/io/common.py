"""What the readers and writers of this package share: the bottom of :mod:`evslip.io`.

Each format module (``text``, ``numpy_io``, ``hdf5``, ``aedat``, ``prophesee``, ``rosbag``...)
imports its policies from here, and :mod:`evslip.io.open` (the registry: detection,
``open_events``, ``read_events``, ``write_events``) imports the formats. This module imports no
format and not the registry, so the import graph of the package has no cycle
(``tests/io/test_io_structure.py`` checks it).

It holds the standard sensor sizes and the geometry options, the ``on_unsorted`` policy
(:class:`OrderGuard`), the checks of a writer's chunks and its temporary file
(:func:`open_part` ... :func:`commit_part`), and the column conversion the array formats
(``.npy`` / ``.npz`` and HDF5) share.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from evslip.core import (
    DAVIS240C,
    DAVIS346,
    EVENT_DTYPE,
    ColumnError,
    SensorGeometry,
    check_events,
    coordinate_column,
    polarity_column,
    time_column_us,
)
from evslip.errors import ConfigError, EventFormatError
from evslip.io import atomic as _atomic

#: Sensors tried, smallest first, when a text file does not say its size (see ``docs/formats.md``).
STANDARD_SENSORS: tuple[tuple[str, SensorGeometry], ...] = (
    ("DAVIS240C", DAVIS240C),
    ("DAVIS346", DAVIS346),
    ("VGA 640x480 (DVXplorer, Prophesee Gen3)", SensorGeometry(640, 480)),
    ("HD 1280x720 (Prophesee IMX636)", SensorGeometry(1280, 720)),
)

#: Accepted values of the ``on_unsorted`` option of every reader of this package.
ON_UNSORTED = ("error", "drop")


# --------------------------------------------------------------------------- geometry and order
def geometry_from_options(geometry: SensorGeometry | None, width: int | None,
                          height: int | None) -> SensorGeometry | None:
    """The geometry asked for by the ``geometry`` or ``width``/``height`` options, if any."""
    if geometry is not None:
        if width is not None or height is not None:
            raise ConfigError("give either geometry= or width=/height=, not both")
        if not isinstance(geometry, SensorGeometry):
            raise ConfigError(f"geometry must be a SensorGeometry, got {type(geometry).__name__}")
        return geometry
    if width is None and height is None:
        return None
    if width is None or height is None:
        raise ConfigError("width= and height= go together")
    try:
        return SensorGeometry(width, height)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def smallest_standard_sensor(max_x: int, max_y: int) -> SensorGeometry:
    """The smallest of :data:`STANDARD_SENSORS` holding pixel ``(max_x, max_y)``, else the exact
    bounding size ``(max_x + 1, max_y + 1)``."""
    for _, geometry in STANDARD_SENSORS:
        if max_x < geometry.width and max_y < geometry.height:
            return geometry
    return SensorGeometry(int(max_x) + 1, int(max_y) + 1)


def scan_geometry(chunks) -> SensorGeometry:
    """:func:`smallest_standard_sensor` of the largest ``x`` and ``y`` in ``chunks`` (one pass)."""
    max_x = max_y = 0
    for chunk in chunks:
        if chunk.shape[0]:
            max_x = max(max_x, int(chunk["x"].max()))
            max_y = max(max_y, int(chunk["y"].max()))
    return smallest_standard_sensor(max_x, max_y)


def check_on_unsorted(value: str) -> str:
    if value not in ON_UNSORTED:
        raise ConfigError(f"on_unsorted={value!r} is not one of {', '.join(ON_UNSORTED)}")
    return value


class OrderGuard:
    """State kept across chunks to enforce the ``on_unsorted`` policy and the sensor bounds.

    ``"error"`` (default) raises :class:`EventFormatError` at the first event whose ``t`` is
    smaller than the one before it, naming its global index (and its byte offset when the
    caller gives the byte layout). ``"drop"`` removes every event older than the newest event
    kept so far and counts them in :attr:`dropped`; the result does not depend on chunking.
    """

    def __init__(self, path: str, geometry: SensorGeometry, on_unsorted: str = "error", *,
                 byte_offset: int | None = None, itemsize: int | None = None) -> None:
        self.path = path
        self.geometry = geometry
        self.on_unsorted = check_on_unsorted(on_unsorted)
        self.last_t: int | None = None
        self.index = 0  # global index (in the file) of the next event
        self.dropped = 0
        self._byte_offset = byte_offset
        self._itemsize = itemsize

    def _offset(self, i: int) -> int | None:
        if self._byte_offset is None or self._itemsize is None:
            return None
        return self._byte_offset + i * self._itemsize

    def __call__(self, chunk: np.ndarray) -> np.ndarray:
        """Check (and, for ``"drop"``, filter) one chunk; returns the events to yield."""
        n = chunk.shape[0]
        if n == 0:
            return chunk
        t = chunk["t"]
        first = self.index
        self.index += n
        if self.on_unsorted == "error":
            i = None
            if self.last_t is not None and int(t[0]) < self.last_t:
                i, before = 0, self.last_t
            elif n > 1:
                bad = np.flatnonzero(t[1:] < t[:-1])
                if bad.size:
                    i = int(bad[0]) + 1
                    before = int(t[i - 1])
            if i is not None:
                raise EventFormatError(
                    f"timestamps are not sorted: event {first + i} has t={int(t[i])} us after "
                    f"t={before} us (open with on_unsorted='drop' to drop such events; "
                    "CLI: --on-unsorted drop)",
                    path=self.path, offset=self._offset(first + i))
        else:
            running = np.maximum.accumulate(t)
            if self.last_t is not None:
                running = np.maximum(running, self.last_t)
            keep = t >= running
            if not keep.all():
                self.dropped += int(n - np.count_nonzero(keep))
                chunk = chunk[keep]
                if chunk.shape[0] == 0:
                    self.last_t = int(running[-1])
                    return chunk
            t = chunk["t"]
        x, y = chunk["x"], chunk["y"]
        outside = ()
        if int(x.max()) >= self.geometry.width or int(y.max()) >= self.geometry.height:
            outside = np.flatnonzero((x >= self.geometry.width) | (y >= self.geometry.height))
        if len(outside):
            i = int(outside[0])
            where = f"event {first + i}" if self.on_unsorted == "error" else "an event"
            raise EventFormatError(
                f"{where} at (x={int(chunk['x'][i])}, y={int(chunk['y'][i])}) is outside the "
                f"{self.geometry} sensor", path=self.path,
                offset=self._offset(first + i) if self.on_unsorted == "error" else None)
        self.last_t = int(t[-1])
        return chunk


def rechunk(chunks: Iterable[np.ndarray], chunk_size: int) -> Iterator[np.ndarray]:
    """Re-cut a sequence of arrays into pieces of exactly ``chunk_size`` (the last may be shorter)."""
    pending: list[np.ndarray] = []
    have = 0
    for chunk in chunks:
        while chunk.shape[0]:
            take = min(chunk_size - have, chunk.shape[0])
            pending.append(chunk[:take])
            have += take
            chunk = chunk[take:]
            if have == chunk_size:
                yield pending[0] if len(pending) == 1 else np.concatenate(pending)
                pending, have = [], 0
    if have:
        yield pending[0] if len(pending) == 1 else np.concatenate(pending)

# --------------------------------------------------------------------------- writers
def checked_chunks(chunks: Iterable[np.ndarray], geometry: SensorGeometry | None,
                   path: str, *, caller: str = "write_events") -> Iterator[np.ndarray]:
    """Validate chunks on their way to a writer: dtype, global sort order, sensor bounds.

    Empty chunks are skipped; ``caller`` names the function in the dtype error. A Ctrl-C
    deferred by :func:`evslip.io.atomic.deferred_interrupts` is raised here, between chunks."""
    last_t: int | None = None
    index = 0
    for chunk in chunks:
        _atomic.check_interrupt()
        if not isinstance(chunk, np.ndarray) or chunk.dtype != EVENT_DTYPE:
            raise ConfigError(f"{caller}: chunks must be arrays of {EVENT_DTYPE}, got "
                              f"{getattr(chunk, 'dtype', type(chunk).__name__)}")
        if chunk.shape[0] == 0:
            continue
        problem = check_events(chunk, geometry)
        if problem is None and last_t is not None and int(chunk["t"][0]) < last_t:
            problem = (f"timestamps are not sorted: event {index} has t={int(chunk['t'][0])} "
                       f"us after t={last_t} us")
        if problem is not None:
            raise ConfigError(f"cannot write {path}: events from index {index} on: {problem}")
        index += chunk.shape[0]
        last_t = int(chunk["t"][-1])
        yield chunk


def cannot_create(target: str, exc: OSError) -> ConfigError:
    """The error of a writer that cannot create its temporary file next to ``target``: it
    names ``target``, the path the caller asked for, not the temporary one."""
    return ConfigError(f"cannot create {target}: {os.strerror(exc.errno) if exc.errno else exc}")


def check_target(target: str) -> None:
    """Refuse a target that exists and is not a regular file or a folder (a device such as
    /dev/null, a FIFO, a socket) or is a symbolic link, without opening it: see
    :func:`evslip.io.atomic.check_target`. A folder is left to the format (a ROS 2 bag is one)."""
    _atomic.check_target(target, kind="any")


class PartFile(io.BufferedWriter):
    """The binary file a writer writes (from :func:`open_part`): a new file in a private folder
    next to the target (:class:`evslip.io.atomic.Output`), renamed to the target by
    :func:`commit_part` once complete. Leaving its ``with`` block on a full disk raises one
    :class:`ConfigError` naming the target."""

    output: _atomic.Output

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            super().__exit__(exc_type, exc, tb)  # closes (flushes) the file
        except OSError as err:
            if exc_type is None:
                raise self.output.error(err) from None
        if exc_type is not None and _atomic.is_full(exc):
            raise self.output.error(exc) from None


def open_part(target: str) -> PartFile:
    """Open a writer's temporary file for ``target`` (checked by :func:`check_target` first):
    :func:`commit_part` renames it to ``target`` once complete and :func:`remove_part` drops
    it after a failure, so that a failed write never leaves a truncated ``target``. The
    temporary is a new file in a new private folder (no input can be it); nothing else is
    opened, truncated or removed."""
    out = _atomic.Output(target, kind="file")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(out.path, flags, 0o666)
    except OSError as exc:
        out.discard()
        raise cannot_create(target, exc) from None
    f = PartFile(io.FileIO(fd, "wb"))
    f.output = out
    return f


def commit_part(part: PartFile) -> None:
    """Close ``part`` (from :func:`open_part`), sync it and rename it to its target."""
    if not part.closed:
        with part:
            pass
    part.output.commit()


def remove_part(part: PartFile) -> None:
    """Drop a writer's temporary file (from :func:`open_part`) after a failure; nothing once
    it was committed (idempotent)."""
    try:
        part.close()
    except OSError:
        pass
    part.output.discard()


# --------------------------------------------------------------------------- array columns
# Shared by the array formats (``.npy`` / ``.npz`` in :mod:`evslip.io.numpy_io` and HDF5 in
# :mod:`evslip.io.hdf5`): the field names they recognise and the checked conversion of four
# columns to EVENT_DTYPE.

#: Field / dataset names recognised for each role, lower case, preferred first.
COLUMN_ALIASES = {
    "t": ("t", "ts", "timestamp", "timestamps", "time"),
    "x": ("x",),
    "y": ("y",),
    "p": ("p", "pol", "polarity", "on"),
}
#: Accepted ``time_unit`` values of the array readers, with their factor to microseconds.
ARRAY_TIME_UNITS = {"s": 1e6, "ms": 1e3, "us": 1.0, "ns": 1e-3}


def convert_columns(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
                    time_unit: str | None, path: str, first: int,
                    labels: dict[str, str] | None = None, *, unit_hint: bool = True
                    ) -> np.ndarray:
    """Turn four columns into an EVENT_DTYPE array with the checks of :mod:`evslip.core.columns`
    (dtype kind, integral, in range, finite: never a bare cast). ``first`` is the index of the
    first event in the file; ``labels`` name each column in the errors (``"dataset /events/x"``);
    ``unit_hint``: a fractional time without a unit suggests the ``time_unit`` option."""
    out = np.empty(t.shape[0], dtype=EVENT_DTYPE)
    for role, col in (("t", t), ("x", x), ("y", y), ("p", p)):
        try:
            if role == "t":
                out["t"] = time_column_us(col, time_unit)
            elif role == "p":
                out["p"] = polarity_column(col)
            else:
                out[role] = coordinate_column(col, role)
        except ColumnError as exc:
            if role == "t" and time_unit is None and unit_hint and "integral" in exc.reason:
                exc = ColumnError(exc.reason + "; say their unit with time_unit='s' (or 'ms', "
                                  "'us', 'ns')", exc.index)
            raise column_error(exc, role, path, first, labels) from None
    return out


def column_error(exc: ColumnError, role: str, path: str, first: int = 0,
                 labels: dict[str, str] | None = None, offset: int | None = None
                 ) -> EventFormatError:
    """The EventFormatError of a refused column: the file, the column, the event index."""
    label = (labels or {}).get(role, f"the {role} column")
    if exc.index is None:
        return EventFormatError(f"{label} {exc.reason}", path=path, offset=offset)
    return EventFormatError(f"{label}: event {first + exc.index}: {exc.reason}", path=path,
                            offset=offset)


def array_reader_options(time_unit: str | None, on_unsorted: str,
                         geometry: SensorGeometry | None, width: int | None, height: int | None
                         ) -> tuple[str | None, str, SensorGeometry | None]:
    """Check the options the array readers share (``.npy`` / ``.npz`` and HDF5): returns
    ``(time_unit, on_unsorted, geometry)``, the geometry None when the file must tell it."""
    if time_unit is not None and time_unit not in ARRAY_TIME_UNITS:
        raise ConfigError(f"time_unit={time_unit!r} is not one of {', '.join(ARRAY_TIME_UNITS)}")
    return (time_unit, check_on_unsorted(on_unsorted),
            geometry_from_options(geometry, width, height))
