"""``evslip info`` and ``evslip convert`` through the real entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.io import read_events

INFO_KEYS = {"events", "on", "off", "t_start_us", "t_end_us", "duration_us", "rate_eps",
             "width", "height", "format"}


@pytest.fixture
def recording(shared_data):
    return shared_data / "davis240c" / "shapes_rotation" / "events.txt"


def test_info_json(recording, capsys):
    assert main(["info", str(recording), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert INFO_KEYS <= set(info)
    ea = read_events(recording)
    assert info["events"] == 30000 == info["on"] + info["off"]
    assert info["on"] == ea.num_on
    assert (info["t_start_us"], info["t_end_us"]) == (ea.t_start_us, ea.t_end_us)
    assert info["duration_us"] == ea.duration_us
    assert info["rate_eps"] == pytest.approx(30000 / (ea.duration_us * 1e-6))
    assert (info["width"], info["height"], info["format"]) == (240, 180, "text")


def test_info_text(recording, capsys):
    assert main(["info", str(recording)]) == 0
    out = capsys.readouterr().out
    assert "30,000" in out and "240 x 180" in out and "M events/s" in out


def test_convert_then_info(recording, tmp_path, capsys):
    for target in ("e.h5", "e.npy", "e.npz", "e.csv"):
        assert main(["convert", str(recording), str(tmp_path / target), "--chunk-size", "777"]) == 0
        np.testing.assert_array_equal(read_events(tmp_path / target).events,
                                      read_events(recording).events)
    assert "wrote 30,000 events" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "e.h5"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "hdf5"


@pytest.mark.parametrize("argv_tail,match", [
    (["info", "{bad}"], "line 2"),
    (["info", "{missing}"], "No such file"),
    (["info", "{good}", "--topic", "/dvs/events"], "--topic applies to ROS bags"),
    (["convert", "{good}", "{out}/x.unknown"], "cannot tell which format"),
    (["convert", "{bad}", "{out}/x.h5"], "line 2"),
    (["convert", "{good}", "{good}"], "is the input file"),
])
def test_bad_input_exits_2_without_traceback(tmp_path, capsys, argv_tail, match):
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3 1\n0 2 3 1\n")
    good = tmp_path / "good.txt"
    good.write_text("1 2 3 1\n2 2 3 1\n")
    names = {"bad": bad, "missing": tmp_path / "missing.txt", "good": good, "out": tmp_path}
    argv = [a.format(**names) for a in argv_tail]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and match in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.h5").exists()


def _unsorted_npy(path):
    from evslip.core import make_events

    ev = make_events(np.array([1, 5, 3, 7, 7]), np.array([1, 2, 3, 4, 5]), np.array([1, 1, 1, 1, 1]),
                     np.array([1, 0, 1, 0, 1]))
    np.save(path, ev, allow_pickle=False)
    return ev[[0, 1, 3, 4]]  # what "drop" keeps: the event at t=3 is older than t=5


def test_unsorted_input_is_an_error_naming_the_cli_option(tmp_path, capsys):
    src = tmp_path / "u.npy"
    _unsorted_npy(src)
    for argv in (["info", str(src)], ["convert", str(src), str(tmp_path / "o.h5")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "not sorted" in err and "--on-unsorted drop" in err
        assert "Traceback" not in err
    assert not (tmp_path / "o.h5").exists()


def test_on_unsorted_drop_keeps_the_sorted_events(tmp_path, capsys):
    src = tmp_path / "u.npy"
    kept = _unsorted_npy(src)
    assert main(["info", str(src), "--on-unsorted", "drop", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["events"], info["dropped"], info["t_start_us"], info["t_end_us"]) == (4, 1, 1, 7)
    assert main(["info", str(src), "--on-unsorted", "drop"]) == 0
    assert "dropped     1 unsorted events" in capsys.readouterr().out
    assert main(["convert", str(src), str(tmp_path / "o.h5"), "--on-unsorted", "drop"]) == 0
    assert "wrote 4 events" in capsys.readouterr().err
    np.testing.assert_array_equal(read_events(tmp_path / "o.h5").events, kept)
    assert main(["info", str(src), "--on-unsorted", "sort"]) == 2  # click rejects other values


def test_info_width_height_pin_the_sensor(tmp_path, capsys):
    src = tmp_path / "w.txt"
    src.write_text("1 300 3 1\n2 2 3 1\n")
    assert main(["info", str(src), "--json"]) == 0  # policy: smallest standard sensor holding x=300
    assert json.loads(capsys.readouterr().out)["width"] == 346
    assert main(["info", str(src), "--width", "400", "--height", "300", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["width"], info["height"]) == (400, 300)
    for tail, match in ((["--width", "240", "--height", "180"], "outside the 240x180 sensor"),
                        (["--width", "240"], "--width and --height go together"),
                        (["--height", "180"], "--width and --height go together")):
        assert main(["info", str(src), *tail]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and match in err and "Traceback" not in err


def test_convert_to_hdf5_in_a_missing_folder_names_the_output(tmp_path, capsys):
    src = tmp_path / "ok.txt"
    src.write_text("1 2 3 1\n2 2 3 1\n")
    dst = tmp_path / "nonexist" / "out.h5"
    assert main(["convert", str(src), str(dst)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: cannot create {dst}: No such file or directory")
    assert ".part" not in err and "Traceback" not in err


# ---------------------------------------------------------------- issue 15 through the CLI
def _evslip_h5(path, **columns):
    import h5py

    cols = {"t": np.array([1, 2, 3], np.int64), "x": np.array([1, 2, 3], np.uint16),
            "y": np.array([1, 2, 3], np.uint16), "p": np.array([1, 0, 1], np.int8)}
    cols.update(columns)
    with h5py.File(path, "w") as h:
        h.attrs.update(format="evslip-events", version=1, width=240, height=180)
        g = h.create_group("events")
        for r, c in cols.items():
            g[r] = c
    return path


def _one_error_line(err: str, match: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], err
    assert "Traceback" not in err


@pytest.mark.parametrize("make,match", [
    (lambda p: _evslip_h5(p, x=np.array([1, 65636, 3], np.int64)),
     "dataset /events/x: event 1: x=65636 is not an integer in 0..65535"),
    (lambda p: _evslip_h5(p, t=np.array([1.0, 2.5, 3.0])),
     "dataset /events/t: event 1: t=2.5 is not an integral number of microseconds"),
    (lambda p: _evslip_h5(p, p=np.array([1, 257, 1], np.int64)),
     "dataset /events/p: event 1: polarity 257"),
    (lambda p: _evslip_h5(p, t=np.array([b"1", b"2", b"3"])),
     "dataset /events/t has dtype |S1 (byte string)"),
    (lambda p: _evslip_h5(p, t=np.zeros(3, dtype=[("a", "<i8"), ("b", "<i8")])),
     "dataset /events/t has dtype"),
], ids=["x-wrapped", "t-fraction", "p-257", "t-string", "t-compound"])
def test_info_and_convert_refuse_hdf5_values_a_cast_would_change(tmp_path, capsys, make, match):
    src = make(tmp_path / "bad.h5")
    for argv in (["info", str(src)], ["convert", str(src), str(tmp_path / "out.npy")]):
        assert main(argv) == 2
        _one_error_line(capsys.readouterr().err, match)
    assert not (tmp_path / "out.npy").exists()


def test_coordinate_65535_through_the_cli(tmp_path, capsys):
    src = tmp_path / "edge.txt"
    src.write_text("1 65535 2 1\n2 3 4 0\n")
    assert main(["info", str(src), "--json"]) == 0  # was a ValueError traceback
    info = json.loads(capsys.readouterr().out)
    assert (info["width"], info["height"]) == (65536, 5)
    assert main(["info", str(src), "--width", "65536", "--height", "180", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["width"] == 65536
    assert main(["info", str(src), "--width", "65535", "--height", "180"]) == 2
    _one_error_line(capsys.readouterr().err, "outside the 65535x180 sensor")
    assert main(["convert", str(src), str(tmp_path / "edge.h5")]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "edge.h5"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["width"] == 65536


def test_text_times_through_the_cli(tmp_path, capsys):
    src = tmp_path / "t.txt"
    src.write_text("49.007117999 1 2 1\n9223372036854.775807 3 4 0\n")
    assert main(["info", str(src), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["t_start_us"], info["t_end_us"]) == (49007118, 2**63 - 1)
    src.write_text("1 1 2 1\n9223372036854775808 3 4 0\n")  # was read as ...800
    assert main(["info", str(src)]) == 2
    _one_error_line(capsys.readouterr().err, "line 2: the timestamp does not fit int64")
    src.write_text("1 1 2 1\n#" + "x" * 5000 + "\n2 3 4 0\n")  # was accepted
    assert main(["convert", str(src), str(tmp_path / "o.npy")]) == 2
    _one_error_line(capsys.readouterr().err, "line 2: a line longer than 4096 bytes")
    assert not (tmp_path / "o.npy").exists()


def test_a_refused_hdf5_in_a_real_process_is_one_line(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    src = _evslip_h5(tmp_path / "bad.h5", x=np.array([1.0, np.nan, 3.0]))
    exe = Path(sys.executable).with_name("evslip")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "evslip"]
    run = subprocess.run([*cmd, "info", str(src)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    _one_error_line(run.stderr, "dataset /events/x: event 1: x=nan is not an integer")
