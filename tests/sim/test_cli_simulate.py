"""``evslip simulate``: the files it writes, and slip detection on them (issue 6 Evidence)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")

from evslip.cli.main import main  # noqa: E402


@pytest.fixture(scope="module")
def load_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "load"
    code = main(["simulate", "load", "--seed", "1", "--out", str(out), "--quiet"])
    assert code == 0
    return out


def test_simulate_writes_every_file(load_run):
    names = sorted(p.name for p in load_run.iterdir())
    assert names == ["events.h5", "preview.png", "run.bag", "truth.json", "truth.npz"]
    truth = json.loads((load_run / "truth.json").read_text())
    assert truth["scenario"] == "load" and truth["seed"] == 1
    assert truth["phases"][0]["name"] == "sampling"
    assert len(truth["slip_onsets_us"]) >= 1
    assert truth["slip_onsets_us"][-1] >= truth["drop_us"]
    from evslip.io import read_events

    ev = read_events(load_run / "events.h5")
    assert len(ev) == truth["events"] and (ev.geometry.width, ev.geometry.height) == (240, 180)
    from evslip.io.rosbag import list_topics, read_wrench

    topics = {t["name"]: t for t in list_topics(load_run / "run.bag")}
    assert topics["/dvs/events"]["type"].replace("/msg/", "/") == "dvs_msgs/EventArray"
    assert topics["/ft"]["type"].replace("/msg/", "/") == "geometry_msgs/WrenchStamped"
    bag_events = read_events(load_run / "run.bag")
    assert bag_events.events.tobytes() == ev.events.tobytes()
    wrench = read_wrench(load_run / "run.bag", "/ft")
    assert len(wrench) == 6001 and abs(np.median(wrench["fz"]) - 5.0) < 0.1
    rows = np.load(load_run / "truth.npz")["truth"]
    assert rows["t"][-1] == 6_000_000
    assert (load_run / "preview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_detect_finds_the_simulated_slip_near_the_truth_onset(load_run):
    from evslip.detection.pipeline import detect
    from evslip.io import read_events

    truth = json.loads((load_run / "truth.json").read_text())
    onset = [t for t in truth["slip_onsets_us"] if t >= truth["drop_us"]][0]
    ev = read_events(load_run / "events.h5")
    result = detect(ev, approach="feature", sampling=(0.05, 0.95)).to_json()
    starts = [ep["start_us"] for ep in result["episodes"]]
    assert starts, "no slip detected"
    from evslip.detection.metrics import Tolerance

    # No false slip before the true one (grasp, lift and hold are slip-free) ...
    assert starts[0] >= onset - Tolerance().before_us, (starts, onset)
    # ... and the first episode within a few 500 us windows of the true onset.
    assert abs(starts[0] - onset) <= 8 * 500, (starts[0], onset)


def test_simulate_rejects_bad_input(tmp_path, capsys):
    assert main(["simulate", "load", "--duration", "-1", "--out", str(tmp_path / "x")]) == 2
    assert "error:" in capsys.readouterr().err


def test_sampling_option_shortens_the_quiet_stage(tmp_path):
    out = tmp_path / "short"
    code = main(["simulate", "lift-slip", "--seed", "3", "--sampling", "0.25", "--duration",
                 "0.3", "--no-bag", "--out", str(out), "--quiet"])
    assert code == 0
    truth = json.loads((out / "truth.json").read_text())
    phases = {p["name"]: p for p in truth["phases"]}
    assert phases["sampling"] == {"name": "sampling", "start_us": 0, "end_us": 250_000}
    assert phases["grasp"]["start_us"] == 250_000


@pytest.mark.parametrize("args", [["--sampling", "-1"], ["--sampling", "99"]])
def test_bad_sampling_is_a_clear_error(tmp_path, capsys, args):
    code = main(["simulate", "lift-slip", *args, "--out", str(tmp_path / "x"), "--quiet"])
    assert code == 2
    assert "sampling" in capsys.readouterr().err
