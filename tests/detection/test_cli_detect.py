"""``evslip detect`` on real DAVIS data and on a synthetic bag with F/T; bad input exits with 2."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from detection.synthetic import MarkerRecording, make_recording
from evslip.cli.main import main

SHAPES = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "davis240c" / \
    "shapes_translation" / "events.txt"


@pytest.fixture(scope="module")
def shapes() -> Path:
    if not SHAPES.is_file():
        pytest.skip(f"real recordings not available: {SHAPES} is absent "
                    "(clone the project beside ../shared)")
    return SHAPES


def test_detect_shapes_translation_writes_result_windows_and_plot(shapes, tmp_path, capsys):
    out, win, fig = tmp_path / "r.json", tmp_path / "w.csv", tmp_path / "f.png"
    code = main(["detect", str(shapes), "--approach", "feature", "--sampling-s", "0:0.005",
                 "--out", str(out), "--windows", str(win), "--plot", str(fig)])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["approach"] == "feature" and doc["window_us"] == 500
    assert set(doc["thresholds"]) >= {"raw", "edge", "corner"}
    assert doc["thresholds"]["raw"] > 0 and doc["sampling"]["n_windows"] == 10
    t_first = 51_980_787  # first event of the file, 51.980787000 s
    assert doc["t_start_us"] == t_first and doc["sampling"]["start_us"] == t_first
    assert doc["episodes"], "the shapes move throughout: the feature approach sees it"
    for ep in doc["episodes"]:
        assert {"start_us", "end_us", "incipient"} <= set(ep)
        assert set(ep["incipient"]) == {"raw", "edge", "corner"}
        assert t_first + 5_000 <= ep["start_us"] < ep["end_us"] <= t_first + 46_055
    rows = list(csv.DictReader(win.open()))
    assert len(rows) == doc["n_windows"] == 92  # 46.055 ms: 92 complete windows of 500 us
    assert sum(int(r["raw"]) for r in rows) <= 30_000
    assert sum(int(r["slip"]) for r in rows) == doc["n_slip_windows"]
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:4] == b"\x89PNG"


def test_detect_bag_with_ft_classifies_the_trial(tmp_path, capsys):
    from evslip.io.rosbag_writer import write_bag

    cfg = MarkerRecording()
    ea = make_recording(cfg)
    rng = np.random.default_rng(5)
    t = np.arange(cfg.t0_us, cfg.t0_us + cfg.duration_us, 1_000, dtype=np.int64)  # 1 kHz F/T
    wrench = np.zeros(t.size, dtype=[("t", "i8"), ("fx", "f8"), ("fy", "f8"), ("fz", "f8"),
                                     ("tx", "f8"), ("ty", "f8"), ("tz", "f8")])
    wrench["t"] = t
    wrench["fy"] = 0.8 + 0.005 * rng.standard_normal(t.size)
    wrench["fy"][t >= cfg.t0_us + cfg.onset_us + 2_000] += 0.4  # load felt 2 ms after the onset
    wrench["fz"] = 5.0
    bag = tmp_path / "trial.bag"
    write_bag(bag, ea.events, ea.geometry, wrench=wrench, wrench_topic="/ft")
    out, fig = tmp_path / "r.json", tmp_path / "f.png"
    code = main(["detect", str(bag), "--approach", "baseline", "--sampling-s", "0:0.1",
                 "--ft-topic", "/ft", "--out", str(out), "--plot", str(fig)])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["ft"]["onsets_us"] == [cfg.t0_us + cfg.onset_us + 2_000]
    assert doc["trial"]["label"] == "TP" and doc["trial"]["latency_us"] == -2_000
    assert fig.stat().st_size > 10_000
    capsys.readouterr()
    # Without --ft-topic the bag's only WrenchStamped topic is used.
    assert main(["detect", str(bag), "--approach", "baseline", "--sampling-s", "0:0.1",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["trial"]["label"] == "TP"
    # A topic that is not there is an error naming it.
    assert main(["detect", str(bag), "--approach", "baseline", "--sampling-s", "0:0.1",
                 "--ft-topic", "/wrench"]) == 2
    assert "/wrench" in capsys.readouterr().err


@pytest.mark.parametrize("args,message", [
    (["--sampling-s", "0:0.05"], "ends after the recording"),
    (["--sampling-s", "0.03:0.01"], "not an interval"),
    (["--sampling-s", "zero:1"], "START:END"),
    (["--sampling-s", "0:0.001"], "2 complete window"),
    (["--sampling-s", "0:0.005", "--window-us", "500", "--step-us", "300"], "must divide"),
    (["--sampling-s", "0:0.005", "--window-us", "0"], "not in the range"),
    (["--sampling-s", "0:0.005", "--ft-topic", "/ft"], "needs a ROS bag"),
    (["--sampling-s", "0:0.005", "--sbias", "-1"], "sbias"),
    (["--sampling-s", "0:0.005", "--preset", "nope"], "preset"),
])
def test_bad_input_exits_2_with_a_clear_message(shapes, capsys, args, message):
    approach = "feature" if "--preset" in args else "baseline"
    code = main(["detect", str(shapes), "--approach", approach, *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_missing_input_and_unknown_approach_exit_2(tmp_path, capsys):
    assert main(["detect", str(tmp_path / "none.txt"), "--approach", "baseline",
                 "--sampling-s", "0:1"]) == 2
    assert main(["detect", str(SHAPES), "--approach", "psychic", "--sampling-s", "0:1"]) == 2


def test_on_unsorted_and_sensor_size_options(shapes, tmp_path, capsys):
    from evslip.io import read_events

    events = read_events(shapes).events[:6000]
    shuffled = events.copy()
    i = int(np.flatnonzero(np.diff(events["t"]) > 0)[10])  # two events with different times
    shuffled[[i, i + 1]] = shuffled[[i + 1, i]]
    src = tmp_path / "unsorted.npy"
    np.save(src, shuffled, allow_pickle=False)
    args = ["--approach", "baseline", "--sampling-s", "0:0.003", "--json"]
    assert main(["detect", str(src), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--on-unsorted drop" in err and "Traceback" not in err

    assert main(["detect", str(src), *args, "--on-unsorted", "drop"]) == 0
    captured = capsys.readouterr()
    assert "dropped 1 unsorted events" in captured.err
    assert json.loads(captured.out)["n_events"] == len(events) - 1

    wide = events.copy()
    wide["x"][7] = 300
    src = tmp_path / "wide.npy"
    np.save(src, wide, allow_pickle=False)
    assert main(["detect", str(src), *args]) == 0  # read as 346x260 by the size policy
    capsys.readouterr()
    assert main(["detect", str(src), *args, "--width", "240", "--height", "180"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "outside the 240x180 sensor" in err
    assert main(["detect", str(src), *args, "--height", "180"]) == 2
    assert "--width and --height go together" in capsys.readouterr().err


@pytest.mark.parametrize("detector", ["fast", "arcstar"])
def test_feature_approach_with_a_detector_without_edges_is_one_error_line(shapes, capsys,
                                                                          detector):
    code = main(["detect", str(shapes), "--approach", "feature", "--detector", detector,
                 "--sampling-s", "0:0.005"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ") and "labels no edges" in err and "Traceback" not in err


def test_old_sampling_spelling_still_works_and_warns_once(shapes, capsys):
    """``--sampling`` is the deprecated spelling of ``--sampling-s`` (issue 15 item 13): same
    result, one warning line; both at once, or neither, is one error line."""
    base = ["detect", str(shapes), "--approach", "baseline", "--json"]
    assert main([*base, "--sampling-s", "0:0.005"]) == 0
    new = capsys.readouterr()
    assert main([*base, "--sampling", "0:0.005"]) == 0
    old = capsys.readouterr()
    assert json.loads(old.out) == json.loads(new.out)
    assert "warning:" not in new.err
    lines = [line for line in old.err.splitlines() if line.startswith("warning:")]
    assert len(lines) == 1 and "--sampling is deprecated" in lines[0] and "--sampling-s" in lines[0]
    assert main([*base, "--sampling", "0:0.005", "--sampling-s", "0:0.005"]) == 2
    assert "give --sampling-s only" in capsys.readouterr().err
    assert main(base) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--sampling-s" in err and "Traceback" not in err
