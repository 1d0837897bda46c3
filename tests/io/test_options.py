"""Issue 15 item 11: every unknown option or bad option value of ``read_events`` /
``open_events`` / ``write_events`` is one ``ConfigError`` naming the option and the format's
options, whatever the format (a small fuzz over formats x options)."""

from __future__ import annotations

import inspect
import itertools
import random

import numpy as np
import pytest

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.errors import ConfigError
from evslip.io import open as io_open
from evslip.io import read_events, write_events

# Values no option of any reader or writer accepts (each option also gets its own bad values).
_JUNK = ["zz", 5, -1, 99, 1.5, True, None, [1, 2], object(), "gzip", "txyp", SensorGeometry(1, 1)]
_BAD = {  # values refused by the named option, whatever the format
    "time_unit": ["minutes", 5, "S"], "columns": [5, 1.5, [1, 2]],
    "compression": ["gzip2", 1, True], "compression_level": [99, -1, "1", 1.5],
    "geometry": ["x", (240, 180), 3], "width": ["a", 0, 70000, 1.5], "height": ["a", 0, -3],
    "on_unsorted": ["sort", 3, None], "topic": [5, b"/t"], "fast": ["no", 0],
    "decoder": ["zz", None], "block_bytes": [0, True, "4"], "key": [3],
    "t_start_us": ["0", 1.5], "t_end_us": [[0]], "stream_id": [-1, "0"],
    "sep": [5, "|"], "header": ["x", 1], "compress": ["x", None], "chunk_events": ["a", 0],
    "index_step_us": [1.5, 0], "events_per_message": [0, "1"], "message_period_us": [-1, 2.5],
    "storage": ["zz", None], "overwrite": ["yes"], "frame_id": [3], "wrench_topic": [""],
    "wrench": [[1, 2]], "events_per_packet": [0, "10", 2.5], "layout": ["mvsec", 1, None],
}


def _events(n: int = 50) -> np.ndarray:
    ev = np.zeros(n, EVENT_DTYPE)
    ev["t"] = np.arange(n) * 10
    ev["x"] = np.arange(n) % 20
    ev["y"] = np.arange(n) % 10
    ev["p"] = np.arange(n) % 2
    return ev


@pytest.fixture
def recordings(shared_data, tmp_path):
    """One small recording per readable format (shared files where they exist)."""
    ev = _events()
    g = SensorGeometry(20, 10)
    files = {
        "rosbag1": shared_data / "ros" / "test_events_1.bag",
        "raw": shared_data / "prophesee" / "evt3_sample.raw",
        "text": shared_data / "davis240c" / "shapes_translation" / "events.txt",
    }
    files["rosbag2"] = shared_data / "ros" / "test_events_1"
    for fmt, name in (("npy", "e.npy"), ("npz", "e.npz"), ("hdf5", "e.h5"),
                      ("aedat4", "e.aedat4")):
        p = tmp_path / name
        write_events(p, ev, geometry=g)
        files[fmt] = p
    # a Prophesee DAT file by hand: '%' header, event type and size bytes, 8-byte CD events
    words = np.zeros((ev.shape[0], 2), dtype="<u4")
    words[:, 0] = ev["t"]
    words[:, 1] = ev["x"].astype(np.uint32) | (ev["y"].astype(np.uint32) << 14) \
        | (ev["p"].astype(np.uint32) << 28)
    files["dat"] = tmp_path / "e.dat"
    files["dat"].write_bytes(b"% Data file containing CD events.\n% Width 20\n% Height 10\n"
                             + bytes([0x0C, 8]) + words.tobytes())
    return files


def _check(info: pytest.ExceptionInfo, option: str, accepted: dict) -> None:
    msg = str(info.value)
    assert repr(option) in msg or f"{option} must be" in msg, msg
    for known in accepted:  # the format's valid options are listed
        assert known in msg, (known, msg)


def test_reported_examples(recordings, tmp_path):
    ea = read_events(recordings["text"])
    cases = [
        (lambda: read_events(recordings["rosbag1"], time_unit="s"), "time_unit", "rosbag1"),
        (lambda: read_events(recordings["raw"], columns="txyp"), "columns", "raw"),
        (lambda: read_events(recordings["text"], columns=5), "columns", "text"),
    ]
    for call, option, fmt in cases:
        with pytest.raises(ConfigError) as info:
            call()
        _check(info, option, io_open.READ_OPTIONS[fmt])
    wcases = [
        (lambda: write_events(tmp_path / "w.bag", ea, compression="gzip"), "compression", "rosbag1"),
        (lambda: write_events(tmp_path / "w.h5", ea, compression_level=99), "compression_level", "hdf5"),
        (lambda: write_events(tmp_path / "w.txt", ea, geometry="x"), "geometry", "text"),
    ]
    for call, option, _fmt in wcases:
        with pytest.raises(ConfigError) as info:
            call()
        assert option in str(info.value)
    assert not list(tmp_path.glob("w.*"))


def _accepts(opt, value) -> bool:
    return opt.check(value)


@pytest.mark.parametrize("fmt", ["text", "npy", "npz", "hdf5", "rosbag1", "rosbag2", "raw",
                                 "dat", "aedat4"])
def test_read_fuzz(recordings, fmt):
    if fmt == "aedat4":
        pytest.importorskip("aedat", reason="the AEDAT4 decoder (evslip[aedat4]) is not installed")
    rng = random.Random(15)
    accepted = io_open.READ_OPTIONS[fmt]
    names = sorted(set(accepted) | set(_BAD) | {"colour", "compression", "time_units"})
    tried = 0
    for option in names:
        values = list(_BAD.get(option, [])) + rng.sample(_JUNK, 4)
        for value in values:
            opt = accepted.get(option)
            if opt is not None and opt.check(value):
                continue  # an accepted value: not this test's business
            with pytest.raises(ConfigError) as info:
                read_events(recordings[fmt], **{option: value})
            _check(info, option, accepted)
            tried += 1
    assert tried > 20


@pytest.mark.parametrize("fmt,name", [("text", "w.txt"), ("npy", "w.npy"), ("npz", "w.npz"),
                                      ("hdf5", "w.h5"), ("rosbag1", "w.bag"),
                                      ("aedat4", "w.aedat4")])
def test_write_fuzz(tmp_path, fmt, name):
    rng = random.Random(11)
    ev, g = _events(), SensorGeometry(20, 10)
    accepted = io_open.WRITE_OPTIONS[fmt]
    names = sorted(set(accepted) | set(_BAD) - {"geometry"} | {"colour", "time_units"})
    for option in names:
        for value in list(_BAD.get(option, [])) + rng.sample(_JUNK, 3):
            opt = accepted.get(option)
            if opt is not None and opt.check(value):
                continue
            with pytest.raises(ConfigError) as info:
                write_events(tmp_path / name, ev, geometry=g, **{option: value})
            _check(info, option, accepted)
    for value in ("x", (20, 10), 3):
        with pytest.raises(ConfigError, match="geometry"):
            write_events(tmp_path / name, ev, geometry=value)
    assert not list(tmp_path.iterdir())


def _keywords(func) -> set[str]:
    params = inspect.signature(func).parameters
    return {n for n, p in params.items()
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)} - {"self", "path", "chunks"}


def test_declarations_match_the_signatures():
    """The declared options are exactly the keywords the readers and writers take."""
    from evslip.io.aedat import Aedat4Reader
    from evslip.io.aedat_writer import write_aedat4
    from evslip.io.hdf5 import Hdf5Reader, write_hdf5
    from evslip.io.numpy_io import NpyReader, NpzReader, write_npy, write_npz
    from evslip.io.prophesee import DatEventStream, RawEventStream
    from evslip.io.rosbag import BagEventStream
    from evslip.io.rosbag_writer import write_bag
    from evslip.io.text import TextReader, write_text
    readers = {"text": TextReader, "npy": NpyReader, "npz": NpzReader, "hdf5": Hdf5Reader,
               "aedat4": Aedat4Reader, "rosbag1": BagEventStream, "rosbag2": BagEventStream,
               "raw": RawEventStream, "dat": DatEventStream}
    for fmt, cls in readers.items():
        assert _keywords(cls) - {"chunk_size"} == set(io_open.READ_OPTIONS[fmt]), fmt
    writers = {"text": write_text, "npy": write_npy, "npz": write_npz, "hdf5": write_hdf5,
               "aedat4": write_aedat4}
    for fmt, func in writers.items():
        assert _keywords(func) - {"geometry"} == set(io_open.WRITE_OPTIONS[fmt]), fmt
    assert _keywords(write_bag) - {"geometry", "ros_version"} == set(io_open.WRITE_OPTIONS["rosbag1"])


def test_good_options_still_work(recordings, tmp_path):
    ea = read_events(recordings["text"], time_unit="s", columns="txyp", on_unsorted="drop",
                     geometry=SensorGeometry(240, 180))
    assert len(ea.events) == 30000
    write_events(tmp_path / "w.h5", ea, compression="lzf", compression_level=0)
    write_events(tmp_path / "w.txt", ea.events[:10], geometry=ea.geometry, time_unit="us",
                 sep=",", header=False)
    assert len(read_events(tmp_path / "w.h5").events) == 30000
    assert list(itertools.islice(read_events(tmp_path / "w.txt").events["t"], 1)) == \
        [ea.events["t"][0]]
