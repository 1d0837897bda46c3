"""NumPy ``.npy`` and ``.npz`` event files (never with pickle).

Read: a 1-D structured array with fields ``t, x, y, p`` (any order, any numeric dtypes;
aliases ``ts``/``timestamp``, ``pol``/``polarity``/``on``; polarity bool, 0/1 or -1/+1), or a
2-D ``(N, 4)`` numeric array whose columns are ``t x y p`` (``columns=`` for another order).
A ``.npz`` holds either one such array or four 1-D arrays named ``t, x, y, p`` (plus the
optional 0-d ``width`` and ``height`` that :func:`write_npz` stores). ``.npy`` files are
memory-mapped and ``.npz`` members are read through their zip stream, chunk by chunk, so
memory stays bounded by ``chunk_size``.

Times: integer fields are microseconds; a float time field needs ``time_unit=`` (``"s"``,
``"ms"``, ``"us"``, ``"ns"``) unless all its values are integral (then microseconds); floats
are rounded to the nearest microsecond.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from typing import Any, BinaryIO

import numpy as np

from evslip.core import (
    EVENT_DTYPE,
    SensorGeometry,
    column_dtype_problem,
    geometry_from_values,
)
from evslip.errors import ConfigError, EventFormatError
from evslip.io.common import (
    COLUMN_ALIASES,
    OrderGuard,
    array_reader_options,
    cannot_create,
    commit_part,
    convert_columns,
    open_part,
    remove_part,
    scan_geometry,
)
from evslip.io.stream import DEFAULT_CHUNK_SIZE, EventStream

_MAGIC = b"\x93NUMPY"


class _Layout:
    """How to pull t, x, y, p out of an array: field names or column indices."""

    def __init__(self, dtype: np.dtype, shape: tuple[int, ...], columns: str | None,
                 path: str, what: str) -> None:
        self.fields: dict[str, str | int] = {}
        if dtype.hasobject:
            raise EventFormatError(f"{what} holds Python objects; only numeric arrays are read "
                                   "(pickle is never used)", path=path)
        if dtype.names is not None:
            if len(shape) != 1:
                raise EventFormatError(f"{what}: a structured event array must be 1-D, got shape "
                                       f"{shape}", path=path)
            lower = {n.lower(): n for n in dtype.names}
            for role, aliases in COLUMN_ALIASES.items():
                name = next((lower[a] for a in aliases if a in lower), None)
                if name is None:
                    raise EventFormatError(f"{what} has fields {dtype.names}, none of them is "
                                           f"{role!r} (or {', '.join(aliases[1:]) or 'an alias'})",
                                           path=path)
                self.fields[role] = name
            dtypes = {r: dtype.fields[n][0] for r, n in self.fields.items()}
            self.labels = {r: f"{what}: field {n!r}" for r, n in self.fields.items()}
        else:
            if len(shape) != 2 or shape[1] != 4:
                raise EventFormatError(f"{what} has shape {shape}; expected a structured array or "
                                       "an (N, 4) array of t, x, y, p columns", path=path)
            order = columns or "txyp"
            if sorted(order) != ["p", "t", "x", "y"]:
                raise ConfigError(f"columns={columns!r} must be an order of t, x, y, p")
            self.fields = {r: order.index(r) for r in "txyp"}
            dtypes = dict.fromkeys("txyp", dtype)
            self.labels = {r: f"{what}: column {i} ({r})" for r, i in self.fields.items()}
        for role, dt in dtypes.items():
            problem = column_dtype_problem(dt, role)
            if problem is not None:
                raise EventFormatError(f"{self.labels[role]} {problem}", path=path)

    def get(self, block: np.ndarray, role: str) -> np.ndarray:
        key = self.fields[role]
        return block[key] if isinstance(key, str) else block[:, key]


class _ArrayReader(EventStream):
    """Shared logic: blocks of a (possibly memory-mapped) array -> checked event chunks."""

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int, geometry, width, height,
                 time_unit, on_unsorted) -> None:
        super().__init__(path, chunk_size=chunk_size)
        self.time_unit, self.on_unsorted, self._geometry = array_reader_options(
            time_unit, on_unsorted, geometry, width, height)
        self._scanned: SensorGeometry | None = None
        self.dropped = 0

    # subclasses: _blocks() -> iterator of (t, x, y, p) column blocks; _n; _guard_offsets()
    def _events(self) -> Iterator[np.ndarray]:
        first = 0
        for t, x, y, p in self._blocks():
            chunk = convert_columns(t, x, y, p, self.time_unit, self.path, first, self._labels)
            first += chunk.shape[0]
            yield chunk

    @property
    def geometry(self) -> SensorGeometry:
        if self._geometry is not None:
            return self._geometry
        if self._scanned is None:
            self._scanned = scan_geometry(self._events())
        return self._scanned

    def _chunks(self) -> Iterator[np.ndarray]:
        if self._n == 0:
            raise EventFormatError("no events", path=self.path)
        guard = OrderGuard(self.path, self.geometry, self.on_unsorted, **self._guard_offsets())
        for chunk in self._events():
            chunk = guard(chunk)
            self.dropped = guard.dropped
            if chunk.shape[0]:
                yield chunk

    def _guard_offsets(self) -> dict[str, Any]:
        return {}


class NpyReader(_ArrayReader):
    """Streaming reader of a ``.npy`` event array (memory-mapped; ``allow_pickle=False``).

    Parameters
    ----------
    geometry, width, height:
        Sensor size; default: the smallest standard sensor holding the largest ``x``, ``y``
        (a first pass over the file), see ``docs/formats.md``.
    time_unit:
        Unit of a floating-point time field (``"s"``, ``"ms"``, ``"us"``, ``"ns"``); also
        scales integer times (default microseconds).
    columns:
        Column order of a 2-D ``(N, 4)`` array (default ``"txyp"``).
    on_unsorted:
        ``"error"`` (default, with the event's byte offset) or ``"drop"`` (see ``OrderGuard``).
    """

    format_name = "npy"

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 geometry: SensorGeometry | None = None, width: int | None = None,
                 height: int | None = None, time_unit: str | None = None,
                 columns: str | None = None, on_unsorted: str = "error") -> None:
        super().__init__(path, chunk_size=chunk_size, geometry=geometry, width=width,
                         height=height, time_unit=time_unit, on_unsorted=on_unsorted)
        self._array, self._header_bytes = _open_npy_mmap(self.path)
        self._layout = _Layout(self._array.dtype, self._array.shape, columns, self.path, "the array")
        self._labels = self._layout.labels
        self._n = int(self._array.shape[0])

    def _blocks(self):
        lay = self._layout
        for i in range(0, self._n, self.chunk_size):
            block = self._array[i:i + self.chunk_size]
            yield tuple(np.asarray(lay.get(block, r)) for r in "txyp")

    def _guard_offsets(self) -> dict[str, Any]:
        if self._array.dtype.names is None:
            return {}
        return {"byte_offset": self._header_bytes, "itemsize": self._array.dtype.itemsize}

    def close(self) -> None:
        mm = getattr(self._array, "_mmap", None)
        self._array = None
        if mm is not None:
            mm.close()


def _read_npy_header(f: BinaryIO, path: str, base: int = 0) -> tuple[np.dtype, tuple[int, ...], bool, int]:
    """Parse a .npy header without ``np.load`` so that every defect is an EventFormatError."""
    magic = f.read(8)
    if len(magic) < 8 or not magic.startswith(_MAGIC):
        raise EventFormatError("not a .npy array (bad magic)", path=path, offset=base)
    major = magic[6]
    if major not in (1, 2, 3):
        raise EventFormatError(f"unsupported .npy version {major}", path=path, offset=base + 6)
    start = 10 if major == 1 else 12
    pos0 = f.tell() - 8
    # numpy's own header parser reads literals only (no code runs); version 3 differs from 2
    # only in the header's text encoding (utf8 field names), read here as version 2.
    read_header = (np.lib.format.read_array_header_1_0 if major == 1
                   else np.lib.format.read_array_header_2_0)
    try:
        shape, fortran, dtype = read_header(f)
        shape = tuple(shape)
    except Exception as exc:  # any malformed or truncated header -> a format error
        raise EventFormatError(f"corrupt .npy header ({type(exc).__name__}: {exc})", path=path,
                               offset=base + start) from None
    hlen = f.tell() - pos0 - start
    if not all(isinstance(s, int) and s >= 0 for s in shape):
        raise EventFormatError(f"corrupt .npy header: shape {shape}", path=path, offset=base + start)
    if fortran and len(shape) > 1:
        raise EventFormatError("Fortran-ordered 2-D arrays are not read; save C-ordered",
                               path=path, offset=base + start)
    if dtype.hasobject:
        raise EventFormatError("the array holds Python objects; evslip never unpickles",
                               path=path, offset=base + start)
    return dtype, shape, fortran, start + hlen


def _open_npy_mmap(path: str) -> tuple[np.ndarray, int]:
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        dtype, shape, _, header_bytes = _read_npy_header(f, path)
    count = int(np.prod(shape)) if shape else 1
    need = header_bytes + count * dtype.itemsize
    if size < need:
        raise EventFormatError(f"truncated .npy: {size} bytes, the header announces {need}",
                               path=path, offset=size)
    if count == 0:
        return np.zeros(shape, dtype=dtype), header_bytes
    return np.memmap(path, dtype=dtype, mode="r", offset=header_bytes, shape=shape), header_bytes


class NpzReader(_ArrayReader):
    """Streaming reader of a ``.npz`` archive (members read through the zip stream).

    Options as :class:`NpyReader`, plus ``key=`` to name the member holding a structured or
    ``(N, 4)`` array when there are several. Geometry defaults to the archive's ``width`` /
    ``height`` members when present.
    """

    format_name = "npz"

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 geometry: SensorGeometry | None = None, width: int | None = None,
                 height: int | None = None, time_unit: str | None = None,
                 columns: str | None = None, key: str | None = None,
                 on_unsorted: str = "error") -> None:
        super().__init__(path, chunk_size=chunk_size, geometry=geometry, width=width,
                         height=height, time_unit=time_unit, on_unsorted=on_unsorted)
        try:
            self._zip = zipfile.ZipFile(self.path)
            names = {n[:-4] if n.endswith(".npy") else n: n for n in self._zip.namelist()}
            self._members = names
            headers = {k: self._header(v) for k, v in names.items()}
        except EventFormatError:
            raise
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError,
                NotImplementedError, RuntimeError, zlib.error) as exc:
            raise EventFormatError(f"corrupt .npz archive ({type(exc).__name__}: {exc})",
                                   path=self.path) from None
        lower = {k.lower(): k for k in names}
        split = {r: next((lower[a] for a in COLUMN_ALIASES[r] if a in lower), None) for r in "txyp"}
        if key is None and all(split.values()):
            self._split = {r: split[r] for r in "txyp"}
            lengths = {headers[k][1] for k in self._split.values()}
            if len(lengths) != 1 or any(len(s) != 1 for s in lengths):
                raise EventFormatError(f"the t, x, y, p members have shapes {sorted(lengths)}; "
                                       "they must be 1-D and of one length", path=self.path)
            self._labels = {r: f"member {k!r}" for r, k in self._split.items()}
            for role, k in self._split.items():
                problem = column_dtype_problem(headers[k][0], role)
                if problem is not None:
                    raise EventFormatError(f"member {k!r} {problem}", path=self.path)
            self._n = int(next(iter(lengths))[0])
        else:
            candidates = [k for k, (dt, shp) in headers.items()
                          if k not in ("width", "height") and (dt.names or len(shp) == 2)]
            if key is not None:
                if key not in headers:
                    raise ConfigError(f"key={key!r} is not in the archive (members: "
                                      f"{', '.join(sorted(headers))})")
                candidates = [key]
            if len(candidates) != 1:
                raise EventFormatError("cannot tell which member holds the events (found "
                                       f"{candidates or 'none'} among {sorted(headers)}); "
                                       "pass key=", path=self.path)
            self._split = None
            self._key = candidates[0]
            dt, shp = headers[self._key]
            self._layout = _Layout(dt, shp, columns, self.path, f"member {self._key!r}")
            self._labels = self._layout.labels
            self._n = int(shp[0])
        if self._geometry is None and "width" in headers and "height" in headers:
            try:
                self._geometry = geometry_from_values(self._load_small("width"),
                                                      self._load_small("height"))
            except (ValueError, TypeError, zipfile.BadZipFile, OSError, EOFError, zlib.error) as exc:
                raise EventFormatError(f"bad width/height members ({exc})", path=self.path) from None

    def _header(self, member: str) -> tuple[np.dtype, tuple[int, ...]]:
        with self._zip.open(member) as f:
            dtype, shape, _, _ = _read_npy_header(f, self.path)
        return dtype, shape

    def _load_small(self, name: str) -> np.ndarray:
        with self._zip.open(self._members[name]) as f:
            dtype, shape, _, _ = _read_npy_header(f, self.path)
            data = f.read(dtype.itemsize * int(np.prod(shape)))
        return np.frombuffer(data, dtype=dtype).reshape(shape)

    def _stream(self, name: str) -> Iterator[np.ndarray]:
        """Blocks of ``chunk_size`` rows of one member, read through the zip stream."""
        try:
            with self._zip.open(self._members[name]) as f:
                dtype, shape, _, _ = _read_npy_header(f, self.path)
                row = dtype.itemsize * (int(np.prod(shape[1:])) if len(shape) > 1 else 1)
                left = shape[0]
                while left:
                    k = min(left, self.chunk_size)
                    data = f.read(k * row)
                    if len(data) < k * row:
                        raise EventFormatError(f"member {name!r} is truncated", path=self.path)
                    yield np.frombuffer(data, dtype=dtype).reshape((k,) + tuple(shape[1:]))
                    left -= k
        except EventFormatError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError,
                RuntimeError, zlib.error) as exc:
            raise EventFormatError(f"corrupt .npz member {name!r} ({type(exc).__name__}: {exc})",
                                   path=self.path) from None

    def _blocks(self):
        if self._split is not None:
            streams = [self._stream(self._split[r]) for r in "txyp"]
            yield from zip(*streams, strict=True)
        else:
            lay = self._layout
            for block in self._stream(self._key):
                yield tuple(lay.get(block, r) for r in "txyp")

    def close(self) -> None:
        self._zip.close()


# ---------------------------------------------------------------------- writers
def _npy_header(dtype: np.dtype, n: int, total: int = 256) -> bytes:
    """A version-1.0 header of exactly ``total`` bytes, so the count can be rewritten in place."""
    text = repr({"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                 "shape": (n,)})
    body = text.encode("latin1")
    pad = total - 10 - len(body) - 1
    if pad < 0:
        raise ValueError("npy header does not fit")
    return _MAGIC + b"\x01\x00" + (total - 10).to_bytes(2, "little") + body + b" " * pad + b"\n"


def write_npy(path: str | os.PathLike[str], chunks: Iterable[np.ndarray], *,
              geometry: SensorGeometry | None = None) -> None:
    """Write events as one structured ``.npy`` array of :data:`EVENT_DTYPE`, streaming.

    The header is written with a placeholder count and rewritten at the end (its length is
    fixed), so any number of chunks is written with bounded memory. ``.npy`` cannot hold the
    geometry; readers infer it (see ``docs/formats.md``) unless told.
    """
    target = os.fspath(path)
    f = open_part(target)  # (before the try: a .part it could not open is not ours to remove)
    try:
        n = 0
        with f:
            f.write(_npy_header(EVENT_DTYPE, 0))
            for chunk in chunks:
                f.write(np.ascontiguousarray(chunk, dtype=EVENT_DTYPE).tobytes())
                n += chunk.shape[0]
            f.seek(0)
            f.write(_npy_header(EVENT_DTYPE, n))
        commit_part(f)
    finally:
        remove_part(f)


def write_npz(path: str | os.PathLike[str], chunks: Iterable[np.ndarray], *,
              geometry: SensorGeometry | None = None, compress: bool = True) -> None:
    """Write events as a ``.npz`` of four 1-D arrays ``t, x, y, p`` (+ ``width``, ``height``).

    Streaming: each column goes to a temporary ``.npy`` next to the target, then into the
    archive (deflate-compressed unless ``compress=False``).
    """
    target = os.fspath(path)
    try:
        tmpdir = tempfile.mkdtemp(prefix=".evslip-npz-",
                                  dir=os.path.dirname(os.path.abspath(target)))
    except OSError as exc:
        raise cannot_create(target, exc) from None
    try:
        # first: a target that cannot be written fails at once
        archive = open_part(target)
    except ConfigError:
        shutil.rmtree(tmpdir, ignore_errors=True)
        raise
    try:
        files = {r: open(os.path.join(tmpdir, r + ".npy"), "wb") for r in "txyp"}
        n = 0
        try:
            for r, f in files.items():
                f.write(_npy_header(EVENT_DTYPE[r], 0))
            for chunk in chunks:
                for r, f in files.items():
                    f.write(np.ascontiguousarray(chunk[r]).tobytes())
                n += chunk.shape[0]
            for r, f in files.items():
                f.seek(0)
                f.write(_npy_header(EVENT_DTYPE[r], n))
        finally:
            for f in files.values():
                f.close()
        mode = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
        with archive, zipfile.ZipFile(archive, "w", compression=mode, allowZip64=True) as zf:
            for r in "txyp":
                zf.write(os.path.join(tmpdir, r + ".npy"), arcname=r + ".npy")
            if geometry is not None:
                for name, value in (("width", geometry.width), ("height", geometry.height)):
                    arr = np.array(value, dtype=np.int64)
                    zf.writestr(name + ".npy", _small_npy(arr))
        commit_part(archive)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
        remove_part(archive)


def _small_npy(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=False)
    return buf.getvalue()
