"""Format detection, write dispatch, and round trips through every writer of this part."""

from __future__ import annotations

import numpy as np
import pytest

from evslip.core import DAVIS240C, SensorGeometry, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.io import EventStream, detect_format, open_events, read_events, write_events


@pytest.mark.parametrize("name,content,fmt", [
    ("a.bag", b"#ROSBAG V2.0\n....", "rosbag1"),
    ("a.bin", b"\x93NUMPY\x01\x00", "npy"),
    ("a.h5", b"\x89HDF\r\n\x1a\n" + bytes(100), "hdf5"),
    ("a.aedat4", b"#!AER-DAT4.0\r\n", "aedat4"),
    ("a.raw", b"% evt 3.0\n% end\n", "raw"),
    ("x", b"% evt 3.0\n% end\n", "raw"),
    ("a.dat", b"% Data file containing CD events.\n", "dat"),
    ("a.mcap", b"\x89MCAP0\r\n", "rosbag2"),
    ("a.db3", b"SQLite format 3\x00", "rosbag2"),
    ("noext", b"0.1 2 3 1\n", "text"),
])
def test_detect_format(tmp_path, name, content, fmt):
    f = tmp_path / name
    f.write_bytes(content)
    assert detect_format(f) == fmt


@pytest.mark.parametrize("name,content,match", [
    ("a.h5", b"0.1 2 3 1\n", "says hdf5"),
    ("a.npy", b"#ROSBAG V2.0\n", "says npy but the file starts like rosbag1"),
    ("a.raw", b"\x00\x01", "'%' header"),
    ("a.xyz", bytes(range(256)), "unknown event-recording format"),
    ("a.txt", b"", "empty file: no events"),
])
def test_detect_format_errors(tmp_path, name, content, match):
    f = tmp_path / name
    f.write_bytes(content)
    with pytest.raises(EventFormatError, match=match) as info:
        open_events(f)
    assert str(f) in str(info.value)


def test_folder_without_bag(tmp_path):
    with pytest.raises(EventFormatError, match="ROS 2 bag"):
        detect_format(tmp_path)
    with pytest.raises(FileNotFoundError):
        detect_format(tmp_path / "missing.txt")


def _events(n=4000, seed=1):
    rng = np.random.default_rng(seed)
    return make_events(np.cumsum(rng.integers(0, 25, n)) + 10**9, rng.integers(0, 240, n),
                       rng.integers(0, 180, n), rng.integers(0, 2, n))


def test_round_trip_through_every_writer(tmp_path, shared_data):
    """Real events go text -> h5 -> npy -> npz -> text (us) -> csv and come back identical."""
    original = read_events(shared_data / "davis240c" / "shapes_translation" / "events.txt")
    previous = original
    for i, suffix in enumerate([".h5", ".npy", ".npz", ".txt", ".csv"]):
        target = tmp_path / f"step{i}{suffix}"
        with open_events(previous.metadata["path"], chunk_size=4093) as stream:
            write_events(target, stream, **({"time_unit": "us"} if suffix == ".txt" else {}))
        back = read_events(target, chunk_size=1 + 1000 * i)
        np.testing.assert_array_equal(back.events, original.events)
        assert back.geometry == DAVIS240C
        previous = back


def test_write_events_inputs_and_refusals(tmp_path):
    ev = _events()
    chunks = np.array_split(ev, 7)
    write_events(tmp_path / "c.h5", iter(chunks), geometry=DAVIS240C)
    np.testing.assert_array_equal(read_events(tmp_path / "c.h5").events, ev)
    with pytest.raises(ConfigError, match="needs the sensor geometry"):
        write_events(tmp_path / "d.h5", chunks)
    bad = ev.copy()
    bad["t"][10] = 0
    with pytest.raises(ConfigError, match="not sorted"):
        write_events(tmp_path / "u.npy", bad)
    with pytest.raises(ConfigError, match="not sorted"):
        write_events(tmp_path / "u2.npy", [ev[2000:], ev[:2000]])
    assert not (tmp_path / "u2.npy").exists() and not (tmp_path / "u2.npy.part").exists()
    with pytest.raises(ConfigError, match="outside"):
        write_events(tmp_path / "o.h5", ev, geometry=SensorGeometry(100, 100))
    with pytest.raises(ConfigError, match="cannot tell which format"):
        write_events(tmp_path / "file.xyz", ev)
    with pytest.raises(ConfigError, match="dtype|chunks must be"):
        write_events(tmp_path / "f.npy", [np.zeros(3)])
    with pytest.raises(ConfigError, match="does not understand"):
        write_events(tmp_path / "f.npy", ev, compression="gzip")
    write_events(tmp_path / "f.data", ev, format="npy")
    assert detect_format(tmp_path / "f.data") == "npy"


def test_write_bag_dispatch(tmp_path):
    pytest.importorskip("evslip.io.rosbag_writer", reason="the ROS bag writer (io-binary) is absent")
    ev = _events(3000)
    write_events(tmp_path / "e.bag", ev, geometry=DAVIS240C)
    write_events(str(tmp_path / "ros2") + "/", ev, geometry=DAVIS240C)
    for target in (tmp_path / "e.bag", tmp_path / "ros2"):
        stream = open_events(target)
        assert isinstance(stream, EventStream)
        np.testing.assert_array_equal(stream.read_all().events, ev)
        assert stream.metadata["topics"][0]["count"] >= 1


@pytest.mark.parametrize("name", ["out.npy", "out.txt", "out.h5", "out.npz"])
def test_a_folder_named_like_a_temporary_is_neither_used_nor_removed(tmp_path, name):
    # the writers' temporary is a new file in a new private folder: ``target.part`` (the old
    # temporary's name) is someone else's, whatever it is, and stays as it was
    ev = make_events([1, 2], [3, 4], [5, 6], [1, 0])
    target = tmp_path / name
    (tmp_path / (name + ".part")).mkdir()
    write_events(target, ev, geometry=DAVIS240C)
    assert (tmp_path / (name + ".part")).is_dir()
    np.testing.assert_array_equal(read_events(target).events, ev)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, name + ".part"])


@pytest.mark.parametrize("name", ["out.npy", "out.txt", "out.npz", "out.h5"])
def test_a_symlink_named_like_a_temporary_is_not_followed_nor_removed(tmp_path, name):
    ev = make_events([1, 2], [3, 4], [5, 6], [1, 0])
    victim = tmp_path / "victim.bin"
    victim.write_bytes(b"keep me")
    link = tmp_path / (name + ".part")
    link.symlink_to(victim)
    write_events(tmp_path / name, ev, geometry=DAVIS240C)
    assert link.is_symlink() and victim.read_bytes() == b"keep me"
    np.testing.assert_array_equal(read_events(tmp_path / name).events, ev)
