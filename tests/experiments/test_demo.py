"""`evslip demo`: a closed-loop trial on the simulator and a user's recording."""

from __future__ import annotations

import json

from click.testing import CliRunner

from evslip.cli.main import cli


def test_demo_closed_loop_short_scenario(tmp_path):
    out = tmp_path / "demo"
    result = CliRunner().invoke(cli, ["demo", "--scenario", "lift-slip", "--seed", "1",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "per phase" in result.output and "lift" in result.output
    summary = json.loads((out / "summary.json").read_text())
    # Lifting with 3 % grip slips; the controller must have raised the force.
    assert summary["n_control"] >= 1
    assert max(c["force_pct"] for c in summary["commands"]) > 3.0
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "Per task phase" in html


def test_demo_on_a_recording(tmp_path, shared_data):
    path = shared_data / "davis240c" / "shapes_translation" / "events.txt"
    out = tmp_path / "rec"
    result = CliRunner().invoke(cli, ["demo", "--input", str(path), "--sampling-s", "0.01",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "slip episodes" in result.output
    assert (out / "report.html").is_file() and (out / "task.png").is_file()


def test_demo_rejects_a_bad_sampling_interval(tmp_path, shared_data):
    path = shared_data / "davis240c" / "shapes_translation" / "events.txt"
    result = CliRunner().invoke(cli, ["demo", "--input", str(path), "--sampling-s", "-1",
                                      "--out", str(tmp_path)])
    assert result.exit_code == 2 and "error" in result.output.lower()
