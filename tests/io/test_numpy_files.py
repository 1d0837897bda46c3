"""``.npy`` / ``.npz``: others' layouts (field order, dtypes, aliases, 2-D), streaming, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from evslip.core import DAVIS240C, SensorGeometry, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.io import open_events, read_events, write_events


def _events(n=700, seed=2):
    rng = np.random.default_rng(seed)
    return make_events(np.cumsum(rng.integers(0, 100, n)), rng.integers(0, 240, n),
                       rng.integers(0, 180, n), rng.integers(0, 2, n))


def test_foreign_structured_layouts(tmp_path):
    ev = _events()
    # tonic-like: x, y, t, p with other dtypes; polarity as bool; t as float seconds
    other = np.zeros(ev.shape[0], dtype=[("x", "<i4"), ("y", "<f8"), ("timestamp", "<u8"),
                                         ("polarity", "?")])
    other["x"], other["y"], other["timestamp"], other["polarity"] = ev["x"], ev["y"], ev["t"], ev["p"]
    np.save(tmp_path / "a.npy", other)
    np.testing.assert_array_equal(read_events(tmp_path / "a.npy").events, ev)
    secs = np.zeros(ev.shape[0], dtype=[("t", "<f8"), ("x", "<u2"), ("y", "<u2"), ("p", "<i2")])
    secs["t"] = ev["t"] / 1e6
    secs["x"], secs["y"], secs["p"] = ev["x"], ev["y"], np.where(ev["p"] == 1, 1, -1)
    np.save(tmp_path / "s.npy", secs)
    with pytest.raises(EventFormatError, match="time_unit"):
        read_events(tmp_path / "s.npy")
    np.testing.assert_array_equal(read_events(tmp_path / "s.npy", time_unit="s").events, ev)
    # a 2-D (N, 4) array in x, y, t, p column order
    cols = np.stack([ev["x"], ev["y"], ev["t"], ev["p"]], axis=1).astype(np.int64)
    np.save(tmp_path / "c.npy", cols)
    np.testing.assert_array_equal(read_events(tmp_path / "c.npy", columns="xytp").events, ev)
    # npz holding one structured array under any name
    np.savez(tmp_path / "one.npz", recording=other)
    np.testing.assert_array_equal(read_events(tmp_path / "one.npz").events, ev)


def test_npy_streams_memory_mapped_in_chunks(tmp_path):
    ev = _events(5000)
    write_events(tmp_path / "e.npy", ev, geometry=DAVIS240C)
    chunks = list(open_events(tmp_path / "e.npy", chunk_size=333))
    assert [c.shape[0] for c in chunks[:-1]] == [333] * (len(chunks) - 1)
    np.testing.assert_array_equal(np.concatenate(chunks), ev)
    np.testing.assert_array_equal(np.load(tmp_path / "e.npy", allow_pickle=False), ev)


def test_npz_writer_keeps_geometry(tmp_path):
    ev = _events()
    write_events(tmp_path / "e.npz", ev, geometry=SensorGeometry(640, 480))
    with np.load(tmp_path / "e.npz", allow_pickle=False) as z:
        assert sorted(z.files) == ["height", "p", "t", "width", "x", "y"]
    ea = read_events(tmp_path / "e.npz", chunk_size=64)
    assert ea.geometry == SensorGeometry(640, 480)
    np.testing.assert_array_equal(ea.events, ev)


def test_unsorted_npy_names_event_and_byte_offset(tmp_path):
    ev = _events()
    ev["t"][100] = ev["t"][99] - 1
    np.save(tmp_path / "u.npy", ev)
    with pytest.raises(EventFormatError, match="event 100 ") as info:
        read_events(tmp_path / "u.npy", chunk_size=64)
    header = (tmp_path / "u.npy").stat().st_size - ev.nbytes
    assert info.value.offset == header + 100 * ev.dtype.itemsize
    kept = read_events(tmp_path / "u.npy", on_unsorted="drop")
    assert len(kept) == len(ev) - 1


@pytest.mark.parametrize("make,match", [
    (lambda p: np.save(p, np.array([object()], dtype=object)), "objects"),
    (lambda p: np.save(p, np.zeros((3, 3))), r"shape \(3, 3\)"),
    (lambda p: np.save(p, np.zeros(3, dtype=[("t", "<i8"), ("x", "<u2")])), "'y'"),
    (lambda p: np.save(p, np.zeros(0, dtype=[("t", "<i8"), ("x", "<u2"), ("y", "<u2"),
                                            ("p", "i1")])), "no events"),
    (lambda p: np.save(p, np.array([[1, -2, 3, 1]])), "x=-2"),
    (lambda p: np.save(p, np.array([[1, 2, 3, 5]])), "polarity 5"),
])
def test_bad_npy(tmp_path, make, match):
    path = tmp_path / "bad.npy"
    make(path)
    with pytest.raises(EventFormatError, match=match):
        read_events(path)


def test_truncated_npy_and_bad_options(tmp_path):
    write_events(tmp_path / "e.npy", _events(), geometry=DAVIS240C)
    data = (tmp_path / "e.npy").read_bytes()
    (tmp_path / "t.npy").write_bytes(data[:-5])
    with pytest.raises(EventFormatError, match="truncated"):
        read_events(tmp_path / "t.npy")
    with pytest.raises(ConfigError, match="accepts"):
        open_events(tmp_path / "e.npy", topic="/x")


@pytest.mark.parametrize("name", ["out.npy", "out.npz"])
def test_writing_into_a_missing_folder_names_the_target(tmp_path, name):
    ev = make_events([1, 2], [3, 4], [5, 6], [1, 0])
    target = tmp_path / "nonexist" / name
    with pytest.raises(ConfigError) as info:
        write_events(target, ev, geometry=DAVIS240C)
    message = str(info.value)
    assert message == f"cannot create {target}: No such file or directory"
    assert ".part" not in message and ".evslip-npz" not in message


# ---------------------------------------------------------------- checked columns (issue 15)
def _structured(**columns):
    cols = {"t": np.array([1, 2, 3], np.int64), "x": np.array([1, 2, 3], np.uint16),
            "y": np.array([1, 2, 3], np.uint16), "p": np.array([1, 0, 1], np.int8)}
    cols.update(columns)
    arr = np.zeros(3, dtype=[(r, c.dtype) for r, c in cols.items()])
    for r, c in cols.items():
        arr[r] = c
    return arr


@pytest.mark.parametrize("role,values,match", [
    ("t", np.array([True, True, True]), r"field 't' has dtype bool \(boolean\)"),
    ("x", np.array([1 + 0j, 2, 3]), r"field 'x' has dtype complex128"),
    ("x", np.array([1, 65536, 3], np.int32), r"field 'x': event 1: x=65536 is not an integer"),
    ("y", np.array([1, np.inf, 3]), r"field 'y': event 1: y=inf is not an integer"),
    ("p", np.array([1, 0.5, 1]), r"field 'p': event 1: polarity 0.5 is not"),
    ("t", np.array([1, 2, 2**63], np.uint64), r"field 't': event 2: t=9223372036854775808 does"),
])
def test_npy_and_npz_refuse_by_field(tmp_path, role, values, match):
    arr = _structured(**{role: values})
    np.save(tmp_path / "e.npy", arr)
    np.savez(tmp_path / "one.npz", events=arr)
    np.savez(tmp_path / "split.npz", **{r: arr[r] for r in "txyp"})
    split_match = match.replace(f"field '{role}'", f"member '{role}'")
    for name, m in (("e.npy", match), ("one.npz", match), ("split.npz", split_match)):
        with pytest.raises(EventFormatError, match=m):
            read_events(tmp_path / name)


def test_2d_array_errors_name_the_column(tmp_path):
    np.save(tmp_path / "c.npy", np.array([[1, 2, 3, 1], [2, 70000, 3, 0]]))
    with pytest.raises(EventFormatError, match=r"column 1 \(x\): event 1: x=70000"):
        read_events(tmp_path / "c.npy")
    with pytest.raises(EventFormatError, match=r"column 1 \(y\): event 1: y=70000"):
        read_events(tmp_path / "c.npy", columns="tyxp")


def test_integer_times_in_a_finer_unit_are_rounded_to_the_nearest_us(tmp_path):
    arr = _structured(t=np.array([1499, 1500, 2501], np.int64))
    np.save(tmp_path / "e.npy", arr)
    assert read_events(tmp_path / "e.npy", time_unit="ns").events["t"].tolist() == [1, 2, 3]
    arr = _structured(t=np.array([49.007117999, 49.007118, 49.0071185]))
    np.save(tmp_path / "s.npy", arr)
    assert read_events(tmp_path / "s.npy", time_unit="s").events["t"].tolist() == [
        49007118, 49007118, 49007119]


def test_npz_size_members_are_checked(tmp_path):
    arr = _structured()
    np.savez(tmp_path / "e.npz", **{r: arr[r] for r in "txyp"}, width=np.float64(240.5),
             height=np.int64(180))
    with pytest.raises(EventFormatError, match="width=240.5 is not an integer"):
        open_events(tmp_path / "e.npz")


@pytest.mark.parametrize("name", ["e.npy", "e.npz"])
def test_coordinate_65535_fits_the_inferred_sensor(tmp_path, name):
    """Was: ValueError 'SensorGeometry.width=65536 does not fit uint16 coordinates'."""
    ev = make_events([1, 2], [65535, 3], [2, 65535], [1, 0])
    write_events(tmp_path / name, ev, format=name[2:])
    ea = read_events(tmp_path / name)
    assert ea.geometry == SensorGeometry(65536, 65536)
    np.testing.assert_array_equal(ea.events, ev)
