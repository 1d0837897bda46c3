"""Text / CSV reader and writer: real DAVIS 240C files, the numba kernel against its naive twin,
chunking invariance, and every kind of bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from naive_text import naive_parse

from evslip.core import DAVIS240C, DAVIS346, EVENT_DTYPE, SensorGeometry, check_events, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.io import open_events, read_events, write_events
from evslip.io.text import TextReader

SEQUENCES = ["boxes_rotation", "boxes_translation", "dynamic_rotation", "dynamic_translation",
             "poster_rotation", "poster_translation", "shapes_rotation", "shapes_translation"]


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_real_davis240c_file(shared_data, sequence):
    path = shared_data / "davis240c" / sequence / "events.txt"
    ea = read_events(path)
    assert len(ea) == 30000
    assert ea.geometry == DAVIS240C  # max x/y fit the 240x180 sensor: the policy picks it
    assert check_events(ea.events, DAVIS240C) is None
    assert ea.num_on + ea.num_off == 30000 and 0 < ea.num_on < 30000
    assert ea.metadata["format"] == "text" and ea.metadata["time_unit"] == "s"
    head = "\n".join(path.read_text().splitlines()[:2000])  # the naive twin is slow
    np.testing.assert_array_equal(ea.events[:2000], naive_parse(head))
    ref = np.loadtxt(path)
    np.testing.assert_array_equal(ea.events["x"], ref[:, 1])
    np.testing.assert_array_equal(ea.events["y"], ref[:, 2])
    np.testing.assert_array_equal(ea.events["p"], ref[:, 3])
    assert np.abs(ea.events["t"] - ref[:, 0] * 1e6).max() < 1.0


def test_seconds_are_floored_exactly_from_digits(tmp_path):
    f = tmp_path / "e.txt"
    # 0.000003 * 1e6 is 2.9999999999999996 in floats: the digits say 3 us exactly
    f.write_text("0.000003 1 2 1\n43.499039001 3 4 0\n1.0000019999 5 6 1\n2.5e-1 7 8 0\n")
    with pytest.raises(EventFormatError, match="not sorted"):
        read_events(f)
    f.write_text("0.000003 1 2 1\n1.0000019999 5 6 1\n43.499039001 3 4 0\n4.35e1 7 8 0\n")
    assert read_events(f).events["t"].tolist() == [3, 1000001, 43499039, 43500000]


@pytest.mark.parametrize("text,kwargs,expected_t", [
    ("10 1 2 1\n20 3 4 0\n", {}, [10, 20]),                              # integer us (auto)
    ("t,x,y,p\n0.5,1,2,1\n0.75,3,4,-1\n", {}, [500000, 750000]),         # CSV header, p -1
    ("x\ty\tt\tp\n1\t2\t5\t1\n3\t4\t6\t0\n", {}, [5, 6]),                # header reorders columns
    ("timestamp_ns x y polarity\n1500 1 2 1\n2999 3 4 0\n", {}, [1, 2]),  # unit in the header
    ("# comment\n\n% other\r\n1 1 2 1\r\n2 3 4 0\r\n", {}, [1, 2]),      # comments, CRLF
    ("1 , 1 , 2 , 1\n2;3;4;0", {}, [1, 2]),                             # separators, no final newline
    ("1 1 2 1\n2 3 4 0\n", {"time_unit": "ms"}, [1000, 2000]),
    ("2 1 2 1\n1 3 4 0\n3 5 6 1\n", {"on_unsorted": "drop"}, [2, 3]),
    ("-0.0000015 1 2 1\n-0.000001 3 4 0\n", {"time_unit": "s"}, [-2, -1]),  # floor below zero
    ("1 2 1 1\n", {"columns": "xtyp"}, [2]),
])
def test_text_variants(tmp_path, text, kwargs, expected_t):
    f = tmp_path / "e.csv"
    f.write_bytes(text.encode())
    ea = read_events(f, **kwargs)
    assert ea.events["t"].tolist() == expected_t
    assert check_events(ea.events, ea.geometry) is None


def test_kernel_matches_naive_twin_on_random_text(tmp_path):
    rng = np.random.default_rng(7)
    n = 3000
    t = 10**7 + np.cumsum(rng.integers(0, 30, n))
    lines = []
    for i in range(n):
        sec, frac = divmod(int(t[i]) * 1000 + int(rng.integers(0, 1000)), 10**9)
        sep = [" ", ",", "\t", " ,  "][i % 4]
        tt = f"{sec}.{frac:09d}" if i % 3 else f"{sec + frac / 1e9:.6e}"
        lines.append(sep.join([tt, str(rng.integers(0, 346)), str(rng.integers(0, 260)),
                               str(int(rng.integers(0, 2)) * 2 - 1)]))
    text = "\n".join(lines) + "\n"
    f = tmp_path / "r.txt"
    f.write_text(text)
    expected = naive_parse(text)
    assert expected.shape[0] == n
    # the exponent lines are rounded to 7 digits, so some go back in time: drop those
    keep = expected["t"] >= np.maximum.accumulate(expected["t"])
    assert not keep.all()
    got = read_events(f, on_unsorted="drop")
    np.testing.assert_array_equal(got.events, expected[keep])
    assert got.geometry == DAVIS346


_DATA = None


def _small_file(tmp_path_factory) -> tuple[Path, np.ndarray]:
    global _DATA
    if _DATA is None:
        rng = np.random.default_rng(3)
        n = 500
        ev = make_events(np.cumsum(rng.integers(0, 50, n)) + 10**7, rng.integers(0, 240, n),
                         rng.integers(0, 180, n), rng.integers(0, 2, n))
        path = tmp_path_factory.mktemp("text") / "small.txt"
        write_events(path, ev, geometry=DAVIS240C)
        _DATA = (path, ev)
    return _DATA


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(chunk_size=st.integers(1, 600), block_bytes=st.integers(1, 3000))
def test_chunking_never_changes_events(tmp_path_factory, chunk_size, block_bytes):
    path, ev = _small_file(tmp_path_factory)
    stream = open_events(path, chunk_size=chunk_size, block_bytes=block_bytes)
    chunks = list(stream)
    assert all(0 < c.shape[0] <= chunk_size for c in chunks)
    np.testing.assert_array_equal(np.concatenate(chunks), ev)


@pytest.mark.parametrize("text,match,offset", [
    ("1 2 3 1\n2 4 5 0\n1 6 7 1\n", "not sorted.*event 2", 16),
    ("1 2 3 1\n2 400 5 0\n", "outside the 240x180", 8),
    ("1 2 3 1\n2 4 5\n", "four fields", 13),
    ("1 2 3 1\n2 4 5 1 9\n", "four fields", 16),
    ("1 2 3 1\n2 4 5 3\n", "polarity", 8),
    ("1 2 3 1\n2 4.5 5 1\n", "integers", 8),
    ("1 2 3 1\n2 -4 5 1\n", "integers", 8),
    ("1 2 3 1\n2x 4 5 1\n", "decimal number", 9),
    ("1 2 3 1\nt x y p\n", "decimal number", 8),
    ("1 2 3 1\n2.5 4 5 1\n", "fractional timestamp", 8),
    ("1 2 3 1\n99999999999999999999 4 5 1\n", "int64", 8),
])
def test_bad_lines_name_file_and_offset(tmp_path, text, match, offset):
    f = tmp_path / "bad.txt"
    f.write_text(text)
    with pytest.raises(EventFormatError, match=match) as info:
        read_events(f, geometry=DAVIS240C)
    assert info.value.offset == offset
    assert info.value.path == str(f)
    assert str(f) in str(info.value) and "line " in str(info.value)


def test_empty_and_comment_only_files(tmp_path):
    for content in (b"", b"# nothing\n\n", b"t x y p\n"):
        f = tmp_path / "empty.txt"
        f.write_bytes(content)
        with pytest.raises(EventFormatError, match="no events"):
            read_events(f)


def test_long_line_is_not_text(tmp_path):
    f = tmp_path / "long.txt"
    f.write_bytes(b"1" * 10000)
    with pytest.raises(EventFormatError, match="longer than"):
        read_events(f)


def test_options_are_checked(tmp_path):
    f = tmp_path / "e.txt"
    f.write_text("1 2 3 1\n")
    with pytest.raises(ConfigError, match="does not understand option.*'colour'"):
        open_events(f, colour="red")
    with pytest.raises(ConfigError, match="time_unit"):
        open_events(f, time_unit="minutes")
    with pytest.raises(ConfigError, match="on_unsorted"):
        open_events(f, on_unsorted="sort")
    with pytest.raises(ConfigError, match="columns"):
        open_events(f, columns="txy")
    with pytest.raises(ConfigError, match="not both"):
        open_events(f, geometry=DAVIS240C, width=3, height=4)


def test_geometry_policy(tmp_path):
    f = tmp_path / "e.txt"
    for (x, y), geometry in [((239, 179), DAVIS240C), ((240, 10), DAVIS346),
                             ((400, 300), SensorGeometry(640, 480)),
                             ((1279, 719), SensorGeometry(1280, 720)),
                             ((2000, 5), SensorGeometry(2001, 6))]:
        f.write_text(f"1 0 0 1\n2 {x} {y} 0\n")
        assert TextReader(f).geometry == geometry           # the separate pass
        assert read_events(f).geometry == geometry          # chosen while reading
        assert len(list(TextReader(f))) == 1
    assert TextReader(f, width=4000, height=9).geometry == SensorGeometry(4000, 9)


@pytest.mark.parametrize("unit,sep,suffix", [("s", " ", ".txt"), ("us", ",", ".csv"),
                                             ("s", "\t", ".tsv")])
def test_writer_round_trip(tmp_path, unit, sep, suffix):
    rng = np.random.default_rng(11)
    n = 2000
    ev = make_events(np.sort(rng.integers(-10**6, 10**12, n)), rng.integers(0, 346, n),
                     rng.integers(0, 260, n), rng.integers(0, 2, n))
    f = tmp_path / ("out" + suffix)
    write_events(f, ev, geometry=DAVIS346, time_unit=unit)
    first_event_line = f.read_text().splitlines()[1]
    assert first_event_line.count(sep) == 3
    back = read_events(f)
    assert back.geometry == DAVIS346 and back.metadata["time_unit"] == unit
    np.testing.assert_array_equal(back.events, ev)
    assert back.events.dtype == EVENT_DTYPE


@pytest.mark.parametrize("sequence", ["shapes_rotation", "poster_translation"])
def test_fast_kernel_equals_general_kernel(shared_data, tmp_path, sequence):
    """The fast path (common lines) and the general kernel give identical events."""
    path = shared_data / "davis240c" / sequence / "events.txt"
    fast = TextReader(path, chunk_size=4096, block_bytes=5000)
    general = TextReader(path, chunk_size=4096, block_bytes=5000)
    general._force_general = True
    np.testing.assert_array_equal(fast.read_all().events, general.read_all().events)
    # and on a file mixing common lines with ones only the general kernel takes
    lines = path.read_text().splitlines()[:3000]
    mixed = [ln if i % 5 else ln.replace(" ", " , ") + "  " for i, ln in enumerate(lines)]
    mixed.insert(1000, "# a comment")
    f = tmp_path / "mixed.txt"
    f.write_text("\n".join(mixed))
    a = TextReader(f, block_bytes=777).read_all().events
    b_reader = TextReader(f, block_bytes=777)
    b_reader._force_general = True
    np.testing.assert_array_equal(a, b_reader.read_all().events)
    np.testing.assert_array_equal(a, naive_parse("\n".join(lines)))


def test_writing_into_a_missing_folder_names_the_target(tmp_path):
    ev = make_events([1, 2], [3, 4], [5, 6], [1, 0])
    target = tmp_path / "nonexist" / "out.txt"
    with pytest.raises(ConfigError) as info:
        write_events(target, ev, geometry=DAVIS240C)
    assert str(info.value) == f"cannot create {target}: No such file or directory"
