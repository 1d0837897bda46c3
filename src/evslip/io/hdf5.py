"""HDF5 event files: the evslip layout (read, write, time-sliced) and the common layouts of others.

evslip HDF5 layout (version 1)::

    /                      attrs: format="evslip-events", version=1, width, height
    /events/t              int64   microseconds, sorted   (chunked, gzip + shuffle)
    /events/x, /events/y   uint16
    /events/p              int8    1 ON, 0 OFF
    /events/time_index     int64   time_index[k] = index of the first event with
                                   t >= t_origin_us + k * step_us, for k = 0..K,
                                   K = (t_last - t_origin_us) // step_us
                           attrs: t_origin_us (first t floored to the writer's
                           index_step_us, 1 ms by default), step_us

The time index makes :func:`read_time_slice` read only the chunks it needs (two index
entries plus at most one index step of ``t`` to search). The writer keeps it at most
``MAX_INDEX_ENTRIES = 2**18`` entries long: a recording whose span would need more (two events
3 days apart: 2.6e8 entries of 1 ms, 2 GB) gets the finest coarser step that fits, a
power-of-two multiple of ``index_step_us``. The index (and the memory to write it) is then at
most 2 MiB, never following the time the events span, and the same for any chunking.

Others' layouts read, detected from the datasets present (``metadata["layout"]`` names it):

``dsec``
    ``/events/{x,y,t,p}`` with ``t`` in microseconds after the root dataset ``/t_offset``
    (added), and ``/ms_to_idx`` (``ms_to_idx[k]``: the first event with ``t >= k`` ms after
    ``t_offset``), which time slices use as the evslip layout uses its index. Also written:
    ``write_hdf5(..., layout="dsec")``.
``metavision``
    Prophesee's compound ``/CD/events`` (``x, y, p, t``), the sensor size from the root
    attribute ``geometry`` (``"1280x720"``). Metavision compresses it with its ECF codec
    (HDF5 filter 0x8ECF), which needs Prophesee's plugin (see below).
``v2e``
    ``/events`` as one (N, 4) array of ``t_us, x, y, p``.
``mvsec``
    ``/davis/left/events`` as one (N, 4) float64 array of ``x, y, t_s, p`` (seconds; ``p``
    -1 / 1); the left camera.
``other``
    four 1-D datasets ``t, x, y, p`` (aliases ``ts``/``timestamp``, ``pol``/``polarity``) in
    ``/events``, at the root or in ``/CD/events``; or one compound dataset ``/events`` with
    those fields.

Without ``width``/``height`` (or ``sensor_width``/``sensor_height``, or Metavision's
``geometry``) attributes, the sensor is inferred from the events (``docs/formats.md``).

Compression filters h5py does not build in (Blosc, LZ4, Zstd, Bitshuffle... as DSEC uses):
``hdf5plugin`` is imported when a dataset needs one and it is installed (the ``hdf5`` extra);
otherwise the error names the filter and the fix (``pip install 'evslip[hdf5]'``), instead of
HDF5's "can't open directory /usr/local/hdf5/lib/plugin".
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator
from typing import Any

import h5py
import numpy as np

from evslip.core import (
    EVENT_DTYPE,
    ColumnError,
    EventArray,
    SensorGeometry,
    column_dtype_problem,
    geometry_from_values,
)
from evslip.core.columns import INT64_MAX, INT64_MIN
from evslip.errors import ConfigError, EventFormatError
from evslip.io.atomic import Output, close_h5, drop_h5, is_full
from evslip.io.common import (
    COLUMN_ALIASES,
    OrderGuard,
    array_reader_options,
    column_error,
    convert_columns,
    scan_geometry,
)
from evslip.io.stream import DEFAULT_CHUNK_SIZE, EventStream

FORMAT_TAG = "evslip-events"
LAYOUT_VERSION = 1
#: Events per HDF5 chunk of each dataset (64 Ki: 512 KiB of t).
DEFAULT_CHUNK_EVENTS = 1 << 16
#: Step of the time index (1 ms, as DSEC's ms_to_idx).
DEFAULT_INDEX_STEP_US = 1000
#: Most entries of the time index (2 MiB; 1 ms steps for 4.4 min): a longer span doubles the
#: step until it fits (16 ms for an hour), so the index is the same however the events are
#: chunked, and its size and the memory to write it never follow the span.
MAX_INDEX_ENTRIES = 1 << 18
_INDEX_BLOCK = 1 << 16  # index entries computed and written at once
#: Values of the writers' ``layout`` option.
WRITE_LAYOUTS = ("evslip", "dsec")
#: DSEC: events per ``ms_to_idx`` entry step, and the dtypes of its datasets (t is uint32
#: microseconds after ``t_offset``: a DSEC file spans at most 2**32 us, 71.6 min).
DSEC_STEP_US = 1000
DSEC_DTYPES = {"t": np.uint32, "x": np.uint16, "y": np.uint16, "p": np.uint8}
#: (N, 4) event tables of others: where, column order, time unit (None: integer us).
_TABLES = (("events", "txyp", None, "v2e"), ("davis/left/events", "xytp", "s", "mvsec"))
#: HDF5 filters h5py does not build in, by id: what ``hdf5plugin`` provides, and Prophesee's ECF.
PLUGIN_FILTERS = {32001: "Blosc", 32026: "Blosc2", 32004: "LZ4", 32008: "Bitshuffle",
                  32015: "Zstd", 307: "BZip2", 32013: "ZFP", 32017: "SZ", 32024: "SZ3",
                  32018: "FCIDECOMP", 32028: "SPERR", 32033: "HTJ2K"}
ECF_FILTER = 0x8ECF
_H5_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError, IndexError)


def _h5_problem(exc: BaseException) -> str:
    text = str(exc)
    if "filter" in text.lower() or "plugin" in text.lower():
        return (f"{text} (this file needs an HDF5 compression plugin h5py does not have: "
                f"{_FILTER_FIX})")
    return f"{type(exc).__name__}: {text}"


_FILTER_FIX = "pip install 'evslip[hdf5]' (hdf5plugin) for Blosc, LZ4, Zstd, Bitshuffle..."
_ECF_FIX = ("Prophesee's ECF codec is not in hdf5plugin: install its HDF5 plugin "
            "(github.com/prophesee-ai/hdf5_ecf, also in Metavision SDK / OpenEB) and set "
            "HDF5_PLUGIN_PATH to its folder, or convert the file to RAW with Metavision")


def _load_hdf5plugin() -> bool:
    """Import ``hdf5plugin`` (it registers its filters with HDF5); ``False`` if absent."""
    try:
        import hdf5plugin  # noqa: F401
    except ImportError:
        return False
    return True


def missing_filter(ds: h5py.Dataset) -> str | None:
    """Why ``ds`` cannot be decoded here (a filter HDF5 does not have, with the fix), or
    ``None``. Loads ``hdf5plugin`` first when a filter is missing and it is installed."""
    plist = ds.id.get_create_plist()
    for k in range(plist.get_nfilters()):
        code, _, _, name = plist.get_filter(k)
        if h5py.h5z.filter_avail(code) or (_load_hdf5plugin() and h5py.h5z.filter_avail(code)):
            continue
        label = name.decode("ascii", "replace") if isinstance(name, bytes) else str(name)
        label = PLUGIN_FILTERS.get(code, "ECF" if code == ECF_FILTER else "") or label
        if code == ECF_FILTER:
            fix = _ECF_FIX
        elif code in PLUGIN_FILTERS:
            fix = ("pip install 'evslip[hdf5]' (hdf5plugin)" if not _load_hdf5plugin()
                   else "this hdf5plugin lacks it: upgrade it (pip install -U hdf5plugin)")
        else:
            fix = ("an HDF5 plugin for it, in a folder named by HDF5_PLUGIN_PATH "
                   "(hdf5plugin has Blosc, LZ4, Zstd...: pip install 'evslip[hdf5]')")
        return (f"dataset {ds.name} is compressed with HDF5 filter {code} ({label or 'unnamed'}), "
                f"which is not available here; to read it: {fix}")
    return None


class Hdf5Reader(EventStream):
    """Streaming reader of HDF5 events (evslip layout or the common others).

    Parameters
    ----------
    path:
        The ``.h5`` / ``.hdf5`` file.
    chunk_size:
        Events per chunk.
    geometry, width, height:
        Sensor size; default from the file's ``width``/``height`` attributes, else the
        smallest standard sensor holding the events (a first pass over the file).
    time_unit:
        Unit of the time field for others' layouts with floating-point time (integer times
        are microseconds; MVSEC's are seconds unless this says otherwise).
    t_start_us, t_end_us:
        Read only events with ``t_start_us <= t < t_end_us`` (uses the time index when the
        file has one, else a binary search on ``t``).
    on_unsorted:
        ``"error"`` (default) or ``"drop"`` (see :class:`evslip.io.common.OrderGuard`).
    """

    format_name = "hdf5"

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 geometry: SensorGeometry | None = None, width: int | None = None,
                 height: int | None = None, time_unit: str | None = None,
                 t_start_us: int | None = None, t_end_us: int | None = None,
                 on_unsorted: str = "error") -> None:
        super().__init__(path, chunk_size=chunk_size)
        self.time_unit, self.on_unsorted, self._geometry = array_reader_options(
            time_unit, on_unsorted, geometry, width, height)
        self._scanned: SensorGeometry | None = None
        self.dropped = 0
        try:
            self._file = h5py.File(self.path, "r")
        except _H5_ERRORS as exc:
            raise EventFormatError(f"cannot open as HDF5 ({_h5_problem(exc)})", path=self.path,
                                   offset=0) from None
        try:
            self._find_layout()
        except EventFormatError:
            self._file.close()
            raise
        except _H5_ERRORS as exc:
            self._file.close()
            raise EventFormatError(f"corrupt HDF5 ({_h5_problem(exc)})", path=self.path) from None
        self._i0, self._i1 = 0, self._n
        if t_start_us is not None or t_end_us is not None:
            try:
                self._i0 = 0 if t_start_us is None else self._locate(int(t_start_us))
                self._i1 = self._n if t_end_us is None else max(self._i0, self._locate(int(t_end_us)))
            except _H5_ERRORS as exc:
                raise EventFormatError(f"corrupt HDF5 ({_h5_problem(exc)})", path=self.path) from None

    # ------------------------------------------------------------------ layout
    def _find_layout(self) -> None:
        f = self._file
        self.layout = "other"
        self._compound = None
        self._columns: dict[str, h5py.Dataset] | None = None
        self._table: h5py.Dataset | None = None
        self._table_unit: str | None = None
        self._t_offset = 0
        self._index = None
        attrs_sources = [f.attrs]
        if f.attrs.get("format") in (FORMAT_TAG, FORMAT_TAG.encode()):
            version = int(f.attrs.get("version", 0))
            if version != LAYOUT_VERSION:
                raise EventFormatError(f"evslip HDF5 layout version {version} is not supported "
                                       f"(this evslip reads version {LAYOUT_VERSION})", path=self.path)
            self.layout = "evslip"
        for where in ("events", "/", "CD/events"):
            group = f.get(where)
            if isinstance(group, h5py.Group):
                cols = self._split_columns(group)
                if cols is not None:
                    self._columns = cols
                    attrs_sources.append(group.attrs)
                    break
            elif isinstance(group, h5py.Dataset) and group.dtype.names is not None:
                self._compound = group
                self._compound_fields = self._compound_names(group)
                if where == "CD/events":
                    self.layout = "metavision"
                break
        if self._columns is None and self._compound is None and self.layout != "evslip":
            for where, order, unit, name in _TABLES:
                ds = f.get(where)
                if isinstance(ds, h5py.Dataset) and ds.dtype.names is None:
                    if len(ds.shape) != 2 or ds.shape[1] != 4:
                        raise EventFormatError(f"dataset {ds.name} has shape {ds.shape}; a "
                                               f"{name} event table is (N, 4) ({', '.join(order)})",
                                               path=self.path)
                    self._table, self._table_unit, self.layout = ds, unit, name
                    self._table_cols = {r: order.index(r) for r in "txyp"}
                    break
        if self._columns is None and self._compound is None and self._table is None:
            names: list[str] = []
            f.visit(names.append)
            raise EventFormatError("no event datasets found (looked for t, x, y, p in /events, "
                                   "/ and /CD/events, an (N, 4) /events or /davis/left/events); "
                                   f"the file holds: {', '.join(names[:20]) or 'nothing'}",
                                   path=self.path)
        if self._columns is not None:
            lengths = {r: ds.shape for r, ds in self._columns.items()}
            if len(set(lengths.values())) != 1 or len(next(iter(lengths.values()))) != 1:
                raise EventFormatError(f"the t, x, y, p datasets have shapes {lengths}; they must "
                                       "be 1-D and of one length", path=self.path)
            self._n = int(self._columns["t"].shape[0])
            self._labels = {r: f"dataset {ds.name}" for r, ds in self._columns.items()}
            dtypes = {r: ds.dtype for r, ds in self._columns.items()}
            datasets = list(self._columns.values())
        elif self._compound is not None:
            if len(self._compound.shape) != 1:
                raise EventFormatError(f"compound event dataset has shape {self._compound.shape}",
                                       path=self.path)
            self._n = int(self._compound.shape[0])
            self._labels = {r: f"dataset {self._compound.name}, field {n!r}"
                            for r, n in self._compound_fields.items()}
            dtypes = {r: self._compound.dtype.fields[n][0] for r, n in self._compound_fields.items()}
            datasets = [self._compound]
        else:
            self._n = int(self._table.shape[0])
            self._labels = {r: f"dataset {self._table.name}, column {i} ({r})"
                            for r, i in self._table_cols.items()}
            dtypes = dict.fromkeys("txyp", self._table.dtype)
            datasets = [self._table]
        for ds in datasets:
            self._check_virtual(ds)
            problem = missing_filter(ds)
            if problem is not None:
                raise EventFormatError(problem, path=self.path)
        # every dtype is checked before anything is read: a string, compound, reference or
        # bool t (and so on) is refused here, naming the dataset, never cast
        for role, dt in dtypes.items():
            problem = column_dtype_problem(dt, role)
            if problem is not None:
                raise EventFormatError(f"{self._labels[role]} {problem}", path=self.path)
        # the evslip layout in its own dtypes is read by plain assignment
        self._native = self.layout == "evslip" and all(
            dtypes[r] == EVENT_DTYPE[r] for r in "txyp")
        if self.layout != "evslip" and self._columns is not None and (
                isinstance(f.get("t_offset"), h5py.Dataset)
                or isinstance(f.get("ms_to_idx"), h5py.Dataset)):
            self.layout = "dsec"
            if isinstance(f.get("t_offset"), h5py.Dataset):
                self._t_offset = self._integer_value(f["t_offset"][()], "dataset /t_offset")
        if self.layout == "evslip":
            idx = f.get("events/time_index")
            if isinstance(idx, h5py.Dataset) and idx.shape and idx.shape[0] > 0:
                self._use_index(idx)
                for key in ("t_origin_us", "step_us"):
                    if key not in idx.attrs:
                        raise EventFormatError(f"dataset {idx.name} has no attribute {key!r}",
                                               path=self.path)
                self._t_origin = self._integer_value(idx.attrs["t_origin_us"],
                                                     f"attribute {idx.name}.t_origin_us")
                self._step = self._integer_value(idx.attrs["step_us"],
                                                 f"attribute {idx.name}.step_us")
                if self._step <= 0:
                    raise EventFormatError(f"time index step {self._step} us", path=self.path)
        elif self.layout == "dsec":
            idx = f.get("ms_to_idx")
            if isinstance(idx, h5py.Dataset) and idx.shape and idx.shape[0] > 0:
                self._use_index(idx)
                self._t_origin, self._step = self._t_offset, DSEC_STEP_US
        if self._geometry is None:
            self._geometry = self._geometry_attrs(attrs_sources)

    def _use_index(self, idx: h5py.Dataset) -> None:
        if len(idx.shape) != 1 or idx.dtype.kind not in "iu":
            raise EventFormatError(f"dataset {idx.name} has shape {idx.shape} and dtype "
                                   f"{idx.dtype}; a time index is 1-D integers", path=self.path)
        self._check_virtual(idx)
        self._index = idx

    def _geometry_attrs(self, sources: list) -> SensorGeometry | None:
        """The sensor size written in the file: ``width``/``height`` (or ``sensor_width``/
        ``sensor_height``) attributes, or Metavision's ``geometry`` attribute ``"WxH"``."""
        for attrs in sources:
            for wk, hk in (("width", "height"), ("sensor_width", "sensor_height")):
                if wk in attrs and hk in attrs:
                    try:
                        return geometry_from_values(attrs[wk], attrs[hk])
                    except ValueError as exc:
                        raise EventFormatError(f"bad sensor size attributes {wk}={attrs[wk]!r}, "
                                               f"{hk}={attrs[hk]!r}: {exc}",
                                               path=self.path) from None
            if "geometry" in attrs:
                raw = attrs["geometry"]
                text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
                m = re.fullmatch(r"\s*(\d+)\s*x\s*(\d+)\s*", text)
                try:
                    if m is None:
                        raise ValueError("not 'WIDTHxHEIGHT'")
                    return geometry_from_values(int(m.group(1)), int(m.group(2)))
                except ValueError as exc:
                    raise EventFormatError(f"bad sensor size attribute geometry={raw!r}: {exc}",
                                           path=self.path) from None
        return None

    def _integer_value(self, value: Any, what: str) -> int:
        """One integer (an integral float too) read from the file, else an EventFormatError."""
        arr = np.asarray(value)
        ok = arr.size == 1 and arr.dtype.kind in "iuf"
        if ok:
            v = arr.reshape(-1)[0]
            ok = arr.dtype.kind != "f" or bool(np.isfinite(v) and v == np.floor(v))
            ok = ok and INT64_MIN <= v <= INT64_MAX
        if not ok:
            shown = arr.reshape(-1)[0].item() if arr.size == 1 else value
            raise EventFormatError(f"{what} is {shown!r}, not one integer", path=self.path)
        return int(v)

    def _check_virtual(self, ds: h5py.Dataset) -> None:
        """Refuse a virtual dataset whose sources are missing or too short: HDF5 reads their
        part as fill values (zeros), which would be events at t = 0, (0, 0)."""
        if not ds.is_virtual:
            return
        here = os.path.dirname(os.path.abspath(self.path))
        prefix = os.environ.get("HDF5_VDS_PREFIX")
        for vmap in ds.virtual_sources():
            name, dset = vmap.file_name, vmap.dset_name
            what = (f"dataset {ds.name} is virtual and its source {name}:{dset} is "
                    f"{{}} (HDF5 would read fill values in its place)")
            if name == ".":
                candidates = [None]
            elif os.path.isabs(name):
                candidates = [name]
            else:
                candidates = [os.path.join(d, name) for d in (prefix, here) if d] + [name]
            found = None
            for cand in candidates:
                if cand is None:
                    found = self._file.get(dset)
                    found = found.shape if isinstance(found, h5py.Dataset) else None
                    break
                if os.path.isfile(cand):
                    try:
                        with h5py.File(cand, "r") as src:
                            obj = src.get(dset)
                            found = obj.shape if isinstance(obj, h5py.Dataset) else None
                    except _H5_ERRORS:
                        found = None
                    break
            if found is None:
                raise EventFormatError(what.format("missing"), path=self.path)
            try:
                _, end = vmap.src_space.get_select_bounds()
            except _H5_ERRORS:
                continue  # no bounded selection to check (unlimited)
            if end is not None and (len(end) != len(found)
                                    or any(e >= n for e, n in zip(end, found, strict=False))):
                raise EventFormatError(what.format(f"shorter ({found}) than its selection"),
                                       path=self.path)

    @staticmethod
    def _split_columns(group: h5py.Group) -> dict[str, h5py.Dataset] | None:
        lower = {k.lower(): k for k in group.keys() if isinstance(group.get(k), h5py.Dataset)}
        cols = {}
        for role, aliases in COLUMN_ALIASES.items():
            name = next((lower[a] for a in aliases if a in lower), None)
            if name is None:
                return None
            cols[role] = group[name]
        return cols

    def _compound_names(self, ds: h5py.Dataset) -> dict[str, str]:
        lower = {n.lower(): n for n in ds.dtype.names}
        out = {}
        for role, aliases in COLUMN_ALIASES.items():
            name = next((lower[a] for a in aliases if a in lower), None)
            if name is None:
                raise EventFormatError(f"compound dataset {ds.name} has fields {ds.dtype.names}, "
                                       f"none is {role!r}", path=self.path)
            out[role] = name
        return out

    # ------------------------------------------------------------------ access
    def _read(self, i: int, j: int, out: np.ndarray | None = None) -> np.ndarray:
        """Events ``i..j`` of the file, converted; written into ``out`` when given."""
        try:
            if self._columns is not None:
                c = self._columns
                t, x, y, p = (c[r][i:j] for r in "txyp")
            elif self._table is not None:
                block = self._table[i:j]
                t, x, y, p = (block[:, self._table_cols[r]] for r in "txyp")
            else:
                block = self._compound[i:j]
                t, x, y, p = (block[self._compound_fields[r]] for r in "txyp")
        except _H5_ERRORS as exc:
            raise EventFormatError(f"cannot read events {i}..{j} ({_h5_problem(exc)})",
                                   path=self.path) from None
        if t.shape[0] != j - i:
            raise EventFormatError(f"events {i}..{j}: dataset shorter than announced",
                                   path=self.path)
        if self._native:  # the evslip layout in its own dtypes: only p can be wrong
            if out is None:
                out = np.empty(j - i, dtype=EVENT_DTYPE)
            out["t"], out["x"], out["y"], out["p"] = t, x, y, p
            bad = (out["p"] != 0) & (out["p"] != 1)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise column_error(ColumnError(f"polarity {int(out['p'][k])} is not 1 (ON) or 0 "
                                               "(OFF)", k), "p", self.path, i, self._labels)
            return out
        # the evslip layout in other dtypes is microseconds; others' layouts may say a unit
        evslip = self.layout == "evslip"
        unit = None if evslip else (self.time_unit or self._table_unit)
        events = convert_columns(t, x, y, p, unit, self.path, i, self._labels,
                                 unit_hint=not evslip)
        if self._t_offset:
            tt = events["t"]
            bad = (tt > INT64_MAX - self._t_offset if self._t_offset > 0
                   else tt < INT64_MIN - self._t_offset)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise EventFormatError(f"event {i + k}: t={int(tt[k])} plus /t_offset="
                                       f"{self._t_offset} does not fit int64 microseconds",
                                       path=self.path)
            tt += self._t_offset
        if out is None:
            return events
        out[...] = events
        return out

    def _t_at(self, i: int) -> int:
        return self._read(i, i + 1)["t"][0]

    def _locate(self, t: int) -> int:
        """Index of the first event with time >= ``t`` (the file must be sorted)."""
        if self._n == 0:
            return 0
        lo, hi = 0, self._n
        if self._index is not None:
            k = (t - self._t_origin) // self._step
            last_k = self._index.shape[0] - 1
            if k < 0:
                return 0
            # (past the last entry: from it to the end; an index shorter than the events, as
            # a DSEC ms_to_idx may be, then still gives the right answer)
            lo = int(self._index[min(k, last_k)])
            hi = int(self._index[k + 1]) if k + 1 <= last_k else self._n
            if not 0 <= lo <= hi <= self._n:
                raise EventFormatError(f"time index entry {k} is inconsistent", path=self.path)
            ts = self._read(lo, hi)["t"]
            r = lo + int(np.searchsorted(ts, t, side="left"))
            # inside [lo, hi) the search is right; at its ends, a wrong index would go unseen
            if (r == lo and lo > 0 and self._t_at(lo - 1) >= t) or (
                    r == hi and hi < self._n and self._t_at(hi) < t):
                raise EventFormatError(f"time index entry {k} does not match the events",
                                       path=self.path)
            return r
        while hi - lo > 4096:  # binary search on the dataset, then one block
            mid = (lo + hi) // 2
            if self._t_at(mid) < t:
                lo = mid + 1
            else:
                hi = mid
        return lo + int(np.searchsorted(self._read(lo, hi)["t"], t, side="left"))

    @property
    def geometry(self) -> SensorGeometry:
        if self._geometry is not None:
            return self._geometry
        if self._scanned is None:
            self._scanned = scan_geometry(
                self._read(i, min(self._n, i + self.chunk_size))
                for i in range(0, self._n, self.chunk_size))
        return self._scanned

    @property
    def metadata(self) -> dict[str, Any]:
        meta = super().metadata
        meta["layout"] = self.layout
        meta["events_in_file"] = self._n
        return meta

    def __len__(self) -> int:
        """Number of events this reader yields (the time slice, if one was asked for)."""
        return self._i1 - self._i0

    def _chunks(self) -> Iterator[np.ndarray]:
        if self._n == 0:
            raise EventFormatError("no events", path=self.path)
        guard = OrderGuard(self.path, self.geometry, self.on_unsorted)
        guard.index = self._i0
        for i in range(self._i0, self._i1, self.chunk_size):
            chunk = guard(self._read(i, min(self._i1, i + self.chunk_size)))
            self.dropped = guard.dropped
            if chunk.shape[0]:
                yield chunk

    def read_all(self) -> EventArray:
        """Read the events straight into one preallocated array (no concatenation)."""
        if self.on_unsorted != "error":
            return super().read_all()
        if self._n == 0:
            raise EventFormatError("no events", path=self.path)
        out = np.empty(self._i1 - self._i0, dtype=EVENT_DTYPE)
        guard = OrderGuard(self.path, self.geometry, self.on_unsorted)
        guard.index = self._i0
        for i in range(self._i0, self._i1, self.chunk_size):
            j = min(self._i1, i + self.chunk_size)
            guard(self._read(i, j, out[i - self._i0:j - self._i0]))
        return EventArray(out, self.geometry, self.metadata, validate=False)

    def close(self) -> None:
        if self._file:
            self._file.close()


def read_time_slice(path: str | os.PathLike[str], t_start_us: int | None, t_end_us: int | None,
                    **options: Any) -> EventArray:
    """Events with ``t_start_us <= t < t_end_us`` of an HDF5 file, reading only what is needed.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from evslip.core import make_events, DAVIS240C
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "ev.h5"
    >>> write_hdf5(f, [make_events([0, 1500, 2500, 4000], [1, 2, 3, 4], [0] * 4, [1] * 4)],
    ...            geometry=DAVIS240C)
    >>> read_time_slice(f, 1000, 3000).events["t"].tolist()
    [1500, 2500]
    """
    with Hdf5Reader(path, t_start_us=t_start_us, t_end_us=t_end_us, **options) as reader:
        if len(reader) == 0:
            return EventArray.empty(reader.geometry, reader.metadata)
        return reader.read_all()


class Hdf5Writer:
    """Append event chunks to a new evslip-layout HDF5 file, building the time index as it goes.

    The file is written aside (:class:`evslip.io.atomic.Output`) and renamed to ``path`` on
    :meth:`close`; an exception inside a ``with`` block removes it (a full disk is a
    :class:`ConfigError` naming ``path``). A file that cannot be created (missing folder, no
    permission) is a :class:`ConfigError` naming ``path``.

    Parameters
    ----------
    path:
        Target file.
    geometry:
        Sensor size (stored as the root attributes ``width``, ``height``).
    compression:
        ``"gzip"`` (default, readable everywhere), ``"lzf"`` (faster, h5py only) or ``None``.
    compression_level:
        gzip level 0..9 (default 1: most of the gain for little time).
    chunk_events:
        Events per HDF5 chunk.
    index_step_us:
        Step of the time index (made coarser, by powers of two, when the recording's span
        would need more than :data:`MAX_INDEX_ENTRIES` entries).
    layout:
        ``"evslip"`` (default, above) or ``"dsec"``: DSEC's ``/events/{p,t,x,y}`` (``t``
        uint32 microseconds after the root dataset ``/t_offset``, the first time floored to
        the millisecond; so at most 71.6 min of events), ``/ms_to_idx`` (one entry per
        millisecond, never coarsened), and ``width``/``height`` root attributes (DSEC's own
        files have none; its tools ignore them). Read back by DSEC's scripts (h5py) and evslip.
    """

    def __init__(self, path: str | os.PathLike[str], geometry: SensorGeometry, *,
                 compression: str | None = "gzip", compression_level: int = 1,
                 chunk_events: int = DEFAULT_CHUNK_EVENTS,
                 index_step_us: int = DEFAULT_INDEX_STEP_US, layout: str = "evslip") -> None:
        if compression not in ("gzip", "lzf", None):
            raise ConfigError(f"compression={compression!r} must be 'gzip', 'lzf' or None")
        if int(index_step_us) <= 0 or int(chunk_events) <= 0:
            raise ConfigError("index_step_us and chunk_events must be positive")
        if layout not in WRITE_LAYOUTS:
            raise ConfigError(f"layout={layout!r} is not one of {', '.join(WRITE_LAYOUTS)}")
        if layout == "dsec" and int(index_step_us) != DSEC_STEP_US:
            raise ConfigError(f"layout='dsec' indexes by the millisecond (ms_to_idx): "
                              f"index_step_us={index_step_us} does not apply")
        self.path = os.fspath(path)
        self.geometry = geometry
        self.layout = layout
        self.step = int(index_step_us)
        # checks the target; h5py writes a new file in a private folder (evslip.io.atomic)
        self._out = Output(self.path, kind="file")
        try:
            self._f = h5py.File(self._out.path, "w")
        except OSError as exc:
            self._out.discard()
            # h5py's text names the temporary file; name the path the caller asked for.
            reason = os.strerror(exc.errno) if exc.errno else _h5_problem(exc)
            raise ConfigError(f"cannot create {self.path}: {reason}") from None
        f = self._f
        if layout == "evslip":
            f.attrs["format"] = FORMAT_TAG
            f.attrs["version"] = LAYOUT_VERSION
        f.attrs["width"] = geometry.width
        f.attrs["height"] = geometry.height
        g = f.create_group("events")
        opts: dict[str, Any] = {"chunks": (int(chunk_events),), "maxshape": (None,)}
        if compression is not None:
            opts.update(compression=compression, shuffle=True)
            if compression == "gzip":
                opts["compression_opts"] = int(compression_level)
        dtypes = DSEC_DTYPES if layout == "dsec" else {r: EVENT_DTYPE[r] for r in "txyp"}
        self._ds = {r: g.create_dataset(r, shape=(0,), dtype=dtypes[r], **opts) for r in "txyp"}
        if layout == "dsec":
            self._index = f.create_dataset("ms_to_idx", shape=(0,), dtype=np.uint64,
                                           chunks=(4096,), maxshape=(None,))
        else:
            self._index = g.create_dataset("time_index", shape=(0,), dtype=np.int64,
                                           chunks=(4096,), maxshape=(None,))
            self._index.attrs["step_us"] = self.step
        self.n = 0
        self._next_k = 0
        self._origin: int | None = None
        self._last_t: int | None = None

    def append(self, chunk: np.ndarray) -> None:
        """Append one chunk (``EVENT_DTYPE``, sorted, continuing the previous chunks)."""
        if chunk.dtype != EVENT_DTYPE:
            raise ConfigError(f"chunks must be of {EVENT_DTYPE}, got {chunk.dtype}")
        m = chunk.shape[0]
        if m == 0:
            return
        t = chunk["t"]
        if (self._last_t is not None and int(t[0]) < self._last_t) or (m > 1 and (np.diff(t) < 0).any()):
            raise ConfigError(f"cannot append unsorted events to {self.path} (after event {self.n})")
        if self._origin is None:
            t0 = int(t[0])
            origin = t0 - t0 % self.step  # floored
            self._origin = origin if origin >= INT64_MIN else t0
            if self.layout == "dsec":
                self._f.create_dataset("t_offset", data=np.int64(self._origin))
            else:
                self._index.attrs["t_origin_us"] = self._origin
        columns = {r: chunk[r] for r in "txyp"}
        if self.layout == "dsec":
            rel = t - np.int64(self._origin)  # >= 0: sorted, origin <= first t
            if int(rel[-1]) > np.iinfo(np.uint32).max:
                k = int(np.searchsorted(rel, np.iinfo(np.uint32).max, side="right"))
                raise ConfigError(f"cannot write {self.path} as DSEC: event {self.n + k} is "
                                  f"{int(rel[k])} us after t_offset={self._origin}; DSEC's t "
                                  "is uint32 microseconds (at most 71.6 min after the first "
                                  "event)")
            columns["t"] = rel
        for r, ds in self._ds.items():
            ds.resize((self.n + m,))
            ds[self.n:] = columns[r]
        self._extend_index(t)
        self.n += m
        self._last_t = int(t[-1])

    def _extend_index(self, t: np.ndarray) -> None:
        """Index entries up to the chunk's last event: at most ``MAX_INDEX_ENTRIES`` (the
        finest power-of-two multiple of the step that fits; the same for any chunking)."""
        span = int(t[-1]) - self._origin
        if span // self.step + 1 > MAX_INDEX_ENTRIES and self.layout == "evslip":
            r = 2
            while span // (self.step * r) + 1 > MAX_INDEX_ENTRIES:
                r *= 2
            self._coarsen(r)
        k_max = span // self.step
        for k0 in range(self._next_k, k_max + 1, _INDEX_BLOCK):
            ks = np.arange(k0, min(k0 + _INDEX_BLOCK, k_max + 1), dtype=np.int64)
            # (the grid lies within int64: origin <= grid <= t[-1]; int64 products wrap back)
            grid = np.int64(self._origin) + ks * np.int64(self.step)
            idx = self.n + np.searchsorted(t, grid, side="left")
            old = self._index.shape[0]
            self._index.resize((old + ks.shape[0],))
            self._index[old:] = idx
        self._next_k = max(self._next_k, k_max + 1)

    def _coarsen(self, r: int) -> None:
        """Multiply the index step by ``r``: entry ``k`` of the coarse index is entry ``k * r``
        of the fine one (same origin), rewritten in place, block by block."""
        ds = self._index
        n_old = self._next_k
        n_new = (n_old - 1) // r + 1 if n_old else 0
        for a in range(0, n_new, _INDEX_BLOCK):
            b = min(n_new, a + _INDEX_BLOCK)
            ds[a:b] = ds[a * r:(b - 1) * r + 1:r]  # (reads lie at or after b: r >= 2)
        ds.resize((n_new,))
        self.step *= r
        ds.attrs["step_us"] = self.step
        self._next_k = n_new

    def close(self) -> None:
        """Finish the file and move it to its name."""
        if self._f is None:
            return
        f, self._f = self._f, None
        try:
            close_h5(f, self.path)  # a full disk: one ConfigError (and no HDF5 crash)
        except BaseException:
            self._out.discard()
            raise
        self._out.commit()

    def abort(self) -> None:
        """Drop the partial file."""
        f, self._f = self._f, None
        if f is not None:
            drop_h5(f)  # nothing more is written (a full disk would crash HDF5 on close)
        self._out.discard()

    def __enter__(self) -> Hdf5Writer:
        return self

    def __exit__(self, exc_type, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
            if is_full(exc[0]):
                raise self._out.error(exc[0]) from None


def write_hdf5(path: str | os.PathLike[str], chunks: Iterable[np.ndarray], *,
               geometry: SensorGeometry, compression: str | None = "gzip",
               compression_level: int = 1, chunk_events: int = DEFAULT_CHUNK_EVENTS,
               index_step_us: int = DEFAULT_INDEX_STEP_US, layout: str = "evslip") -> None:
    """Write event chunks to an HDF5 file, evslip's layout or ``layout="dsec"`` (see
    :class:`Hdf5Writer`)."""
    if geometry is None:
        raise ConfigError("write_hdf5 needs geometry=SensorGeometry(width, height)")
    with Hdf5Writer(path, geometry, compression=compression, compression_level=compression_level,
                    chunk_events=chunk_events, index_step_us=index_step_us,
                    layout=layout) as writer:
        for chunk in chunks:
            writer.append(chunk)
