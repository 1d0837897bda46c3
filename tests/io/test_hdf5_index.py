"""The evslip HDF5 time index follows the events, never the time they span (issue 15, item 8),
and DSEC's t_offset cannot overflow int64."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import evslip.io.hdf5 as H
from evslip.cli.main import main
from evslip.core import DAVIS240C, make_events
from evslip.errors import EventFormatError
from evslip.io import read_events, write_events
from evslip.io.hdf5 import Hdf5Writer, read_time_slice


def _check_index(path, t):
    with h5py.File(path) as h:
        ds = h["events/time_index"]
        idx, origin, step = ds[:], int(ds.attrs["t_origin_us"]), int(ds.attrs["step_us"])
    assert idx.shape[0] == (int(t[-1]) - origin) // step + 1 <= H.MAX_INDEX_ENTRIES
    grid = origin + np.arange(idx.shape[0], dtype=np.int64) * step
    np.testing.assert_array_equal(idx, np.searchsorted(t, grid, side="left"))
    return step


def test_convert_two_events_three_days_apart(tmp_path, capsys):
    # the 1 ms index asked for 2.6e8 entries: 6.3 GB of RAM and a 2 GB file
    src, dst = tmp_path / "e.txt", tmp_path / "e.h5"
    src.write_text("0.000001 1 1 1\n259200.000001 2 2 0\n")
    assert main(["convert", str(src), str(dst), "--width", "10", "--height", "10"]) == 0, \
        capsys.readouterr().err
    assert dst.stat().st_size < 3 * 2**20
    step = _check_index(dst, np.array([1, 259_200_000_001]))
    assert step == 1000 * 2**10  # the finest power-of-two multiple of 1 ms that fits
    assert len(read_time_slice(dst, 0, 2)) == 1 and len(read_time_slice(dst, 2, None)) == 1
    assert read_events(dst).events["t"].tolist() == [1, 259_200_000_001]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 1000), cuts=st.lists(st.integers(1, 399), max_size=6, unique=True),
       cap=st.sampled_from([4, 16, 100]))
def test_a_coarser_index_is_right_and_the_same_for_any_chunking(tmp_path_factory, seed, cuts,
                                                                cap):
    rng = np.random.default_rng(seed)
    dt = rng.choice([0, 5, 300, 2_000, 60_000, 10**9], 400, p=[.2, .3, .2, .2, .09, .01])
    t = np.cumsum(dt).astype(np.int64) - 5_000_000
    ev = make_events(t, rng.integers(0, 240, t.size), rng.integers(0, 180, t.size),
                     rng.integers(0, 2, t.size))
    tmp = tmp_path_factory.mktemp("idx")
    old = H.MAX_INDEX_ENTRIES
    H.MAX_INDEX_ENTRIES = cap
    try:
        write_events(tmp / "whole.h5", ev, geometry=DAVIS240C)
        with Hdf5Writer(tmp / "parts.h5", DAVIS240C) as w:
            for part in np.split(ev, sorted(cuts)):
                w.append(part)
    finally:
        H.MAX_INDEX_ENTRIES = old
    for name in ("whole.h5", "parts.h5"):
        _check_index(tmp / name, t)
    with h5py.File(tmp / "whole.h5") as a, h5py.File(tmp / "parts.h5") as b:
        np.testing.assert_array_equal(a["events/time_index"][:], b["events/time_index"][:])
        assert a["events/time_index"].attrs["step_us"] == b["events/time_index"].attrs["step_us"]
    for lo, hi in ((None, None), (int(t[50]), int(t[300])), (int(t[7]) + 1, None)):
        a = 0 if lo is None else np.searchsorted(t, lo)
        b = t.size if hi is None else np.searchsorted(t, hi)
        np.testing.assert_array_equal(read_time_slice(tmp / "parts.h5", lo, hi).events, ev[a:b])


@pytest.mark.parametrize("offset,t,ok", [(2**63 - 2, [0, 1, 2], False),
                                         (-(2**63) + 1, [5, 0, -5], False),
                                         (-(2**63) + 6, [-5, 0, 5], True)])
def test_dsec_t_offset_near_int64_ends_is_checked(tmp_path, offset, t, ok):
    f = tmp_path / "dsec.h5"
    with h5py.File(f, "w") as h:
        g = h.create_group("events")
        g["t"] = np.sort(np.array(t, dtype=np.int64))
        g["x"] = np.array([1, 2, 3], np.uint16)
        g["y"] = np.array([1, 2, 3], np.uint16)
        g["p"] = np.array([1, 0, 1], np.int8)
        h["t_offset"] = np.int64(offset)
    if ok:
        assert read_events(f, width=10, height=10).events["t"].tolist() == [
            v + offset for v in sorted(t)]
    else:
        with pytest.raises(EventFormatError, match="plus /t_offset.*does not fit int64"):
            read_events(f, width=10, height=10)
