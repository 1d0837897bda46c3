"""Issue 17 item 4: others' HDF5 layouts (v2e, MVSEC, Metavision, DSEC read and written) and
compression filters h5py does not build in (hdf5plugin loaded, or the missing one named).

The files are written here with h5py the way each project writes them, then read with evslip;
the DSEC files evslip writes are checked with plain h5py against DSEC's definitions."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from evslip.cli.main import main
from evslip.core import DAVIS346, SensorGeometry, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.io import read_events, write_events
from evslip.io.hdf5 import read_time_slice


def _events(n: int = 4000, seed: int = 17, t0: int = 1_506_117_000_000_000,
            width: int = 346, height: int = 260) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_events(np.cumsum(rng.integers(0, 300, n)) + t0, rng.integers(0, width, n),
                       rng.integers(0, height, n), rng.integers(0, 2, n))


def test_v2e_events_table(tmp_path):
    """v2e's DVS HDF5 output: one (N, 4) uint32 dataset /events of t (us), x, y, p."""
    ev = _events(t0=0)
    f = tmp_path / "v2e.h5"
    with h5py.File(f, "w") as h:
        table = np.stack([ev["t"], ev["x"], ev["y"], ev["p"]], axis=1).astype(np.uint32)
        h.create_dataset("events", data=table, maxshape=(None, 4), compression="gzip")
    ea = read_events(f, chunk_size=999)
    np.testing.assert_array_equal(ea.events, ev)
    assert ea.metadata["layout"] == "v2e" and ea.geometry == DAVIS346  # inferred


def test_mvsec_float_seconds(tmp_path):
    """MVSEC: /davis/left/events, (N, 4) float64 x, y, t in seconds (epoch), p -1 / 1."""
    ev = _events()
    f = tmp_path / "mvsec.hdf5"
    with h5py.File(f, "w") as h:
        table = np.stack([ev["x"], ev["y"], ev["t"] / 1e6, 2.0 * ev["p"] - 1], axis=1)
        h.create_dataset("davis/left/events", data=table)
        h.create_dataset("davis/left/image_raw_ts", data=np.array([ev["t"][0] / 1e6]))
    ea = read_events(f)
    np.testing.assert_array_equal(ea.events, ev)  # seconds rounded to the microsecond
    assert ea.metadata["layout"] == "mvsec"
    sliced = read_time_slice(f, int(ev["t"][1000]), int(ev["t"][2000]))  # binary search
    np.testing.assert_array_equal(sliced.events, ev[1000:2000])
    with h5py.File(f, "a") as h:
        h["davis/left/events"][5, 3] = 0.5
    with pytest.raises(EventFormatError, match=r"column 3 \(p\): event 5: polarity 0.5"):
        read_events(f)


def test_metavision_geometry_attribute(tmp_path):
    """Metavision: compound /CD/events (x, y, p, t) and the root attribute geometry "WxH",
    which wins over the size the events imply (640x480 here)."""
    ev = _events(width=600, height=400)
    comp = np.zeros(ev.shape[0], dtype=[("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
    for r in "xypt":
        comp[r] = ev[r]
    f = tmp_path / "mv.hdf5"
    with h5py.File(f, "w") as h:
        h.create_dataset("CD/events", data=comp, chunks=(1024,))
        h.create_dataset("CD/indexes", data=np.zeros(3, dtype=[("id", "<u8"), ("ts", "<i8")]))
        h.attrs["geometry"] = "1280x720"
        h.attrs["format"] = "EVT3"  # Metavision's (a RAW format), not evslip's tag
    ea = read_events(f)
    np.testing.assert_array_equal(ea.events, ev)
    assert ea.geometry == SensorGeometry(1280, 720) and ea.metadata["layout"] == "metavision"
    assert read_events(f, width=700, height=500).geometry == SensorGeometry(700, 500)
    with h5py.File(f, "a") as h:
        h.attrs["geometry"] = b"1280 by 720"
    with pytest.raises(EventFormatError, match="geometry"):
        read_events(f)


def test_metavision_ecf_names_the_codec_and_the_fix(tmp_path):
    """ECF (filter 0x8ECF) is not in hdf5plugin: the error names it and Prophesee's plugin."""
    comp = np.zeros(10, dtype=[("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
    f = tmp_path / "ecf.hdf5"
    with h5py.File(f, "w") as h:  # the filter is optional: h5py records it without having it
        h.create_dataset("CD/events", data=comp, chunks=(5,), compression=0x8ECF,
                         allow_unknown_filter=True)
    with pytest.raises(EventFormatError, match=r"filter 36559 \(ECF\).*hdf5_ecf.*HDF5_PLUGIN_PATH"):
        read_events(f)


def _dsec_ms_to_idx(t_rel: np.ndarray) -> np.ndarray:
    """DSEC's definition: ms_to_idx[k] = index of the first event with t >= k ms."""
    return np.searchsorted(t_rel, np.arange(int(t_rel[-1]) // 1000 + 1) * 1000, side="left")


def test_dsec_written_as_dsec_defines_it(tmp_path):
    ev = _events(20_000, seed=2)
    f = tmp_path / "dsec.h5"
    write_events(f, np.array_split(ev, 7), geometry=SensorGeometry(640, 480), layout="dsec")
    with h5py.File(f, "r") as h:
        assert sorted(h["events"]) == ["p", "t", "x", "y"]
        assert {r: h["events"][r].dtype for r in "ptxy"} == {
            "p": np.uint8, "t": np.uint32, "x": np.uint16, "y": np.uint16}
        t_offset = int(h["t_offset"][()])
        assert t_offset == ev["t"][0] - ev["t"][0] % 1000
        t_rel = h["events/t"][:].astype(np.int64)
        np.testing.assert_array_equal(t_rel + t_offset, ev["t"])
        np.testing.assert_array_equal(h["ms_to_idx"][:], _dsec_ms_to_idx(t_rel))
        assert "format" not in h.attrs
    ea = read_events(f)
    np.testing.assert_array_equal(ea.events, ev)
    assert ea.metadata["layout"] == "dsec" and ea.geometry == SensorGeometry(640, 480)
    t_a, t_b = int(ev["t"][3000]) + 1, int(ev["t"][15000])
    sliced = read_time_slice(f, t_a, t_b)
    np.testing.assert_array_equal(sliced.events, ev[(ev["t"] >= t_a) & (ev["t"] < t_b)])
    # the slice goes through ms_to_idx: an index that lies is caught, not silently used
    with h5py.File(f, "a") as h:
        h["ms_to_idx"][:] = 0
    with pytest.raises(EventFormatError, match="ms_to_idx|time index"):
        read_time_slice(f, t_a, t_b)


def test_dsec_layout_refusals(tmp_path):
    ev = _events(10)
    ev["t"][9] = ev["t"][0] + (1 << 32) + 5  # 71.6 min after the first event
    f = tmp_path / "long.h5"
    with pytest.raises(ConfigError, match="event 9 .*uint32"):
        write_events(f, ev, geometry=DAVIS346, layout="dsec")
    with pytest.raises(ConfigError, match="index_step_us"):
        write_events(f, ev[:5], geometry=DAVIS346, layout="dsec", index_step_us=500)
    with pytest.raises(ConfigError, match="layout"):
        write_events(f, ev[:5], geometry=DAVIS346, layout="mvsec")
    assert not list(tmp_path.iterdir())


def test_convert_layout_dsec(tmp_path, capsys):
    ev = _events(3000, seed=8)
    src = tmp_path / "in.npy"
    write_events(src, ev)
    assert main(["convert", str(src), str(tmp_path / "d.h5"), "--layout", "dsec"]) == 0
    ea = read_events(tmp_path / "d.h5")
    assert ea.metadata["layout"] == "dsec"
    np.testing.assert_array_equal(ea.events, ev)
    assert main(["convert", str(src), str(tmp_path / "d.txt"), "--layout", "dsec"]) == 2
    assert "--layout applies to HDF5" in capsys.readouterr().err


def _blosc_dsec(path, ev: np.ndarray) -> None:
    """A DSEC events.h5 as DSEC's scripts write it: Blosc (hdf5plugin), t after t_offset."""
    hdf5plugin = pytest.importorskip("hdf5plugin", reason="the hdf5 extra is not installed")
    t_offset = int(ev["t"][0])
    with h5py.File(path, "w") as h:
        for r, dtype in (("p", np.uint8), ("x", np.uint16), ("y", np.uint16)):
            h.create_dataset(f"events/{r}", data=ev[r].astype(dtype), chunks=True,
                             **hdf5plugin.Blosc(cname="zstd"))
        t_rel = (ev["t"] - t_offset).astype(np.uint32)
        h.create_dataset("events/t", data=t_rel, chunks=True, **hdf5plugin.Blosc(cname="zstd"))
        h.create_dataset("ms_to_idx", data=_dsec_ms_to_idx(t_rel.astype(np.int64)).astype(np.uint64))
        h.create_dataset("t_offset", data=np.int64(t_offset))


def test_blosc_read_with_hdf5plugin(tmp_path):
    ev = _events(5000, seed=5, width=640, height=480)
    f = tmp_path / "events.h5"
    _blosc_dsec(f, ev)
    ea = read_events(f)
    np.testing.assert_array_equal(ea.events, ev)
    assert ea.metadata["layout"] == "dsec" and ea.geometry == SensorGeometry(640, 480)


_BLOCKED = textwrap.dedent("""
    import sys

    class NoHdf5plugin:  # hides the optional package, as if it were not installed
        def find_spec(self, name, path=None, target=None):
            if name == "hdf5plugin" or name.startswith("hdf5plugin."):
                raise ImportError("hdf5plugin hidden by the test")
            return None

    sys.meta_path.insert(0, NoHdf5plugin())
    from evslip.errors import EventFormatError
    from evslip.io import read_events
    try:
        read_events(sys.argv[1])
    except EventFormatError as exc:
        print("ERROR", exc)
    else:
        print("READ")
""")


def test_blosc_without_hdf5plugin_names_the_filter_and_the_fix(tmp_path):
    """Was: "can't open directory /usr/local/lib/plugin". A subprocess where hdf5plugin cannot
    be imported and HDF5_PLUGIN_PATH is an empty folder (no filter from anywhere else)."""
    f = tmp_path / "events.h5"
    _blosc_dsec(f, _events(100, width=640, height=480))
    empty = tmp_path / "no-plugins"
    empty.mkdir()
    env = {**os.environ, "HDF5_PLUGIN_PATH": str(empty)}
    out = subprocess.run([sys.executable, "-c", _BLOCKED, str(f)], capture_output=True,
                         text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ERROR"), out.stdout
    assert "filter 32001 (Blosc)" in out.stdout
    assert "pip install 'evslip[hdf5]'" in out.stdout
    assert "/usr/local" not in out.stdout
