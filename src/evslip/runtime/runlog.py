"""The run log: one HDF5 file per online run, readable back for plots and reports.

Layout (``format = "evslip-runlog"``, ``version = 1``): one compound (structured) dataset per
table, chunked and growable, appended while the run goes and flushed to disk at least every
``flush_every_s`` seconds, so a run stopped by Ctrl-C or a crash leaves a readable file.

``/windows``
    One row per window: ``start_us, end_us, stage, raw, edge, corner, on, off, slip, s_raw,
    s_edge, s_corner, onset`` (first window of an episode), ``force_pct`` (force in force after
    the window), ``processing_us``, ``latency_us`` (NaN without a real-time clock).
``/thresholds``
    One row per calibration: ``t_us`` (when it took effect), ``raw, edge, corner`` (sampled noise
    maxima), ``sbias, floor, n_windows``.
``/episodes``
    The fields of :class:`evslip.detection.episodes.Episode`.
``/commands``
    One row per grip command: ``t_us`` (window end), ``window_start_us``, ``force_pct`` (sent),
    ``proposed_pct`` (the controller's output), ``status`` (0 sent, 1 failed, 2 sent after
    retries), ``attempts``, ``latency_us``.
``/wrench``
    F/T samples: ``t`` (us), ``fx, fy, fz`` (N), ``tx, ty, tz`` (N m).
``/stages``
    Stage changes: ``t_us``, ``stage``, ``previous`` (:class:`~evslip.runtime.stages.Stage`
    codes), ``reason``.
``/faults``
    What went wrong and what was done: ``t_us``, ``kind``, ``message``.

Root attributes: ``format``, ``version``, ``status`` (``running``, ``complete``,
``interrupted``, ``failed``), ``task``, ``source`` and ``summary`` (JSON text), ``width``,
``height``, ``window_us``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import h5py
import numpy as np

from evslip.detection.episodes import Episode
from evslip.detection.windows import WindowCounts
from evslip.errors import ConfigError, EventFormatError
from evslip.io.atomic import Output, drop_h5, file_id, is_full, output_error
from evslip.io.rosbag import WRENCH_DTYPE

FORMAT = "evslip-runlog"
VERSION = 1

WINDOW_DTYPE = np.dtype([
    ("start_us", "<i8"), ("end_us", "<i8"), ("stage", "u1"), ("raw", "<i8"), ("edge", "<i8"),
    ("corner", "<i8"), ("on", "<i8"), ("off", "<i8"), ("slip", "?"), ("s_raw", "<i8"),
    ("s_edge", "<i8"), ("s_corner", "<i8"), ("onset", "?"), ("force_pct", "<f8"),
    ("processing_us", "<f4"), ("latency_us", "<f4"),
])
THRESHOLD_DTYPE = np.dtype([("t_us", "<i8"), ("raw", "<f8"), ("edge", "<f8"), ("corner", "<f8"),
                            ("sbias", "<f8"), ("floor", "<f8"), ("n_windows", "<i8")])
EPISODE_DTYPE = np.dtype([(f.name, "?" if f.type in (bool, "bool") else "<i8")
                          for f in fields(Episode)])
COMMAND_DTYPE = np.dtype([("t_us", "<i8"), ("window_start_us", "<i8"), ("force_pct", "<f8"),
                          ("proposed_pct", "<f8"), ("status", "u1"), ("attempts", "u1"),
                          ("latency_us", "<f4")])
STAGE_DTYPE = np.dtype([("t_us", "<i8"), ("stage", "u1"), ("previous", "u1"), ("reason", "S16")])
FAULT_DTYPE = np.dtype([("t_us", "<i8"), ("kind", "S24"), ("message", "S240")])

TABLES: dict[str, np.dtype] = {
    "windows": WINDOW_DTYPE, "thresholds": THRESHOLD_DTYPE, "episodes": EPISODE_DTYPE,
    "commands": COMMAND_DTYPE, "wrench": WRENCH_DTYPE, "stages": STAGE_DTYPE,
    "faults": FAULT_DTYPE,
}

COMMAND_SENT, COMMAND_FAILED, COMMAND_RETRIED = 0, 1, 2


def episode_rows(episodes: list[Episode]) -> np.ndarray:
    """Episodes as rows of :data:`EPISODE_DTYPE`."""
    out = np.zeros(len(episodes), dtype=EPISODE_DTYPE)
    for i, ep in enumerate(episodes):
        for name in EPISODE_DTYPE.names:
            out[name][i] = getattr(ep, name)
    return out


def _json(value: Any) -> str:
    return json.dumps(value, default=lambda o: o.item() if hasattr(o, "item") else str(o))


def _write_failed(exc: BaseException) -> bool:
    """A write of the log failed (a full disk; h5py raises OSError or RuntimeError)."""
    return is_full(exc) or isinstance(exc, OSError)


class RunLogWriter:
    """Appends the tables of a run to an HDF5 file (see the module docstring).

    Parameters
    ----------
    path:
        Output file (overwritten).
    task, source:
        Descriptions stored as JSON attributes.
    width, height, window_us:
        Sensor size and window length.
    flush_every_s:
        Longest time rows stay in memory before they are written and the file flushed.
    """

    def __init__(self, path: str | os.PathLike[str], *, task: Mapping[str, Any] | None = None,
                 source: Mapping[str, Any] | None = None, width: int = 0, height: int = 0,
                 window_us: int = 0, flush_every_s: float = 0.5, buffer_rows: int = 8192
                 ) -> None:
        self.path = os.fspath(path)
        # Checked (never a symbolic link, a device, a FIFO) and created aside, then renamed
        # into place once its tables exist; the log grows there (readable while it does).
        try:
            out = Output(self.path, kind="file")
        except ConfigError as exc:
            raise ConfigError(f"the run log: {exc}") from None
        try:
            self._file = h5py.File(out.path, "w")
        except OSError as exc:  # no permission, ...
            out.discard()
            raise ConfigError(f"cannot create the run log {self.path}: "
                              f"{exc.strerror or exc}") from None
        try:
            self._create(task, source, width, height, window_us)
            self._file.flush()
            out.commit()
            self._id = file_id(self.path)
        except BaseException as exc:
            drop_h5(self._file)
            out.discard()
            if isinstance(exc, (OSError, RuntimeError)):  # a full disk
                raise ConfigError(f"the run log: {out.error(exc)}") from None
            raise
        self._pending: dict[str, list[np.ndarray]] = {name: [] for name in TABLES}
        self._pending_rows = 0
        self._flush_every_s = float(flush_every_s)
        self._buffer_rows = int(buffer_rows)
        self._last_flush = time.monotonic()
        self.closed = False

    def _create(self, task: Mapping[str, Any] | None, source: Mapping[str, Any] | None,
                width: int, height: int, window_us: int) -> None:
        attrs = self._file.attrs
        attrs["format"] = FORMAT
        attrs["version"] = VERSION
        attrs["status"] = "running"
        attrs["task"] = _json(dict(task or {}))
        attrs["source"] = _json(dict(source or {}))
        attrs["summary"] = "{}"
        attrs["width"] = int(width)
        attrs["height"] = int(height)
        attrs["window_us"] = int(window_us)
        for name, dtype in TABLES.items():
            self._file.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                      chunks=(max(1, min(4096, 65536 // dtype.itemsize)),))

    def append(self, table: str, rows: np.ndarray) -> None:
        """Queue rows (a structured array of the table's dtype, or one row as a tuple)."""
        dtype = TABLES[table]
        if not isinstance(rows, np.ndarray):
            rows = np.array([rows], dtype=dtype)
        if rows.size == 0:
            return
        self._pending[table].append(rows.astype(dtype, copy=False))
        self._pending_rows += rows.size
        if (self._pending_rows >= self._buffer_rows
                or time.monotonic() - self._last_flush >= self._flush_every_s):
            self.flush()

    def fault(self, t_us: int | None, kind: str, message: str) -> None:
        self.append("faults", (-1 if t_us is None else int(t_us), kind.encode()[:24],
                               message.encode("utf-8", "replace")[:240]))

    def flush(self) -> None:
        """Write every queued row and flush the file. A full disk removes the log (HDF5 cannot
        finish it) and is a :class:`ConfigError`."""
        if self.closed:
            return
        try:
            self._flush()
        except BaseException as exc:
            if not _write_failed(exc):
                raise
            self._drop()
            raise ConfigError(f"the run log: {output_error(self.path, exc)}") from None

    def _flush(self) -> None:
        for name, parts in self._pending.items():
            if not parts:
                continue
            rows = np.concatenate(parts) if len(parts) > 1 else parts[0]
            ds = self._file[name]
            n = ds.shape[0]
            ds.resize((n + rows.size,))
            ds[n:] = rows
            # written out now, while ``ds`` is held: a failed write (a full disk) raises here;
            # in ``ds``'s deallocation it would be swallowed and leave HDF5 to crash later
            ds.flush()
            parts.clear()
        self._pending_rows = 0
        self._file.flush()
        self._last_flush = time.monotonic()

    def close(self, *, status: str = "complete", summary: Mapping[str, Any] | None = None) -> None:
        """Write the rest, the final status and the summary; close the file (idempotent)."""
        if self.closed:
            return
        try:
            self._flush()
            self._file.attrs["status"] = status
            if summary is not None:
                self._file.attrs["summary"] = _json(dict(summary))
            self._file.flush()
        except BaseException as exc:
            if not _write_failed(exc):
                self.closed = True
                self._file.close()
                raise
            self._drop()
            raise ConfigError(f"the run log: {output_error(self.path, exc)}") from None
        self.closed = True
        self._file.close()

    def _drop(self) -> None:
        """After a failed write (a full disk): close without writing more (HDF5 would crash)
        and remove the log, which HDF5 could not finish, if it is still the file created."""
        self.closed = True
        drop_h5(self._file)
        if file_id(self.path) == self._id:
            os.unlink(self.path)


@dataclass(frozen=True)
class RunLog:
    """A run log read back: one structured array per table plus the attributes."""

    path: str
    windows: np.ndarray
    thresholds: np.ndarray
    episodes: np.ndarray
    commands: np.ndarray
    wrench: np.ndarray
    stages: np.ndarray
    faults: np.ndarray
    status: str
    task: dict
    source: dict
    summary: dict
    width: int
    height: int
    window_us: int

    def window_counts(self) -> WindowCounts:
        """The windows as :class:`~evslip.detection.windows.WindowCounts` (for the plots)."""
        w = self.windows
        return WindowCounts(w["start_us"].astype(np.int64), w["raw"], w["edge"], w["corner"],
                            w["on"], w["off"], window_us=self.window_us or 500)

    def episode_list(self) -> list[Episode]:
        """The episodes as :class:`~evslip.detection.episodes.Episode` objects."""
        names = EPISODE_DTYPE.names
        return [Episode(**{n: (bool(r[n]) if EPISODE_DTYPE[n].kind == "b" else int(r[n]))
                           for n in names}) for r in self.episodes]

    def fault_list(self) -> list[tuple[int, str, str]]:
        return [(int(r["t_us"]), r["kind"].decode(), r["message"].decode("utf-8", "replace"))
                for r in self.faults]


def read_runlog(path: str | os.PathLike[str]) -> RunLog:
    """Read a run log written by :class:`RunLogWriter`.

    Raises
    ------
    EventFormatError
        Not an HDF5 file, or not an evslip run log.
    """
    path = os.fspath(path)
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise EventFormatError(f"cannot open as HDF5: {exc}", path=path) from exc
    with fh:
        if fh.attrs.get("format") != FORMAT:
            raise EventFormatError(f"not an evslip run log (format attribute "
                                   f"{fh.attrs.get('format')!r})", path=path)
        tables = {}
        for name, dtype in TABLES.items():
            tables[name] = fh[name][()] if name in fh else np.zeros(0, dtype=dtype)

        def attr_json(key: str) -> dict:
            try:
                return json.loads(fh.attrs.get(key, "{}"))
            except json.JSONDecodeError:
                return {}

        return RunLog(path=path, status=str(fh.attrs.get("status", "?")),
                      task=attr_json("task"), source=attr_json("source"),
                      summary=attr_json("summary"), width=int(fh.attrs.get("width", 0)),
                      height=int(fh.attrs.get("height", 0)),
                      window_us=int(fh.attrs.get("window_us", 0)), **tables)
