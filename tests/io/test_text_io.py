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
    # the nearest microsecond: the 9-decimal stamps are integer microseconds plus float noise
    # (49.007117999 is 49 007 118 us); flooring moved about half of them 1 us early
    np.testing.assert_array_equal(ea.events["t"], np.round(ref[:, 0] * 1e6).astype(np.int64))


def test_seconds_are_rounded_exactly_from_digits(tmp_path):
    f = tmp_path / "e.txt"
    # 0.000003 * 1e6 is 2.9999999999999996 in floats: the digits say 3 us exactly
    f.write_text("0.000003 1 2 1\n43.499039001 3 4 0\n1.0000019999 5 6 1\n2.5e-1 7 8 0\n")
    with pytest.raises(EventFormatError, match="not sorted"):
        read_events(f)
    f.write_text("0.000003 1 2 1\n1.0000019999 5 6 1\n43.499039001 3 4 0\n4.35e1 7 8 0\n")
    assert read_events(f).events["t"].tolist() == [3, 1000002, 43499039, 43500000]


@pytest.mark.parametrize("text,kwargs,expected_t", [
    ("10 1 2 1\n20 3 4 0\n", {}, [10, 20]),                              # integer us (auto)
    ("t,x,y,p\n0.5,1,2,1\n0.75,3,4,-1\n", {}, [500000, 750000]),         # CSV header, p -1
    ("x\ty\tt\tp\n1\t2\t5\t1\n3\t4\t6\t0\n", {}, [5, 6]),                # header reorders columns
    ("timestamp_ns x y polarity\n1499 1 2 1\n2500 3 4 0\n", {}, [1, 3]),  # unit in the header
    ("# comment\n\n% other\r\n1 1 2 1\r\n2 3 4 0\r\n", {}, [1, 2]),      # comments, CRLF
    ("1 , 1 , 2 , 1\n2;3;4;0", {}, [1, 2]),                             # separators, no final newline
    ("1 1 2 1\n2 3 4 0\n", {"time_unit": "ms"}, [1000, 2000]),
    ("2 1 2 1\n1 3 4 0\n3 5 6 1\n", {"on_unsorted": "drop"}, [2, 3]),
    ("-0.0000016 1 2 1\n-0.0000015 3 4 0\n", {"time_unit": "s"}, [-2, -1]),  # halves upward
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


# ---------------------------------------------------------------- exact times (issue 15)
def _both_kernels(f, **kw):
    """The events of the fast path and of the general kernel (they must agree)."""
    fast = TextReader(f, **kw).read_all().events
    general = TextReader(f, **kw)
    general._force_general = True
    slow = general.read_all().events
    np.testing.assert_array_equal(fast, slow)
    return fast


@pytest.mark.parametrize("time,unit,expected", [
    ("9223372036854775807", "us", 2**63 - 1),               # was ...800: a digit dropped
    ("-9223372036854775807", "us", -(2**63 - 1)),
    ("1234567890123456789", "us", 1234567890123456789),     # was ...780
    ("9223372036854.775807", "s", 2**63 - 1),
    ("9223372036854.7758074999999", "s", 2**63 - 1),
    ("9.223372036854775807e18", "us", 2**63 - 1),
    ("9223372036854775807000", "ns", 2**63 - 1),
    ("9223372036854775806500", "ns", 2**63 - 1),             # half: upward
    ("0.0000000000000000000000000000000000000000000000000000000000000000000000001", "s", 0),
    ("1.00000149999999999999999999999999999", "s", 1000001),
    ("1.00000150000000000000000000000000000", "s", 1000002),
    ("-1.00000150000000000000000000000000000", "s", -1000001),
    ("-1.00000150000000000000000000000000001", "s", -1000002),
    ("000000000000000000000000000000000000042", "us", 42),
    ("4200000000000000000000000000e-26", "us", 42),
])
def test_times_are_exact_from_all_their_digits(tmp_path, time, unit, expected):
    f = tmp_path / "e.txt"
    f.write_text(f"{time} 1 2 1\n")
    assert _both_kernels(f, time_unit=unit)["t"].tolist() == [expected]
    assert naive_parse(f.read_text(), time_unit=unit)["t"].tolist() == [expected]


@pytest.mark.parametrize("time,unit", [
    ("9223372036854775808", "us"),                           # was accepted as ...800
    ("99999999999999999999", "us"),
    ("-9223372036854775808", "us"),
    ("9223372036854.7758075", "s"),                          # rounds past the limit
    ("9223372036854775807500", "ns"),
    ("1e19", "us"),
    ("1e99999", "s"),
])
def test_times_beyond_int64_are_refused(tmp_path, time, unit):
    f = tmp_path / "e.txt"
    f.write_text(f"1 1 2 1\n{time} 1 2 1\n")
    with pytest.raises(EventFormatError, match="does not fit int64") as info:
        _both_kernels(f, time_unit=unit)
    assert info.value.offset == 8 and "line 2" in str(info.value)


def test_coordinates_are_exact_from_all_their_digits(tmp_path):
    f = tmp_path / "e.txt"
    f.write_text("1 0000000000000000000000012 12.000000000000000000000000000 1\n"
                 "2 65535 1.2e1 -1\n")
    assert _both_kernels(f).tolist() == [(1, 12, 12, 1), (2, 65535, 12, 0)]
    for bad in ("12.0000000000000000000000001", "65536", "1e5", "100000000000000000000000"):
        f.write_text(f"1 {bad} 2 1\n")
        with pytest.raises(EventFormatError, match="integers in 0..65535"):
            read_events(f)


def test_event_camera_dataset_stamps_round_to_their_microsecond(tmp_path):
    """The ECD stamps are integer microseconds turned into seconds through floats: 9 decimals
    with +-1 ns of noise. Flooring put 49.007117999 at 49007117 us, 1 us before 49.007118000,
    and tied it with the events of 49007117 us; rounding gives both their microsecond."""
    f = tmp_path / "ecd.txt"
    f.write_text("49.007117000 10 10 1\n49.007117999 11 10 0\n49.007118000 12 10 1\n"
                 "49.007118001 13 10 0\n49.0071185 14 10 1\n49.007118999 15 10 0\n")
    t = _both_kernels(f)["t"].tolist()
    assert t == [49007117, 49007118, 49007118, 49007118, 49007119, 49007119]
    assert naive_parse(f.read_text())["t"].tolist() == t


# ---------------------------------------------------------------- long lines (issue 15)
@pytest.mark.parametrize("block_bytes", [1, 100, 4095, 4096, 4097, 4100, 1 << 20])
def test_lines_over_4096_bytes_are_refused_wherever_they_fall(tmp_path, block_bytes):
    """Was: a complete long line inside a block was accepted (only a carried one was refused)."""
    f = tmp_path / "e.txt"
    ok_event = "2 3 4 1" + " " * (4096 - 7)        # 4096 bytes before the newline
    ok_crlf = "3 3 4 1" + " " * (4095 - 7) + "\r"  # 4096 with its '\r'
    f.write_bytes(f"1 2 3 1\n{ok_event}\n{ok_crlf}\n#{'c' * 4095}\n4 1 1 0\n".encode())
    assert len(read_events(f, block_bytes=block_bytes)) == 4
    lines = ["1 2 3 1", "# " + "c" * 4095, "2 3 4 1"]  # a 4097-byte comment
    for long_line in ("# " + "c" * 4095, "2 3 4 1" + " " * 4090, "2 3 4 1" + " " * 4089 + "\r",
                      " " * 4097, "2" + "0" * 4096 + " 3 4 1"):
        lines[1] = long_line
        f.write_bytes(("\n".join(lines) + "\n").encode())
        for force_general in (False, True):
            reader = TextReader(f, block_bytes=block_bytes)
            reader._force_general = force_general
            with pytest.raises(EventFormatError, match="longer than 4096 bytes") as info:
                reader.read_all()
            assert info.value.offset == 8 and "line 2" in str(info.value)


def test_a_long_line_before_the_first_event_is_refused(tmp_path):
    f = tmp_path / "e.txt"
    f.write_bytes(b"# short\n#" + b"x" * 4096 + b"\n1 2 3 1\n")
    with pytest.raises(EventFormatError, match="line 2: a line longer than 4096") as info:
        read_events(f)
    assert info.value.offset == 8


# ---------------------------------------------------------------- the coordinate range (issue 15)
def test_coordinate_65535_fits_the_inferred_sensor(tmp_path):
    """Was: ValueError 'SensorGeometry.width=65536 does not fit uint16 coordinates'."""
    f = tmp_path / "e.txt"
    f.write_text("1 65535 2 1\n2 3 65535 0\n")
    for reader in (lambda: read_events(f), lambda: TextReader(f).read_all()):
        ea = reader()
        assert ea.geometry == SensorGeometry(65536, 65536)
    assert TextReader(f).geometry == SensorGeometry(65536, 65536)  # the separate scan
    assert len(read_events(f, width=65536, height=65536)) == 2
    with pytest.raises(EventFormatError, match="outside the 65535x65536 sensor"):
        read_events(f, width=65535, height=65536)
    out = tmp_path / "o.txt"
    write_events(out, read_events(f))
    assert read_events(out).geometry == SensorGeometry(65536, 65536)  # the evslip comment
