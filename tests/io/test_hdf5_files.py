"""HDF5: the evslip layout (chunked, compressed, time index), others' layouts, bad input."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from evslip.core import DAVIS240C, SensorGeometry, make_events
from evslip.errors import EventFormatError
from evslip.io import open_events, read_events, write_events
from evslip.io.hdf5 import Hdf5Reader, Hdf5Writer, read_time_slice


def _events(n=20000, seed=4, gap_at=None):
    rng = np.random.default_rng(seed)
    dt = rng.integers(0, 20, n)
    if gap_at is not None:
        dt[gap_at] = 50_000  # 50 ms of silence: empty index steps
    return make_events(np.cumsum(dt) + 123_456, rng.integers(0, 240, n), rng.integers(0, 180, n),
                       rng.integers(0, 2, n))


def test_layout_written(tmp_path):
    ev = _events()
    f = tmp_path / "e.h5"
    write_events(f, ev, geometry=DAVIS240C, chunk_events=4096)
    with h5py.File(f) as h:
        assert h.attrs["format"] == "evslip-events" and h.attrs["version"] == 1
        assert (h.attrs["width"], h.attrs["height"]) == (240, 180)
        for name, dtype in (("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "i1")):
            ds = h["events"][name]
            assert ds.dtype == np.dtype(dtype) and ds.chunks == (4096,)
            assert ds.compression == "gzip" and ds.shuffle
        idx = h["events/time_index"][:]
        origin, step = h["events/time_index"].attrs["t_origin_us"], h["events/time_index"].attrs["step_us"]
    assert origin == 123_000 and step == 1000
    bounds = origin + np.arange(idx.shape[0]) * step
    np.testing.assert_array_equal(idx, np.searchsorted(ev["t"], bounds, side="left"))
    assert idx.shape[0] == (ev["t"][-1] - origin) // step + 1


def test_streaming_writer_index_independent_of_chunks(tmp_path):
    ev = _events(gap_at=7000)
    write_events(tmp_path / "whole.h5", ev, geometry=DAVIS240C)
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, ev.shape[0]), 30, replace=False))
    with Hdf5Writer(tmp_path / "parts.h5", DAVIS240C) as w:
        for part in np.split(ev, cuts):
            w.append(part)
    with h5py.File(tmp_path / "whole.h5") as a, h5py.File(tmp_path / "parts.h5") as b:
        np.testing.assert_array_equal(a["events/time_index"][:], b["events/time_index"][:])
    np.testing.assert_array_equal(read_events(tmp_path / "parts.h5").events, ev)


@pytest.mark.parametrize("t0,t1", [(None, None), (0, 10**9), (130_000, 150_000),
                                   (200_001, 200_002), (None, 130_500), (300_000, None),
                                   (10**9, None), (150_000, 140_000)])
def test_time_slice(tmp_path, t0, t1):
    ev = _events(gap_at=7000)
    f = tmp_path / "e.h5"
    write_events(f, ev, geometry=DAVIS240C)
    lo = 0 if t0 is None else np.searchsorted(ev["t"], t0)
    hi = len(ev) if t1 is None else max(lo, np.searchsorted(ev["t"], t1))
    got = read_time_slice(f, t0, t1)
    np.testing.assert_array_equal(got.events, ev[lo:hi])
    # a foreign layout (no index) gives the same through its binary search
    g = tmp_path / "plain.h5"
    with h5py.File(g, "w") as h:
        for r in "xytp":
            h[r] = ev[r]
    np.testing.assert_array_equal(read_time_slice(g, t0, t1).events, ev[lo:hi])


def test_foreign_layouts(tmp_path):
    ev = _events(3000)
    # DSEC-like: /events/{x,y,t,p} relative to /t_offset, and ms_to_idx
    f = tmp_path / "dsec.h5"
    with h5py.File(f, "w") as h:
        g = h.create_group("events")
        g["x"], g["y"], g["p"] = ev["x"], ev["y"], ev["p"].astype(np.uint8)
        g["t"] = (ev["t"] - 100_000).astype(np.uint32)
        h["t_offset"] = np.int64(100_000)
        h["ms_to_idx"] = np.zeros(3, dtype=np.uint64)
    ea = read_events(f)
    np.testing.assert_array_equal(ea.events, ev)
    assert ea.geometry == DAVIS240C and ea.metadata["layout"] == "dsec"
    # a compound /CD/events as Prophesee writes it (uncompressed here)
    c = tmp_path / "cd.h5"
    comp = np.zeros(ev.shape[0], dtype=[("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
    for r in "xytp":
        comp[r] = ev[r]
    with h5py.File(c, "w") as h:
        h.create_group("CD")["events"] = comp
        h.attrs["width"], h.attrs["height"] = 1280, 720
    ea = read_events(c, chunk_size=500)
    np.testing.assert_array_equal(ea.events, ev)
    assert ea.geometry == SensorGeometry(1280, 720)


def test_bad_hdf5(tmp_path):
    f = tmp_path / "e.h5"
    with h5py.File(f, "w") as h:
        h["something"] = np.arange(3)
    with pytest.raises(EventFormatError, match="no event datasets.*something"):
        read_events(f)
    with h5py.File(f, "w") as h:
        h["t"], h["x"], h["y"], h["p"] = [3, 2, 1], [0, 0, 0], [0, 0, 0], [1, 1, 1]
    with pytest.raises(EventFormatError, match="not sorted: event 1"):
        read_events(f)
    assert read_events(f, on_unsorted="drop").events["t"].tolist() == [3]
    with h5py.File(f, "w") as h:
        h["t"], h["x"], h["y"], h["p"] = [1, 2], [0, 0], [0, 0], [1, 1]
        h["extra"] = [0]
    assert len(Hdf5Reader(f)) == 2
    write_events(f, _events(3000), geometry=DAVIS240C)
    data = f.read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(EventFormatError):
        read_events(tmp_path / "cut.h5")
    with pytest.raises(EventFormatError, match="outside the 10x10"):
        read_events(f, width=10, height=10)
    with h5py.File(f, "w"):
        pass
    with pytest.raises(EventFormatError, match="no event datasets"):
        open_events(f)


# ---------------------------------------------------------------- dtypes and values (issue 15)
def _h5(path, layout="evslip", width=240, height=180, **columns):
    """Three events in the evslip layout, a foreign one (/t, /x, ... at the root), or a compound
    /events dataset, with some columns replaced."""
    cols = {"t": np.array([1, 2, 3], np.int64), "x": np.array([1, 2, 3], np.uint16),
            "y": np.array([1, 2, 3], np.uint16), "p": np.array([1, 0, 1], np.int8)}
    cols.update(columns)
    with h5py.File(path, "w") as h:
        if layout == "compound":
            comp = np.zeros(3, dtype=[(r, np.asarray(c).dtype) for r, c in cols.items()])
            for r, c in cols.items():
                comp[r] = c
            h["events"] = comp
            return path
        if layout == "evslip":
            h.attrs["format"], h.attrs["version"] = "evslip-events", 1
            h.attrs["width"], h.attrs["height"] = width, height
        g = h.create_group("events") if layout == "evslip" else h
        for r, c in cols.items():
            g[r] = c
    return path


_WHERE = {"evslip": "dataset /events/{r}", "other": "dataset /{r}",
          "compound": "dataset /events, field '{r}'"}


@pytest.mark.parametrize("layout", ["evslip", "other", "compound"])
@pytest.mark.parametrize("role,values,match", [
    ("t", np.array([1.0, 2.5, 3.0]), r"event 1: t=2.5 is not an integral number"),
    ("t", np.array([1.0, np.nan, 3.0]), r"event 1: t=nan is not a finite"),
    ("t", np.array([1, 2, 2**63], np.uint64), r"event 2: t=9223372036854775808 does not fit"),
    ("x", np.array([1, 65636, 3], np.int64), r"event 1: x=65636 is not an integer in 0\.\.65535"),
    ("x", np.array([1, -1, 3], np.int32), r"event 1: x=-1 is not an integer"),
    ("y", np.array([1.0, np.nan, 3.0]), r"event 1: y=nan is not an integer"),
    ("y", np.array([1.0, 2.5, 3.0]), r"event 1: y=2.5 is not an integer"),
    ("p", np.array([1, 257, 1], np.int64), r"event 1: polarity 257 is not 1"),
    ("p", np.array([1, 0.5, 1]), r"event 1: polarity 0.5 is not 1"),
    ("p", np.array([1, 2, 1], np.int8), r"event 1: polarity 2 is not 1"),
])
def test_values_a_cast_would_change_are_refused(tmp_path, layout, role, values, match):
    """Was: t 2.5 -> 2, x 65636 -> 100, p 257 -> 1, p 0.5 -> 0, NaN -> 0 (evslip layout)."""
    f = _h5(tmp_path / "e.h5", layout, **{role: values})
    where = _WHERE[layout].format(r=role)
    with pytest.raises(EventFormatError, match=match) as info:
        read_events(f)
    assert str(info.value).startswith(f"{f}: {where}: event ")


@pytest.mark.parametrize("layout", ["evslip", "other"])
@pytest.mark.parametrize("role,values,kind", [
    ("t", np.array([b"1", b"2", b"3"]), "byte string"),
    ("t", np.zeros(3, dtype=[("a", "<i8"), ("b", "<i8")]), "compound"),
    ("t", np.array([True, True, True]), "boolean"),
    ("x", np.array([1 + 1j, 2, 3]), "complex"),
    ("y", np.zeros((3,), dtype="V2"), "compound, array or opaque"),
    ("p", np.array(["on", "off", "on"], dtype=h5py.string_dtype()), "object"),
])
def test_dtypes_that_are_not_numbers_are_refused_by_name(tmp_path, layout, role, values, kind):
    """Was: string t parsed as numbers, a compound t a TypeError traceback."""
    f = _h5(tmp_path / "e.h5", layout, **{role: values})
    where = _WHERE[layout].format(r=role)
    with pytest.raises(EventFormatError, match=kind) as info:
        open_events(f)
    assert str(info.value).startswith(f"{f}: {where} has dtype ")


def test_reference_dtype_is_refused_by_name(tmp_path):
    f = tmp_path / "r.h5"
    _h5(f)
    with h5py.File(f, "a") as h:
        del h["events/p"]
        d = h["events"].create_dataset("p", (3,), dtype=h5py.ref_dtype)
        for i in range(3):
            d[i] = h.ref
    with pytest.raises(EventFormatError, match=r"dataset /events/p has dtype object"):
        read_events(f)


def test_evslip_layout_in_other_dtypes_reads_exact_values(tmp_path):
    f = _h5(tmp_path / "e.h5", t=np.array([1.0, 2.0, 2**40]), x=np.array([0, 65535, 7], np.int64),
            p=np.array([True, False, True]), width=65536, height=180)
    ea = read_events(f)
    assert ea.events.tolist() == [(1, 0, 1, 1), (2, 65535, 2, 0), (2**40, 7, 3, 1)]


@pytest.mark.parametrize("attrs,match", [
    ({"width": 240.5, "height": 180}, "width=240.5 is not an integer"),
    ({"width": True, "height": 180}, "not one number"),
    ({"width": 240, "height": 0}, r"height=0 is not in 1\.\.65536"),
    ({"width": 70000, "height": 180}, r"width=70000 is not in"),
])
def test_size_attributes_are_checked(tmp_path, attrs, match):
    f = _h5(tmp_path / "e.h5", "other")
    with h5py.File(f, "a") as h:
        h.attrs.update(attrs)
    with pytest.raises(EventFormatError, match=match):
        open_events(f)


def test_dsec_t_offset_is_checked(tmp_path):
    f = _h5(tmp_path / "e.h5", "other")
    with h5py.File(f, "a") as h:
        h["t_offset"] = 1.5
    with pytest.raises(EventFormatError, match=r"dataset /t_offset is 1\.5, not one integer"):
        open_events(f)
    with h5py.File(f, "a") as h:
        del h["t_offset"]
        h["t_offset"] = np.int64(2**63 - 2)
    with pytest.raises(EventFormatError, match="event 1: t=2 plus /t_offset.*does not fit int64"):
        read_events(f)


def test_a_time_index_that_does_not_match_the_events_is_an_error(tmp_path):
    ev = _events(5000)
    f = tmp_path / "e.h5"
    write_events(f, ev, geometry=DAVIS240C)
    with h5py.File(f, "a") as h:
        idx = h["events/time_index"]
        idx[10:] = idx[10:] + 500  # shifted entries: the slices would silently lose events
    with pytest.raises(EventFormatError, match="time index entry .* does not match"):
        read_time_slice(f, int(ev["t"][3000]), None)
    with h5py.File(f, "a") as h:
        h["events/time_index"].attrs["step_us"] = 2.5
    with pytest.raises(EventFormatError, match="step_us is 2.5, not one integer"):
        open_events(f)


@pytest.mark.parametrize("layout", ["evslip", "other", "compound"])
def test_coordinate_65535_fits_the_inferred_sensor(tmp_path, layout):
    """x = 65535 is a valid coordinate: the inferred sensor is 65536 wide (was a ValueError)."""
    f = _h5(tmp_path / "e.h5", layout, x=np.array([1, 65535, 3], np.uint16))
    if layout == "evslip":
        with h5py.File(f, "a") as h:
            del h.attrs["width"], h.attrs["height"]
    ea = read_events(f)
    assert ea.geometry == SensorGeometry(65536, 4)  # beyond the standard sensors: the bounds
    assert int(ea.events["x"].max()) == 65535
    assert read_events(f, width=65536, height=4).geometry.width == 65536


def _virtual(path, source, n=3, source_n=3, dset="t"):
    """A foreign-layout file whose /t is a virtual dataset mapping ``source``:/``dset``."""
    ev = _events(n)
    layout = h5py.VirtualLayout(shape=(n,), dtype="<i8")
    layout[:] = h5py.VirtualSource(str(source), dset, shape=(source_n,))[:n]
    with h5py.File(path, "w") as h:
        h.create_virtual_dataset("t", layout, fillvalue=0)
        h["x"], h["y"], h["p"] = ev["x"], ev["y"], ev["p"]
    return ev


def test_virtual_dataset_sources_must_exist(tmp_path):
    """Was: a missing source read as fill values (t = 0 for every event)."""
    src = tmp_path / "src.h5"
    ev = _virtual(tmp_path / "v.h5", src.name, n=50, source_n=50)
    with pytest.raises(EventFormatError, match=r"dataset /t is virtual and its source src\.h5:t "
                                               "is missing.*fill values"):
        read_events(tmp_path / "v.h5")
    with h5py.File(src, "w") as h:
        h["other"] = ev["t"]
    with pytest.raises(EventFormatError, match="is missing"):
        read_events(tmp_path / "v.h5")
    with h5py.File(src, "w") as h:
        h["t"] = ev["t"][:20]
    with pytest.raises(EventFormatError, match=r"is shorter \(\(20,\)\) than its selection"):
        read_events(tmp_path / "v.h5")
    with h5py.File(src, "w") as h:
        h["t"] = ev["t"]
    np.testing.assert_array_equal(read_events(tmp_path / "v.h5").events, ev)
