"""Issue 17 item 5: the files faery writes (EVT 3.0, EVT 2.0, DAT, CSV, AEDAT4), read by evslip
exactly as faery's own reader reads them; and what evslip writes read by faery.

faery writes EVT / DAT times relative to a ``% t0`` header line (its default ``zero_t0``) and
adds it back when reading; its EVT 3.0 encoder leaves out a TIME_LOW of 0 after the first
TIME_HIGH; its CSV header names the sensor size (``t,x@240,y@180,on``)."""

from __future__ import annotations

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.core import SensorGeometry, make_events
from evslip.errors import EventFormatError
from evslip.io import read_events, write_events
from evslip.io.prophesee import evt3_package, read_header

faery = pytest.importorskip("faery", reason="faery (evslip[compat]) is not installed")

GEOMETRY = SensorGeometry(240, 180)
T0_US = 43_500_000  # the 43.5 s evslip lost before


def _events(n: int = 5000, seed: int = 21) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = T0_US + np.concatenate([[0, 0, 0], np.cumsum(rng.integers(0, 50, n - 3))])
    return make_events(t, rng.integers(0, 240, n), rng.integers(0, 180, n), rng.integers(0, 2, n))


def _faery_array(ev: np.ndarray) -> np.ndarray:
    out = np.zeros(ev.shape[0], dtype=faery.EVENTS_DTYPE)
    out["t"], out["x"], out["y"], out["on"] = ev["t"], ev["x"], ev["y"], ev["p"] == 1
    return out


def _faery_reads(path) -> np.ndarray:
    stream = faery.events_stream_from_file(path)
    got = np.concatenate(list(stream))
    return make_events(got["t"].astype(np.int64), got["x"], got["y"], got["on"].astype(np.int8))


@pytest.mark.parametrize("name,version", [("e.raw", "evt3"), ("e2.raw", "evt2"),
                                          ("e.dat", "dat2"), ("e.csv", None),
                                          ("e.aedat4", None)])
def test_evslip_reads_faerys_files_as_faery_does(tmp_path, name, version):
    ev = _events()
    f = tmp_path / name
    stream = faery.events_stream_from_array(_faery_array(ev), dimensions=(240, 180))
    stream.to_file(f, **({"version": version} if version else {}))
    theirs = _faery_reads(f)
    np.testing.assert_array_equal(theirs, ev)  # faery's own round trip
    ea = read_events(f)
    np.testing.assert_array_equal(ea.events, theirs)
    assert ea.geometry == GEOMETRY
    if name.endswith((".raw", ".dat")):
        header = f.read_bytes()[:300].lower()
        assert b"% t0 43500000" in header  # the times in the file are relative to it
        assert ea.metadata["t0_us"] == T0_US


def test_faerys_evt3_first_events_without_time_low(tmp_path):
    """faery leaves out the TIME_LOW of 0 after the first TIME_HIGH: the first three events
    (t0 + 0) were dropped, silently; evslip's kernel and the evt3 package now keep them."""
    ev = _events(300)
    f = tmp_path / "e.raw"
    faery.events_stream_from_array(_faery_array(ev), dimensions=(240, 180)).to_file(f)
    with open(f, "rb") as fh:
        _, offset = read_header(fh, str(f))
    words = np.frombuffer(f.read_bytes()[offset:], "<u2")
    assert words[0] >> 12 == 0x8 and 0x6 not in (words[1] >> 12, words[2] >> 12)  # no TIME_LOW
    decoders = ["evslip"] + (["evt3"] if evt3_package() is not None else [])
    for decoder in decoders:
        ea = read_events(f, decoder=decoder)
        np.testing.assert_array_equal(ea.events, ev)
        assert ea.metadata["decoder"] == decoder  # no fallback: the two agree


def test_faery_reads_what_evslip_writes(tmp_path):
    ev = _events(4000, seed=3)
    f = tmp_path / "out.aedat4"
    write_events(f, ev, geometry=GEOMETRY, events_per_packet=1000)
    np.testing.assert_array_equal(_faery_reads(f), ev)
    stream = faery.events_stream_from_file(f)
    assert tuple(stream.dimensions()) == (240, 180)


def test_bad_t0_header_is_a_format_error(tmp_path):
    f = tmp_path / "e.dat"
    faery.events_stream_from_array(_faery_array(_events(50)), dimensions=(240, 180)).to_file(f)
    data = f.read_bytes()
    f.write_bytes(data.replace(b"% T0 43500000", b"% T0 43.5s"))
    with pytest.raises(EventFormatError, match="t0 43.5s"):
        read_events(f)


def test_csv_header_and_the_columns_override(tmp_path, capsys):
    ev = _events(2000, seed=4)
    f = tmp_path / "e.csv"
    faery.events_stream_from_array(_faery_array(ev), dimensions=(240, 180)).to_file(f)
    assert f.read_text().splitlines()[0] == "t,x@240,y@180,on"
    ea = read_events(f)
    np.testing.assert_array_equal(ea.events, ev)
    assert ea.geometry == GEOMETRY  # from the header, not inferred from the events
    # a header evslip cannot read: refused, unless columns= says the order (it then wins)
    g = tmp_path / "other.csv"
    lines = f.read_text().splitlines()
    g.write_text("\n".join(["stamp_ns,col_px,row_px,sign"] + lines[1:]) + "\n")
    with pytest.raises(EventFormatError, match="columns='txyp'"):
        read_events(g)
    np.testing.assert_array_equal(read_events(g, columns="txyp").events, ev)
    # columns= wins over a header that names other roles
    swapped = read_events(f, columns="tyxp", geometry=SensorGeometry(240, 240))
    np.testing.assert_array_equal(swapped.events["x"], ev["y"])
    np.testing.assert_array_equal(swapped.events["y"], ev["x"])
    # and on the command line
    assert main(["convert", str(g), str(tmp_path / "o.h5"), "--columns", "txyp"]) == 0
    np.testing.assert_array_equal(read_events(tmp_path / "o.h5").events, ev)
    assert main(["convert", str(tmp_path / "o.h5"), str(tmp_path / "o2.h5"),
                 "--columns", "txyp"]) == 2
    assert "--columns applies to text/CSV" in capsys.readouterr().err
