"""Text / CSV event files, one event per line: ``t x y p`` (Event Camera Dataset layout).

Reading is streaming: the file is read in blocks of bytes, a numba kernel
(:func:`evslip.io._kernels.parse_text`) parses the complete lines of each block into the event
array, and the incomplete last line is carried over to the next block, so neither the block
size nor ``chunk_size`` changes the events. Times are turned into integer microseconds from
their decimal digits, never through a float, and rounded to the nearest microsecond (halves
upward): ``43.499039001`` s is ``43499039`` us and the Event Camera Dataset's
``49.007117999`` (49 007 118 us plus float noise in its conversion to seconds) is ``49007118``
us. Every digit counts: a time that does not fit int64 microseconds is an error, never
wrapped or shortened.

Accepted: separators space, tab, comma or semicolon (blanks around them are ignored); lines
ending in ``\\n`` or ``\\r\\n``; blank lines and comment lines starting with ``#`` or ``%``
anywhere; one header line naming the columns (``t,x,y,p``, ``timestamp x y polarity``...)
before the first event; polarity ``1``/``0`` or ``1``/``-1``. See ``docs/formats.md`` for the
time-unit and geometry policies.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, MAX_COORD, EventArray, SensorGeometry
from evslip.errors import ConfigError, EventFormatError
from evslip.io import _kernels as K
from evslip.io.common import (
    check_on_unsorted,
    commit_part,
    geometry_from_options,
    open_part,
    remove_part,
    scan_geometry,
    smallest_standard_sensor,
)
from evslip.io.stream import DEFAULT_CHUNK_SIZE, EventStream

#: Decimal exponent from each time unit to microseconds.
TIME_UNITS = {"s": 6, "ms": 3, "us": 0, "ns": -3}
#: Bytes read from the file at a time (the carried-over partial line is added to it).
DEFAULT_BLOCK_BYTES = 1 << 22
#: A longer line is an error (this is not a text event file).
MAX_LINE_BYTES = 4096
_PROLOGUE_BYTES = 1 << 20
_EVSLIP_TAG = b"evslip-events"

_ROLE_NAMES = {
    "t": ("t", "ts", "time", "timestamp", "timestamps", "stamp"),
    "x": ("x", "col", "column", "u"),
    "y": ("y", "row", "v"),
    "p": ("p", "pol", "polarity", "polarities", "on"),
}
_UNIT_SUFFIX = re.compile(r"^(?P<name>[a-z]+?)[\s_\-\[\(]*(?P<unit>s|sec|ms|us|µs|ns)?[\]\)]*$")
_SPLIT = re.compile(rb"[\s,;]+")
_ERRORS = {
    K.ERR_NUMBER: "a field is not a decimal number",
    K.ERR_FIELDS: "expected exactly four fields 't x y p' on the line",
    K.ERR_LONG_LINE: f"a line longer than {MAX_LINE_BYTES} bytes: not a text event file?",
    K.ERR_COORD: f"x and y must be integers in 0..{MAX_COORD}",
    K.ERR_POLARITY: "polarity must be 1 (ON) or 0 / -1 (OFF)",
    K.ERR_OVERFLOW: "the timestamp does not fit int64 microseconds",
    K.ERR_FRACTION: ("a fractional timestamp, but the first event had an integer one so the unit "
                     "was taken as microseconds; pass time_unit='s' (or 'ms', 'ns')"),
}


def _parse_columns(columns: str | Iterable[str]) -> np.ndarray:
    names = list(columns.replace(",", "").replace(" ", "")) if isinstance(columns, str) else list(columns)
    if sorted(names) != ["p", "t", "x", "y"]:
        raise ConfigError(f"columns={columns!r} must be an order of the four letters t, x, y, p "
                          "(e.g. 'txyp', 'xytp')")
    return np.array([names.index(r) for r in "txyp"], dtype=np.int64)


_SIZE_SUFFIX = re.compile(r"^(?P<name>.+?)@(?P<size>\d+)$")


def _header_roles(line: bytes, path: str, offset: int
                  ) -> tuple[np.ndarray, str | None, SensorGeometry | None]:
    """Column roles, a time unit if the time column's name carries one (``t_us``), and the
    sensor size if the x and y names carry it (faery's ``t,x@240,y@180,on``)."""
    names = [n for n in _SPLIT.split(line.strip().lower().replace(b'"', b"")) if n]
    roles: dict[str, int] = {}
    sizes: dict[str, int] = {}
    unit = None
    for i, raw in enumerate(names):
        text = raw.decode("utf-8", "replace")
        size = _SIZE_SUFFIX.match(text)
        if size is not None:
            text = size["name"]
        m = _UNIT_SUFFIX.match(text)
        role = None
        if m is not None:
            role = next((r for r, aliases in _ROLE_NAMES.items() if m["name"] in aliases), None)
        if role is None or role in roles or (size is not None and role not in "xy"):
            raise EventFormatError(f"header line {line.strip()[:80]!r} does not name the four "
                                   "columns t, x, y, p; pass columns='txyp' (in file order; "
                                   "CLI: --columns txyp) to read the columns by position",
                                   path=path, offset=offset)
        roles[role] = i
        if size is not None:
            sizes[role] = int(size["size"])
        if role == "t" and m["unit"]:
            unit = {"sec": "s", "µs": "us"}.get(m["unit"], m["unit"])
    if len(roles) != 4:
        raise EventFormatError(f"header line {line.strip()[:80]!r} names {len(names)} columns, "
                               "expected t, x, y, p", path=path, offset=offset)
    geometry = None
    if len(sizes) == 2:
        try:
            geometry = SensorGeometry(sizes["x"], sizes["y"])
        except ValueError as exc:
            raise EventFormatError(f"header line {line.strip()[:80]!r}: bad sensor size ({exc})",
                                   path=path, offset=offset) from None
    return np.array([roles[r] for r in "txyp"], dtype=np.int64), unit, geometry


class TextReader(EventStream):
    """Streaming reader of ``t x y p`` text/CSV files.

    Parameters
    ----------
    path:
        The text file.
    chunk_size:
        Events per chunk (the last may be shorter).
    geometry, width, height:
        Sensor size. Without them: the size written by :func:`write_text` in its
        ``# evslip-events`` comment, else a first pass over the file finds the largest ``x``
        and ``y`` and takes the smallest standard sensor holding them (DAVIS240C 240x180,
        DAVIS346 346x260, 640x480, 1280x720), else the bounding size.
    time_unit:
        ``"s"``, ``"ms"``, ``"us"``, ``"ns"`` or ``"auto"`` (default): the ``# evslip-events``
        comment, else a unit in the header's time column name (``t_us``, ``time[s]``), else
        seconds if the first event's time has a decimal point or exponent, integer
        microseconds otherwise (a later fractional time is then an error, not a guess).
    columns:
        Column order, e.g. ``"xytp"``; default from the header line, else ``"txyp"``. Given,
        it wins: the header line is then skipped, not interpreted (its unit or size suffixes
        still count if it can be read). A header may carry the sensor size in the x and y
        names, as faery writes it: ``t,x@240,y@180,on``.
    on_unsorted:
        ``"error"`` (default): an event older than the one before it raises
        :class:`EventFormatError` with its byte offset and line. ``"drop"``: such events
        (older than the newest kept) are skipped and counted in :attr:`dropped`.
    block_bytes:
        Bytes read per system call (tests vary it to exercise the carried-over lines).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "ev.txt"
    >>> _ = f.write_text("0.000001 3 4 1\\n0.0000025 5 6 0\\n49.007117999 7 8 1\\n")
    >>> TextReader(f).read_all().events["t"].tolist()  # the nearest us, halves upward
    [1, 3, 49007118]
    """

    format_name = "text"

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 geometry: SensorGeometry | None = None, width: int | None = None,
                 height: int | None = None, time_unit: str = "auto",
                 columns: str | Iterable[str] | None = None, on_unsorted: str = "error",
                 block_bytes: int = DEFAULT_BLOCK_BYTES) -> None:
        super().__init__(path, chunk_size=chunk_size)
        if time_unit != "auto" and time_unit not in TIME_UNITS:
            raise ConfigError(f"time_unit={time_unit!r} is not one of auto, {', '.join(TIME_UNITS)}")
        if not isinstance(block_bytes, (int, np.integer)) or block_bytes <= 0:
            raise ConfigError(f"block_bytes must be a positive integer, got {block_bytes!r}")
        self.on_unsorted = check_on_unsorted(on_unsorted)
        self.block_bytes = int(block_bytes)
        self._force_general = False  # tests set it to compare the two kernels
        self.dropped = 0
        self._geometry = geometry_from_options(geometry, width, height)
        self._scanned: SensorGeometry | None = None
        self._read_prologue(time_unit, None if columns is None else _parse_columns(columns))

    # ------------------------------------------------------------------ set-up
    def _read_prologue(self, time_unit: str, roles: np.ndarray | None) -> None:
        """Find the first event line, the header, and the ``# evslip-events`` comment."""
        with open(self.path, "rb") as f:
            head = f.read(_PROLOGUE_BYTES)
        tags: dict[str, str] = {}
        header_roles, header_unit, header_geometry = None, None, None
        header_seen = False
        pos = 0
        first = None
        while pos < len(head):
            nl = head.find(b"\n", pos)
            stop = len(head) if nl < 0 else nl + 1
            if nl < 0 and len(head) == _PROLOGUE_BYTES:
                break
            if (nl if nl >= 0 else len(head)) - pos > MAX_LINE_BYTES:
                line_no = head.count(b"\n", 0, pos) + 1
                raise EventFormatError(f"line {line_no}: {_ERRORS[K.ERR_LONG_LINE]}",
                                       path=self.path, offset=pos)
            line = head[pos:stop].strip()
            if not line:
                pass
            elif line[:1] in (b"#", b"%"):
                if _EVSLIP_TAG in line:
                    for tok in line.split()[2:]:
                        key, _, value = tok.decode("ascii", "replace").partition("=")
                        tags[key] = value
            elif line[:1].isalpha() or line[:1] == b'"':
                if header_seen:
                    raise EventFormatError(f"a second header line {line[:80]!r}", path=self.path,
                                           offset=pos)
                header_seen = True
                try:
                    header_roles, header_unit, header_geometry = _header_roles(line, self.path,
                                                                               pos)
                except EventFormatError:
                    if roles is None:  # nothing else says the columns
                        raise
                    # columns= given: an unreadable header is only skipped
            else:
                first = (pos, line)
                break
            pos = stop
        if first is None:
            if len(head) < _PROLOGUE_BYTES:
                raise EventFormatError("no events (only blank, comment or header lines)",
                                       path=self.path, offset=len(head))
            raise EventFormatError(f"no event line in the first {_PROLOGUE_BYTES} bytes",
                                   path=self.path, offset=pos)
        self._data_offset = first[0]
        if roles is None:
            if header_roles is not None:
                roles = header_roles
            elif "columns" in tags:
                try:
                    roles = _parse_columns(tags["columns"])
                except ConfigError as exc:
                    raise EventFormatError(str(exc), path=self.path) from None
            else:
                roles = np.arange(4, dtype=np.int64)
        self._roles = roles
        self._int_time_only = False
        if time_unit == "auto":
            if tags.get("time_unit") in TIME_UNITS:
                time_unit = tags["time_unit"]
            elif header_unit is not None:
                time_unit = header_unit
            else:
                fields = _SPLIT.split(first[1])
                tfield = fields[roles[0]] if len(fields) > roles[0] else b""
                if any(c in tfield for c in (b".", b"e", b"E")):
                    time_unit = "s"
                else:
                    time_unit, self._int_time_only = "us", True
        self.time_unit = time_unit
        if self._geometry is None and header_geometry is not None:
            self._geometry = header_geometry
        if self._geometry is None and "width" in tags and "height" in tags:
            try:
                self._geometry = SensorGeometry(int(tags["width"]), int(tags["height"]))
            except ValueError:
                raise EventFormatError(f"bad sensor size in the evslip comment: {tags}",
                                       path=self.path) from None

    @property
    def geometry(self) -> SensorGeometry:
        if self._geometry is not None:
            return self._geometry
        if self._scanned is None:
            self._scanned = scan_geometry(self._parse(K.CHECK_NONE, None, reuse=True))
        return self._scanned

    @property
    def metadata(self) -> dict[str, Any]:
        meta = super().metadata
        meta["time_unit"] = self.time_unit
        meta["columns"] = "".join("txyp"[list(self._roles).index(i)] for i in range(4))
        return meta

    # ------------------------------------------------------------------ reading
    def _chunks(self) -> Iterator[np.ndarray]:
        geometry = self.geometry
        mode = K.CHECK_ERROR if self.on_unsorted == "error" else K.CHECK_DROP
        self.dropped = 0
        n = 0
        for chunk in self._parse(mode, geometry):
            n += chunk.shape[0]
            yield chunk
        if n == 0:
            raise EventFormatError("no events", path=self.path)

    def read_all(self) -> EventArray:
        """Read the whole file in one pass into one growing array.

        Without a known sensor size the events are parsed without the bounds check and the
        size is then chosen to hold them all (the same policy as :attr:`geometry`), so the
        file is read once, not twice.
        """
        mode = K.CHECK_ERROR if self.on_unsorted == "error" else K.CHECK_DROP
        self.dropped = 0
        geometry = self._geometry if self._geometry is not None else self._scanned
        events = next(self._parse(mode, geometry, grow=True))
        if events.shape[0] == 0:
            raise EventFormatError("no events", path=self.path)
        if geometry is None:
            self._scanned = smallest_standard_sensor(int(events["x"].max()), int(events["y"].max()))
        return EventArray(events, self.geometry, self.metadata, validate=False)

    def _parse(self, check_mode: int, geometry: SensorGeometry | None, *,
               reuse: bool = False, grow: bool = False) -> Iterator[np.ndarray]:
        """Yield chunks of ``chunk_size`` events (``reuse``: one scratch array, for the scan;
        ``grow``: yield one array holding every event)."""
        width = 0 if geometry is None else geometry.width
        height = 0 if geometry is None else geometry.height
        unit_exp = TIME_UNITS[self.time_unit]
        # the fast kernel takes the usual 't x y p' lines in s or integer us; parse_text the rest
        fast = (self.time_unit in ("s", "us") and list(self._roles) == [0, 1, 2, 3]
                and not self._force_general)
        seconds = self.time_unit == "s"
        has_last, last_t = False, 0
        emitted = 0
        capacity = self.chunk_size
        if grow:  # guess the count from the size of the first lines, grow if short
            sample = min(os.path.getsize(self.path) - self._data_offset, 1 << 16)
            with open(self.path, "rb") as f:
                f.seek(self._data_offset)
                lines = max(1, f.read(sample).count(b"\n"))
            capacity = int((os.path.getsize(self.path) - self._data_offset) / (sample / lines)
                           * 1.02) + 1024
        out = np.empty(capacity, dtype=EVENT_DTYPE)
        fields = (out["t"], out["x"], out["y"], out["p"])
        n_out = 0
        with open(self.path, "rb") as f:
            f.seek(self._data_offset)
            base = self._data_offset  # file offset of buf[0]
            # one buffer, refilled in place: the carried-over partial line (at most
            # MAX_LINE_BYTES, longer is an error) moves to the front, the next block follows
            buf = np.empty(self.block_bytes + MAX_LINE_BYTES + 2, dtype=np.uint8)
            view = memoryview(buf)
            pos = end = 0
            final = False
            while True:
                status = K.SLOW_LINE
                if fast:
                    status, pos, n_out, has_last, last_t, dropped = K.parse_text_fast(
                        buf, pos, end, seconds, check_mode, has_last, last_t, width,
                        height, *fields, n_out)
                    self.dropped += dropped
                if status == K.SLOW_LINE or (status == K.NEED_MORE
                                             and (final or end - pos > MAX_LINE_BYTES)):
                    status, pos, n_out, has_last, last_t, dropped, code, err_pos = K.parse_text(
                        buf, pos, end, final, self._roles, unit_exp,
                        self._int_time_only, check_mode, has_last, last_t, width, height,
                        *fields, n_out, MAX_LINE_BYTES, fast)
                    self.dropped += dropped
                    if status == K.ERROR:
                        self._raise(code, base + err_pos, emitted + n_out, geometry,
                                    buf[:end], pos, last_t)
                    if status == K.LINE_DONE:
                        continue
                if grow and status == K.FULL:
                    bigger = np.empty(out.shape[0] + out.shape[0] // 2 + 1024, dtype=EVENT_DTYPE)
                    bigger[:n_out] = out[:n_out]
                    out = bigger
                    fields = (out["t"], out["x"], out["y"], out["p"])
                    continue
                if grow and final and status != K.FULL:
                    # a guess far too large (long lines after short ones) is not kept
                    yield out[:n_out] if 2 * n_out >= out.shape[0] else out[:n_out].copy()
                    return
                if status == K.FULL or (final and n_out):
                    emitted += n_out
                    yield out[:n_out]
                    if not reuse:
                        out = np.empty(self.chunk_size, dtype=EVENT_DTYPE)
                        fields = (out["t"], out["x"], out["y"], out["p"])
                    n_out = 0
                    if status == K.FULL:
                        continue
                if final:
                    return
                rest = end - pos
                buf[:rest] = buf[pos:end]
                got = f.readinto(view[rest:rest + self.block_bytes])
                if not got:
                    final = True
                base += pos
                pos, end = 0, rest + got

    def _raise(self, code: int, offset: int, index: int, geometry: SensorGeometry | None,
               buf: np.ndarray, rel: int, last_t: int) -> None:
        """Raise for a kernel error at file ``offset``; ``buf[rel:]`` starts the bad line."""
        line_no = self._line_number(offset)
        nl = np.flatnonzero(buf[rel:rel + MAX_LINE_BYTES] == 10)
        text = bytes(buf[rel:rel + (int(nl[0]) if nl.size else 80)]).decode("ascii", "replace")
        text = text.strip()[:80]
        if code == K.ERR_UNSORTED:
            what = (f"timestamps are not sorted: event {index} ({text!r}) is older than the "
                    f"event before it (t={last_t} us); open with on_unsorted='drop' to skip such "
                    "events (CLI: --on-unsorted drop)")
        elif code == K.ERR_OUTSIDE:
            what = (f"event {index} ({text!r}) is outside the {geometry} sensor; pass "
                    "geometry=/width=/height= for the real sensor size (CLI: --width --height)")
        else:
            what = f"{_ERRORS.get(code, 'corrupt line')}: {text!r}"
        raise EventFormatError(f"line {line_no}: {what}", path=self.path, offset=offset)

    def _line_number(self, offset: int) -> int:
        count = 0
        with open(self.path, "rb") as f:
            done = 0
            while done < offset:
                data = f.read(min(1 << 24, offset - done))
                if not data:
                    break
                count += data.count(b"\n")
                done += len(data)
        return count + 1


# ---------------------------------------------------------------------- writing
def write_text(path: str | os.PathLike[str], chunks: Iterable[np.ndarray], *,
               geometry: SensorGeometry | None = None, time_unit: str = "s",
               sep: str | None = None, header: bool = True) -> None:
    """Write events as ``t x y p`` lines (streaming, chunk by chunk).

    Parameters
    ----------
    path:
        Target; written aside and renamed when complete (:mod:`evslip.io.atomic`).
    chunks:
        Event arrays (``EVENT_DTYPE``) in time order.
    geometry:
        Recorded in the ``# evslip-events`` comment so that reading it back needs no scan.
    time_unit:
        ``"s"``: seconds with exactly six decimals (as the Event Camera Dataset, exact);
        ``"us"``: integer microseconds.
    sep:
        Field separator; default ``","`` for ``.csv``, tab for ``.tsv``, else a space.
    header:
        Write the one-line ``# evslip-events ...`` comment (columns, unit, sensor size) first.
    """
    if time_unit not in ("s", "us"):
        raise ConfigError(f"the text writer writes time_unit 's' or 'us', not {time_unit!r}")
    ext = Path(path).suffix.lower()
    if sep is None:
        sep = {".csv": ",", ".tsv": "\t"}.get(ext, " ")
    if sep not in (" ", ",", "\t", ";"):
        raise ConfigError(f"sep={sep!r} must be a space, ',', tab or ';'")
    target = os.fspath(path)
    f = open_part(target)  # (before the try: a .part it could not open is not ours to remove)
    try:
        with f:
            if header:
                size = "" if geometry is None else f" width={geometry.width} height={geometry.height}"
                f.write(f"# {_EVSLIP_TAG.decode()} columns=t,x,y,p time_unit={time_unit}"
                        f"{size}\n".encode())
            out = np.empty(0, dtype=np.uint8)
            for chunk in chunks:
                if chunk.shape[0] == 0:
                    continue
                need = 48 * chunk.shape[0]
                if out.shape[0] < need:
                    out = np.empty(need, dtype=np.uint8)
                n = K.format_text(chunk["t"], chunk["x"], chunk["y"], chunk["p"],
                                  time_unit == "s", ord(sep), out)
                f.write(out[:n].tobytes())
        commit_part(f)
    finally:
        remove_part(f)
