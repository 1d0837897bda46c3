"""Issue 15 item 15: printed times are seconds from the first event, whose absolute time is
printed once ("times from the first event at t0 = ... us"); JSON keeps absolute microseconds.
Item 12: ``run --json`` is strict JSON (a missing figure is null, never a bare NaN)."""

from __future__ import annotations

import json
import re

import pytest

from detection.synthetic import MarkerRecording, make_recording, noise_recording
from evslip.cli.cmd_run import json_safe
from evslip.cli.main import main
from evslip.io import write_events

ORIGIN = re.compile(r"times from the first event at t0 = (\d+) us")


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def test_detect_prints_the_origin_and_times_from_it(tmp_path, capsys):
    cfg = MarkerRecording(t0_us=7_000_000)
    ea = make_recording(cfg)
    rec = tmp_path / "rec.npy"
    write_events(rec, ea)
    assert main(["detect", str(rec), "--approach", "baseline", "--sampling-s", "0:0.1"]) == 0
    out = capsys.readouterr().out
    m = ORIGIN.findall(out)
    assert m == [str(int(ea.events["t"][0]))], out  # stated once
    assert main(["detect", str(rec), "--approach", "baseline", "--sampling-s", "0:0.1",
                 "--json"]) == 0
    doc = _strict(capsys.readouterr().out)
    assert doc["origin_us"] == int(m[0]) and doc["episodes"]
    printed = [float(s) for s in re.findall(r"^  (\d+\.\d+) s  ", out, flags=re.M)]
    assert printed == pytest.approx([(e["start_us"] - doc["origin_us"]) * 1e-6
                                     for e in doc["episodes"][:10]], abs=1e-6)
    assert all(e["start_us"] > cfg.t0_us for e in doc["episodes"])  # JSON: absolute us
    assert all(p < 1.0 for p in printed)  # printed: from the first event, not absolute


def test_demo_input_prints_the_origin(tmp_path, shared_data):
    from click.testing import CliRunner

    from evslip.cli.main import cli

    path = shared_data / "davis240c" / "shapes_translation" / "events.txt"
    r = CliRunner().invoke(cli, ["demo", "--input", str(path), "--sampling-s", "0.01",
                                 "--out", str(tmp_path / "d")])
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert ORIGIN.findall(r.output) == ["51980787"], r.output  # first event, 51.980787 s
    starts = [float(v) for v in re.findall(r"^│\s+\d+\s+│\s+(\d+\.\d+)\s+│", r.output, re.M)]
    assert starts and all(0.0 <= v < 0.05 for v in starts), r.output  # 46 ms recording
    assert "t0 = 51980787 us" in (tmp_path / "d" / "report.html").read_text()


def test_run_json_is_strict_json(tmp_path, capsys):
    rec = tmp_path / "rec.npy"
    write_events(rec, noise_recording())
    assert main(["run", str(rec), "--approach", "baseline", "--sampling-s", "1",
                 "--grasp-s", "0", "--quiet", "--json"]) == 0
    out = capsys.readouterr().out
    assert "NaN" not in out and "Infinity" not in out
    doc = _strict(out)
    assert doc["latency"]["latency"]["n"] == 0 and doc["latency"]["latency"]["p50_us"] is None


def test_json_safe():
    import numpy as np

    doc = json_safe({"a": float("nan"), "b": [np.float64("inf"), -np.inf, 1.5, np.int64(3)],
                     "c": (np.float32("nan"), True, None, "x"), "d": np.array([1.0, np.nan]),
                     "e": object})
    text = json.dumps(doc, allow_nan=False)
    assert _strict(text) == {"a": None, "b": [None, None, 1.5, 3], "c": [None, True, None, "x"],
                             "d": [1.0, None], "e": str(object)}
