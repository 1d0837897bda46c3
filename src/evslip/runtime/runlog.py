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
from collections.abc import Callable, Mapping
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


_BLOCK_ROWS = 8192  # rows a table's block holds (8192 window rows: ~4 s at 2 kHz)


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
        # Rows wait in one preallocated block per table (copied in on append): a flush writes
        # a slice. (Concatenating a list of small structured arrays took ~30 ms per flush at
        # 2 kHz, on the loop's thread.) ``buffer_rows`` beyond a block flushes when one fills.
        self._buffer_rows = max(1, int(buffer_rows))
        self._block_rows = min(self._buffer_rows, _BLOCK_ROWS)
        self._pending: dict[str, np.ndarray] = {
            name: np.empty(self._block_rows, dtype=dtype) for name, dtype in TABLES.items()}
        self._n_pending: dict[str, int] = dict.fromkeys(TABLES, 0)
        self._pending_rows = 0
        self._flush_every_s = float(flush_every_s)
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
        rows = rows.astype(dtype, copy=False)
        n = self._n_pending[table]
        if n + rows.size > self._block_rows:
            self._guarded(self._flush)  # the block is full: written out first, in order
            n = 0
        if rows.size > self._block_rows:  # larger than a block: straight to the file
            self._guarded(self._write, table, rows)
        else:
            self._pending[table][n:n + rows.size] = rows
            self._n_pending[table] = n + rows.size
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
        self._guarded(self._flush)

    def _guarded(self, write: Callable[..., None], *args: Any) -> None:
        try:
            write(*args)
        except BaseException as exc:
            if not _write_failed(exc):
                raise
            self._drop()
            raise ConfigError(f"the run log: {output_error(self.path, exc)}") from None

    def _write(self, name: str, rows: np.ndarray) -> None:
        ds = self._file[name]
        n = ds.shape[0]
        ds.resize((n + rows.size,))
        ds[n:] = rows
        # written out now, while ``ds`` is held: a failed write (a full disk) raises here;
        # in ``ds``'s deallocation it would be swallowed and leave HDF5 to crash later
        ds.flush()

    def _flush(self) -> None:
        for name, block in self._pending.items():
            n = self._n_pending[name]
            if n:
                self._write(name, block[:n])
                self._n_pending[name] = 0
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

    def overview(self) -> dict[str, Any]:
        """What ``evslip info`` says of the run: :func:`runlog_overview`."""
        return runlog_overview(self)

    def describe(self) -> str:
        """The overview as text: :func:`describe_runlog`."""
        return describe_runlog(self.overview())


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


# --------------------------------------------------------------------------- reading a run back
#: The first bytes of every HDF5 file (at offset 0, or 512, 1024, ... after a user block).
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def is_runlog(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an evslip run log (an HDF5 file whose ``format`` attribute says so).

    Cheap: the HDF5 signature is looked for first, so a recording of another format is never
    opened by h5py; an unreadable or foreign file is ``False``, never an error.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(_HDF5_SIGNATURE))
    except OSError:
        return False
    if head != _HDF5_SIGNATURE:  # a user block before the signature: h5py decides
        try:
            if not h5py.is_hdf5(path):
                return False
        except (OSError, ValueError):
            return False
    try:
        with h5py.File(path, "r") as fh:
            return fh.attrs.get("format") == FORMAT
    except (OSError, ValueError):
        return False


def _stage_name(code: int) -> str:
    from evslip.runtime.stages import Stage  # (no circle: stages imports nothing of runtime)

    try:
        return Stage(int(code)).name
    except ValueError:
        return f"stage {int(code)}"


def _finite(value: float) -> float | None:
    """A float for JSON: ``None`` for NaN / inf (strict JSON has neither)."""
    value = float(value)
    return value if np.isfinite(value) else None


def _strict(value: Any) -> Any:
    """``value`` with every NaN / inf float (e.g. in a task's JSON) made ``None``."""
    if isinstance(value, float):
        return _finite(value)
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value


def _percentiles(values_us: np.ndarray) -> dict[str, Any]:
    """n, p50, p99, max, mean of the finite values (microseconds); ``None`` without any."""
    from evslip.runtime.latency import Percentiles

    p = Percentiles.of(values_us)
    return {"n": p.n, "p50_us": _finite(p.p50_us), "p99_us": _finite(p.p99_us),
            "max_us": _finite(p.max_us), "mean_us": _finite(p.mean_us)}


def runlog_overview(log: RunLog) -> dict[str, Any]:
    """A JSON-ready summary of a run log, made from its tables (so also for a run that was
    interrupted or crashed and wrote no ``summary`` attribute).

    Keys: ``path``, ``kind`` (``"evslip-runlog"``), ``status``, ``source``, ``task``,
    ``sensor``, ``window_us``, ``origin_us`` (start of the first window: the first event;
    every ``*_s`` time is seconds from it, every ``*_us`` time absolute, as in the log),
    ``windows``, ``stages`` (each with its start, end and the reason it was entered),
    ``thresholds`` (the last calibration), ``episodes``, ``commands`` (count, failed,
    retried, first / last, the largest force sent), ``latency`` (per-window processing,
    window-end latency and command latency: n, p50, p99, max, mean; deadline misses as the
    runtime counts them: a window's latency, or its processing time without a clock, over the
    deadline), ``faults`` (count and count by kind), ``wrench_samples``.
    """
    w = log.windows
    origin = int(w["start_us"][0]) if w.size else (int(log.stages["t_us"][0]) if
                                                    log.stages.size else None)

    def rel_s(t_us: int) -> float | None:
        return None if origin is None else (int(t_us) - origin) * 1e-6

    end_us = int(w["end_us"][-1]) if w.size else None
    stages = []
    for i, row in enumerate(log.stages):
        nxt = int(log.stages["t_us"][i + 1]) if i + 1 < log.stages.size else None
        t_us = int(row["t_us"])
        stages.append({"stage": _stage_name(row["stage"]), "start_us": t_us,
                       "start_s": rel_s(t_us), "end_us": nxt,
                       "duration_s": None if nxt is None else (nxt - t_us) * 1e-6,
                       "reason": row["reason"].decode("ascii", "replace")})

    episodes = log.episode_list()
    c = log.commands
    sent = c[c["status"] != COMMAND_FAILED]

    def command(row) -> dict[str, Any]:
        return {"t_us": int(row["t_us"]), "t_s": rel_s(row["t_us"]),
                "force_pct": _finite(row["force_pct"])}

    # the deadline of the run (its summary), else the task's, else the window
    latency_attr = log.summary.get("latency") if isinstance(log.summary, dict) else None
    deadline = (latency_attr or {}).get("deadline_us") or log.task.get("deadline_us") \
        or log.task.get("window_us") or log.window_us or 500
    proc = w["processing_us"].astype(np.float64)
    lat = w["latency_us"].astype(np.float64)
    figure = np.where(np.isfinite(lat), lat, proc)
    kinds: dict[str, int] = {}
    for _, kind, _ in log.fault_list():
        kinds[kind] = kinds.get(kind, 0) + 1
    th = log.thresholds
    return _strict({
        "path": log.path, "kind": FORMAT, "status": log.status, "source": log.source,
        "task": log.task, "sensor": {"width": log.width, "height": log.height},
        "window_us": log.window_us, "origin_us": origin,
        "windows": {"n": int(w.size), "end_us": end_us,
                    "duration_s": None if end_us is None else (end_us - origin) * 1e-6,
                    "slip": int(np.count_nonzero(w["slip"]))},
        "stages": stages,
        "thresholds": None if th.size == 0 else {
            "t_us": int(th["t_us"][-1]), **{k: float(th[k][-1]) for k in
                                             ("raw", "edge", "corner", "sbias", "floor")},
            "n_windows": int(th["n_windows"][-1]), "calibrations": int(th.size)},
        "episodes": {"n": len(episodes), "windows": sum(e.n_windows for e in episodes),
                     "list": [{"start_us": e.start_us, "start_s": rel_s(e.start_us),
                               "end_us": e.end_us, "n_windows": e.n_windows,
                               "complete": e.complete} for e in episodes]},
        "commands": {"n": int(c.size), "failed": int(np.count_nonzero(c["status"]
                                                                       == COMMAND_FAILED)),
                     "retried": int(np.count_nonzero(c["status"] == COMMAND_RETRIED)),
                     "first": command(c[0]) if c.size else None,
                     "last": command(c[-1]) if c.size else None,
                     "max_force_pct": _finite(sent["force_pct"].max()) if sent.size else None},
        "latency": {"deadline_us": float(deadline), "processing": _percentiles(proc),
                    "latency": _percentiles(lat),
                    "command_latency": _percentiles(c["latency_us"].astype(np.float64)),
                    "deadline_misses": int(np.count_nonzero(figure > float(deadline)))},
        "faults": {"n": int(log.faults.size), "by_kind": dict(sorted(kinds.items()))},
        "wrench_samples": int(log.wrench.size),
    })


def describe_runlog(doc: Mapping[str, Any], *, max_listed: int = 10) -> str:
    """Text of :func:`runlog_overview` (what ``evslip info`` prints): times in seconds from the
    first window, its absolute time said once; at most ``max_listed`` episodes listed."""

    def us(value: float | None) -> str:
        return "-" if value is None else f"{value:.1f} us"

    src, task = doc["source"], doc["task"]
    where = src.get("path") or src.get("kind") or "?"
    extra = ", ".join(f"{k} {v}" for k, v in src.items() if k not in ("path",)
                      and isinstance(v, (str, int, float)))
    detector = (f" ({task.get('detector')}, {task.get('preset')})" if task.get("detector")
                and task.get("approach") != "baseline" else "")
    lines = [f"file        {doc['path']} (evslip run log, status {doc['status']})",
             f"source      {where}" + (f" ({extra})" if extra else ""),
             f"task        {task.get('name', '?')}: {task.get('approach', '?')}{detector}, "
             f"window {doc['window_us']} us",
             f"sensor      {doc['sensor']['width']} x {doc['sensor']['height']}"]
    if doc["origin_us"] is not None:
        lines.append(f"times       seconds from the first window, t0 = {doc['origin_us']} us")
    win = doc["windows"]
    lines.append(f"windows     {win['n']:,}" + (f" over {win['duration_s']:.6f} s"
                                               if win["duration_s"] is not None else "")
                 + f", {win['slip']:,} slip")
    lines.append(f"stages      {len(doc['stages'])} change(s)")
    for st in doc["stages"]:
        span = ("" if st["duration_s"] is None else f" for {st['duration_s']:.6f} s")
        start = "-" if st["start_s"] is None else f"{st['start_s']:.6f} s"
        lines.append(f"  {st['stage']:<11} from {start}{span} ({st['reason']})")
    th = doc["thresholds"]
    if th is not None:
        lines.append(f"thresholds  raw {th['raw']:g}, edge {th['edge']:g}, corner "
                     f"{th['corner']:g} (S_bias {th['sbias']:g}, floor {th['floor']:g}; "
                     f"{th['n_windows']} sampling windows)")
    ep = doc["episodes"]
    lines.append(f"episodes    {ep['n']} ({ep['windows']} window(s))")
    for e in ep["list"][:max_listed]:
        lines.append(f"  {e['start_s']:.6f} s  {e['n_windows']} window(s)"
                     + ("" if e["complete"] else "  (still on at the end)"))
    if ep["n"] > max_listed:
        lines.append(f"  ... {ep['n'] - max_listed} more")
    cm = doc["commands"]
    text = f"commands    {cm['n']} ({cm['failed']} failed, {cm['retried']} retried)"
    if cm["n"]:
        def one(c: Mapping[str, Any]) -> str:
            force = "-" if c["force_pct"] is None else f"{c['force_pct']:.1f} %"
            return f"{c['t_s']:.6f} s {force}"

        most = cm["max_force_pct"]
        text += (f": first {one(cm['first'])}, last {one(cm['last'])}, max "
                 + ("-" if most is None else f"{most:.1f} %"))
    lines.append(text)
    lat = doc["latency"]
    p = lat["processing"]
    text = (f"latency     processing p50 {us(p['p50_us'])}, p99 {us(p['p99_us'])}, max "
            f"{us(p['max_us'])} over {p['n']} windows")
    if lat["latency"]["n"]:
        q = lat["latency"]
        text += (f"; window end -> result p50 {us(q['p50_us'])}, p99 {us(q['p99_us'])}, "
                 f"max {us(q['max_us'])}")
    lines.append(text + f"; {lat['deadline_misses']} deadline misses "
                        f"(> {lat['deadline_us']:g} us)")
    faults = doc["faults"]
    lines.append(f"faults      {faults['n']}" + (": " + ", ".join(
        f"{kind} {n}" for kind, n in faults["by_kind"].items()) if faults["n"] else ""))
    if doc["wrench_samples"]:
        lines.append(f"F/T         {doc['wrench_samples']:,} samples")
    return "\n".join(lines)
