"""Pick the reader or writer of a recording from its extension and its first bytes.

:func:`open_events` looks at the magic bytes first (they cannot lie about the container), then
at the extension where the magic is shared (a ``%`` header is Prophesee RAW or DAT) or absent
(text). A file whose extension promises one container and whose bytes hold another is an error,
not a guess. Options after the path are forwarded to the reader; an option the reader does not
know is a :class:`~evslip.errors.ConfigError` naming the options it does know.

This module is the top of :mod:`evslip.io`, the registry: it imports the formats (lazily, so that
opening a text file never imports h5py), and no format imports it. What the formats share (the
standard sensor sizes, the geometry options, the ``on_unsorted`` policy, a writer's temporary
file) is in :mod:`evslip.io.common`, at the bottom.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from evslip.core import EventArray, SensorGeometry
from evslip.errors import ConfigError, EventFormatError
from evslip.io import atomic as _atomic
from evslip.io.common import ON_UNSORTED, check_target, checked_chunks
from evslip.io.stream import DEFAULT_CHUNK_SIZE, EventStream

#: Format names returned by :func:`detect_format`.
FORMATS = ("text", "npy", "npz", "hdf5", "rosbag1", "rosbag2", "raw", "dat", "aedat4")

_MAGIC = (
    (b"#ROSBAG V2.0", "rosbag1"),
    (b"\x93NUMPY", "npy"),
    (b"PK\x03\x04", "npz"),
    (b"PK\x05\x06", "npz"),  # an empty zip archive
    (b"\x89HDF\r\n\x1a\n", "hdf5"),
    (b"#!AER-DAT4.0", "aedat4"),
    (b"\x89MCAP", "rosbag2"),
    (b"SQLite format 3\x00", "rosbag2"),
)
_EXTENSIONS = {
    ".txt": "text", ".csv": "text", ".tsv": "text", ".npy": "npy", ".npz": "npz",
    ".h5": "hdf5", ".hdf5": "hdf5", ".hdf": "hdf5", ".bag": "rosbag1", ".db3": "rosbag2",
    ".mcap": "rosbag2", ".raw": "raw", ".dat": "dat", ".aedat4": "aedat4",
}
_WRITE_EXTENSIONS = {".txt": "text", ".csv": "text", ".tsv": "text", ".npy": "npy",
                     ".npz": "npz", ".h5": "hdf5", ".hdf5": "hdf5", ".bag": "rosbag1",
                     ".aedat4": "aedat4"}
WRITE_FORMATS = ("text", "npy", "npz", "hdf5", "rosbag1", "rosbag2", "aedat4")


# --------------------------------------------------------------------------- detection
def detect_format(path: str | os.PathLike[str]) -> str:
    """Name the format of a recording: one of :data:`FORMATS`.

    Raises
    ------
    FileNotFoundError
        The path does not exist.
    EventFormatError
        The bytes match no supported format, or contradict the extension.
    """
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file() or any(p.glob("*.db3")) or any(p.glob("*.mcap")):
            return "rosbag2"
        raise EventFormatError("a folder is read only as a ROS 2 bag (metadata.yaml, .db3 or "
                               ".mcap inside), and this one has none", path=p)
    with open(p, "rb") as f:
        head = f.read(4096)
    ext = p.suffix.lower()
    if not head:
        raise EventFormatError("empty file: no events", path=p, offset=0)
    by_magic = next((name for magic, name in _MAGIC if head.startswith(magic)), None)
    if by_magic is None and ext in (".h5", ".hdf5", ".hdf") and _hdf5_userblock(p):
        by_magic = "hdf5"
    by_ext = _EXTENSIONS.get(ext)
    if by_magic is not None:
        if by_ext is not None and by_ext != by_magic:
            raise EventFormatError(f"the extension {ext!r} says {by_ext} but the file starts like "
                                   f"{by_magic} ({head[:12]!r})", path=p, offset=0)
        return by_magic
    if head.startswith(b"%"):
        # Prophesee RAW and DAT both open with a '%' text header; the extension decides, else
        # the header does (RAW names its event format, DAT says "Data file").
        if by_ext in ("raw", "dat"):
            return by_ext
        header = head.split(b"\n% end", 1)[0].lower()
        if b"evt" in header or b"format" in header:
            return "raw"
        if b"data file" in header:
            return "dat"
    if by_ext in ("npy", "npz", "hdf5", "rosbag1", "rosbag2", "aedat4"):
        raise EventFormatError(f"the extension {ext!r} says {by_ext}, but the file does not start "
                               f"with its signature (starts with {head[:12]!r}): truncated or "
                               "not that format", path=p, offset=0)
    if by_ext in ("raw", "dat"):
        raise EventFormatError(f"a Prophesee {ext} file starts with a '%' header line; this one "
                               f"starts with {head[:12]!r}", path=p, offset=0)
    if _looks_like_text(head):
        return "text"
    raise EventFormatError(f"unknown event-recording format (extension {ext or 'none'!r}, first "
                           f"bytes {head[:12]!r}); supported: {', '.join(FORMATS)}",
                           path=p, offset=0)


def _hdf5_userblock(p: Path) -> bool:
    """HDF5 may sit after a user block of 512, 1024, 2048... bytes."""
    with open(p, "rb") as f:
        for off in (512, 1024, 2048, 4096, 8192):
            f.seek(off)
            if f.read(8) == b"\x89HDF\r\n\x1a\n":
                return True
    return False


def _looks_like_text(head: bytes) -> bool:
    sample = head[:4096]
    if b"\x00" in sample:
        return False
    printable = sum(1 for b in sample if 32 <= b < 127 or b in (9, 10, 13))
    return printable >= 0.98 * len(sample)


# --------------------------------------------------------------------------- opening
def open_events(path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                **options: Any) -> EventStream:
    """Open a recording as a stream of event chunks, whatever its format.

    Parameters
    ----------
    path:
        A file (text/CSV, ``.npy``, ``.npz``, HDF5, ROS 1 ``.bag``, ROS 2 ``.db3``/``.mcap``,
        Prophesee ``.raw``/``.dat``, AEDAT4) or a ROS 2 bag folder.
    chunk_size:
        Maximum number of events per chunk; memory stays bounded by it.
    **options:
        Forwarded to the reader (``geometry``, ``width``/``height``, ``on_unsorted``, ``topic``,
        ``time_unit``... see ``docs/formats.md``). ``format="text"`` etc. skips detection.

    Returns
    -------
    EventStream
        Iterate it for chunks (structured arrays of :data:`evslip.core.EVENT_DTYPE`, sorted
        by ``t``), or call ``read_all()``.

    Raises
    ------
    EventFormatError
        Unknown, corrupt, truncated, unsorted or empty recording.
    ConfigError
        An option the reader does not understand, or a bad option value.
    """
    fmt = options.pop("format", None)
    if fmt is None:
        fmt = detect_format(path)
    elif fmt not in FORMATS:
        raise ConfigError(f"format={fmt!r} is not one of {', '.join(FORMATS)}")
    opener, reader_name = _opener(fmt)
    check_options(options, READ_OPTIONS[fmt], f"{reader_name} ({fmt})", always=("chunk_size",))
    return _call_with_options(opener, reader_name, path, chunk_size=chunk_size, **options)


def read_events(path: str | os.PathLike[str], **options: Any) -> EventArray:
    """Read a whole recording into one :class:`~evslip.core.EventArray` (``open_events(...).read_all()``)."""
    with open_events(path, **options) as stream:
        return stream.read_all()


def _opener(fmt: str) -> tuple[Callable[..., EventStream], str]:
    # Imported here so that opening a text file never imports h5py, rosbags or aedat.
    if fmt == "text":
        from evslip.io.text import TextReader
        return TextReader, "text reader"
    if fmt in ("npy", "npz"):
        from evslip.io.numpy_io import NpyReader, NpzReader
        return (NpyReader if fmt == "npy" else NpzReader), f"{fmt} reader"
    if fmt == "hdf5":
        from evslip.io.hdf5 import Hdf5Reader
        return Hdf5Reader, "HDF5 reader"
    if fmt == "aedat4":
        from evslip.io.aedat import Aedat4Reader
        return Aedat4Reader, "AEDAT4 reader"
    if fmt in ("rosbag1", "rosbag2"):
        from evslip.io.rosbag import open_bag
        return open_bag, "ROS bag reader"
    if fmt == "raw":
        from evslip.io.prophesee import open_raw
        return open_raw, "Prophesee RAW reader"
    if fmt == "dat":
        from evslip.io.prophesee import open_dat
        return open_dat, "Prophesee DAT reader"
    raise ConfigError(f"no reader for format {fmt!r}")


# --------------------------------------------------------------------------- option checks
# Every option a reader or writer takes, declared once per format with its accepted values, and
# checked here before the reader or writer runs: an unknown option or a bad value is one
# ConfigError naming the option, what it accepts and the format's options, in the library as on
# the command line (``tests/io/test_options.py`` fuzzes formats x options).
class _Opt:
    """An option's check: ``check(value)`` is true when ``value`` is accepted; ``what`` says
    what is accepted, in words."""

    def __init__(self, what: str, check: Callable[[Any], bool]) -> None:
        self.what, self.check = what, check


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _choice(*values: Any) -> _Opt:
    return _Opt("one of " + ", ".join(map(repr, values)),
                lambda v: any(v is c if c is None else (isinstance(v, str) and v == c)
                              for c in values))


def _int_range(lo: int, hi: int | None = None, *, none: bool = False) -> _Opt:
    what = f"an integer {lo}..{hi}" if hi is not None else f"an integer >= {lo}"
    return _Opt(what + (" or None" if none else ""),
                lambda v: (none and v is None) or (_is_int(v) and v >= lo
                                                    and (hi is None or v <= hi)))


def _optional_int() -> _Opt:
    return _Opt("an integer or None", lambda v: v is None or _is_int(v))


def _optional_str() -> _Opt:
    return _Opt("a string or None", lambda v: v is None or isinstance(v, str))


_BOOL = _Opt("True or False", lambda v: isinstance(v, (bool, np.bool_)))
_STR = _Opt("a non-empty string", lambda v: isinstance(v, str) and v != "")
_GEOMETRY = _Opt("a SensorGeometry or None", lambda v: v is None or isinstance(v, SensorGeometry))
_SIZE = _int_range(1, 65536, none=True)
_UNSORTED = _choice(*ON_UNSORTED)
_COMMON = {"geometry": _GEOMETRY, "width": _SIZE, "height": _SIZE, "on_unsorted": _UNSORTED}


def _columns_opt(iterable: bool) -> _Opt:
    def ok(v: Any) -> bool:
        if v is None or isinstance(v, str):
            return True
        return iterable and isinstance(v, (list, tuple)) and all(isinstance(c, str) for c in v)
    return _Opt("None or a string of the letters t, x, y, p (e.g. 'xytp')"
                + (" or a list of column names" if iterable else ""), ok)


_ARRAY_UNIT = _choice(None, "s", "ms", "us", "ns")

#: The options of each reader (besides ``chunk_size``), by format.
READ_OPTIONS: dict[str, dict[str, _Opt]] = {
    "text": {**_COMMON, "time_unit": _choice("auto", "s", "ms", "us", "ns"),
             "columns": _columns_opt(True), "block_bytes": _int_range(1)},
    "npy": {**_COMMON, "time_unit": _ARRAY_UNIT, "columns": _columns_opt(False)},
    "npz": {**_COMMON, "time_unit": _ARRAY_UNIT, "columns": _columns_opt(False),
            "key": _optional_str()},
    "hdf5": {**_COMMON, "time_unit": _ARRAY_UNIT, "t_start_us": _optional_int(),
             "t_end_us": _optional_int()},
    "aedat4": {**_COMMON, "stream_id": _int_range(0, none=True)},
    "rosbag1": {**_COMMON, "topic": _optional_str(), "fast": _BOOL},
    "raw": {**_COMMON, "decoder": _choice("auto", "evt3", "evslip")},
    "dat": dict(_COMMON),
}
READ_OPTIONS["rosbag2"] = READ_OPTIONS["rosbag1"]

_BAG_WRITE = {"topic": _STR, "frame_id": _Opt("a string", lambda v: isinstance(v, str)),
              "events_per_message": _int_range(1),
              "message_period_us": _int_range(1, none=True),
              "wrench": _Opt("a structured array of wrench samples or None",
                             lambda v: v is None or isinstance(v, np.ndarray)),
              "wrench_topic": _STR, "storage": _choice("sqlite3", "mcap"), "overwrite": _BOOL}

#: The options of each writer (besides ``geometry`` and ``format``), by format.
WRITE_OPTIONS: dict[str, dict[str, _Opt]] = {
    "text": {"time_unit": _choice("s", "us"), "sep": _choice(None, " ", ",", "\t", ";"),
             "header": _BOOL},
    "npy": {},
    "npz": {"compress": _BOOL},
    "hdf5": {"compression": _choice("gzip", "lzf", None), "compression_level": _int_range(0, 9),
             "chunk_events": _int_range(1), "index_step_us": _int_range(1),
             "layout": _choice("evslip", "dsec")},
    "rosbag1": _BAG_WRITE,
    "rosbag2": _BAG_WRITE,
    "aedat4": {"events_per_packet": _int_range(1)},
}


def check_options(options: dict[str, Any], accepted: dict[str, _Opt], name: str,
                  always: tuple[str, ...] = ()) -> None:
    """Raise :class:`ConfigError` for an option not in ``accepted`` (nor ``always``) or a value
    it does not accept; the message names the option, what it accepts and ``name``'s options."""
    known = ", ".join([*always, *accepted]) or "none"
    unknown = sorted(set(options) - set(accepted) - set(always))
    if unknown:
        raise ConfigError(f"the {name} does not understand option(s) "
                          f"{', '.join(map(repr, unknown))}; it accepts: {known}")
    for key, value in options.items():
        opt = accepted.get(key)
        if opt is not None and not opt.check(value):
            shown = repr(value) if len(repr(value)) <= 60 else type(value).__name__
            raise ConfigError(f"the {name}: {key} must be {opt.what}, got {shown} "
                              f"(its options: {known})")


def _call_with_options(func: Callable[..., Any], name: str, *args: Any, **options: Any) -> Any:
    """Call ``func`` after checking that it takes every option (unless it takes ``**kwargs``)."""
    params = inspect.signature(func).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        known = [n for n, p in params.items()
                 if p.kind in (inspect.Parameter.KEYWORD_ONLY,
                               inspect.Parameter.POSITIONAL_OR_KEYWORD) and n not in ("self", "path")]
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ConfigError(f"the {name} does not understand option(s) "
                              f"{', '.join(map(repr, unknown))}; it accepts: {', '.join(known)}")
    return func(*args, **options)


# --------------------------------------------------------------------------- writing
def _source(events: Any, geometry: SensorGeometry | None
            ) -> tuple[Iterator[np.ndarray], SensorGeometry | None, dict[str, Any]]:
    """Normalise what :func:`write_events` accepts into (chunks, geometry, metadata)."""
    if isinstance(events, EventArray):
        return iter([events.events]), geometry or events.geometry, dict(events.metadata)
    if isinstance(events, EventStream):
        return iter(events), geometry or events.geometry, dict(events.metadata)
    if isinstance(events, np.ndarray):
        return iter([events]), geometry, {}
    if isinstance(events, Iterable):
        return iter(events), geometry, {}
    raise ConfigError("write_events takes an EventArray, an EventStream, an event array or an "
                      f"iterable of event arrays, got {type(events).__name__}")


def write_format(path: str | os.PathLike[str], fmt: str | None) -> str:
    """The writer a target path asks for (see :func:`write_events`)."""
    if fmt is not None:
        if fmt not in WRITE_FORMATS:
            raise ConfigError(f"cannot write format {fmt!r}; writable: {', '.join(WRITE_FORMATS)}")
        return fmt
    s = os.fspath(path)
    ext = Path(s).suffix.lower()
    if ext in _WRITE_EXTENSIONS:
        return _WRITE_EXTENSIONS[ext]
    if s.endswith(("/", os.sep)) or Path(s).is_dir():
        return "rosbag2"
    raise ConfigError(f"cannot tell which format to write from {s!r}: use an extension "
                      f"({', '.join(sorted(_WRITE_EXTENSIONS))}), a folder path ending in '/' "
                      "for a ROS 2 bag, or format=...")


def write_events(path: str | os.PathLike[str], events: Any, *,
                 geometry: SensorGeometry | None = None, format: str | None = None,
                 **options: Any) -> None:
    """Write events, streaming, in the format the path asks for.

    Parameters
    ----------
    path:
        Target file. ``.h5``/``.hdf5`` (evslip HDF5 layout; ``layout="dsec"`` for DSEC's),
        ``.npy``, ``.npz``, ``.txt``/``.csv``/``.tsv`` (text), ``.bag`` (ROS 1), ``.aedat4``
        (AEDAT 4.0, uncompressed), or a folder path ending in ``/`` (ROS 2 bag;
        ``storage="mcap"`` for MCAP).
    events:
        An :class:`EventArray`, an :class:`EventStream`, an event array, or an iterable of
        event arrays (chunks, globally sorted by ``t``).
    geometry:
        Sensor size; taken from ``events`` when it has one. Needed by HDF5, AEDAT4 and bags.
    format:
        One of ``text, npy, npz, hdf5, rosbag1, rosbag2, aedat4`` to override the extension.
    **options:
        Forwarded to the writer (``time_unit`` for text, ``compression`` and ``layout`` for
        HDF5, ``events_per_packet`` for AEDAT4, ``topic``, ``storage``... for bags).

    Raises
    ------
    ConfigError
        Unwritable target (a symbolic link, a device, a FIFO; a full disk) or bad options,
        or events breaking the invariants (unsorted, outside the sensor).

    The file is written aside and renamed into place when complete (see
    :mod:`evslip.io.atomic`): a failure, or a Ctrl-C (``KeyboardInterrupt``, raised between
    chunks), leaves no output and an existing target untouched.
    """
    with _atomic.deferred_interrupts():
        try:
            _write_events(path, events, geometry=geometry, format=format, **options)
        except OSError as exc:  # a full disk under a writer's own temporaries (npz columns)
            if _atomic.is_full(exc):
                raise _atomic.output_error(os.fspath(path), exc) from None
            raise


def _write_events(path: str | os.PathLike[str], events: Any, *,
                  geometry: SensorGeometry | None, format: str | None, **options: Any) -> None:
    check_target(os.fspath(path).rstrip("/") or os.fspath(path))
    fmt = write_format(path, format)
    check_options(options, WRITE_OPTIONS[fmt], f"{fmt} writer", always=("geometry", "format"))
    if not _GEOMETRY.check(geometry):
        raise ConfigError(f"the {fmt} writer: geometry must be {_GEOMETRY.what}, got "
                          f"{geometry!r}")
    chunks, geometry, _ = _source(events, geometry)
    target = os.fspath(path)
    if fmt in ("hdf5", "rosbag1", "rosbag2", "aedat4") and geometry is None:
        raise ConfigError(f"writing {fmt} needs the sensor geometry: pass geometry=SensorGeometry(w, h)")
    chunks = checked_chunks(chunks, geometry, target)
    if fmt == "text":
        from evslip.io.text import write_text
        _call_with_options(write_text, "text writer", target, chunks, geometry=geometry, **options)
    elif fmt == "npy":
        from evslip.io.numpy_io import write_npy
        _call_with_options(write_npy, "npy writer", target, chunks, geometry=geometry, **options)
    elif fmt == "npz":
        from evslip.io.numpy_io import write_npz
        _call_with_options(write_npz, "npz writer", target, chunks, geometry=geometry, **options)
    elif fmt == "hdf5":
        from evslip.io.hdf5 import write_hdf5
        _call_with_options(write_hdf5, "HDF5 writer", target, chunks, geometry=geometry, **options)
    elif fmt == "aedat4":
        from evslip.io.aedat_writer import write_aedat4
        _call_with_options(write_aedat4, "AEDAT4 writer", target, chunks, geometry=geometry,
                           **options)
    else:
        from evslip.io.rosbag_writer import write_bag
        ros_version = 1 if fmt == "rosbag1" else 2
        write_bag(target.rstrip("/") if ros_version == 2 else target, chunks, geometry,
                  ros_version=ros_version, **options)
