"""What a user needs to be told (issue 14 item 7): a sampling interval that was not quiet
(detect, run) and a controller input clipped to its universe (control)."""

from __future__ import annotations

import json

import pytest

from detection.synthetic import noise_recording
from evslip.cli.main import main
from evslip.io import write_events


def _recording(path, burst_at_us=None, seed=0):
    write_events(path, noise_recording(burst_at_us=burst_at_us, seed=seed))
    return path


@pytest.mark.parametrize("burst", [None, 400_100])
def test_detect_warns_on_stderr_and_in_its_json(tmp_path, capsys, burst):
    rec = _recording(tmp_path / "rec.npy", burst)
    out = tmp_path / "result.json"
    assert main(["detect", str(rec), "--approach", "baseline", "--sampling-s", "0:1",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    doc = json.loads(out.read_text())
    if burst is None:
        assert "warning:" not in err and doc["warnings"] == [] and doc["sampling"]["quiet"]
    else:
        assert err.count("warning: ") == 2 and "burst" in err
        assert len(doc["warnings"]) == 2 and doc["sampling"]["quiet"] is False


def test_run_warns_at_the_end_of_sampling(tmp_path, capsys):
    rec = _recording(tmp_path / "rec.npy", 400_100)
    assert main(["run", str(rec), "--approach", "baseline", "--sampling-s", "1",
                 "--grasp-s", "0", "--quiet", "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert len(doc["sampling_warnings"]) == 1 and "burst" in doc["sampling_warnings"][0]
    assert "warning: the sampling interval holds a burst" in captured.err


@pytest.mark.parametrize("edge,corner,clipped", [(40, 10, []), (500, 10, ["edge"]),
                                                 (500, 90, ["edge", "corner"])])
def test_control_reports_clipped_inputs(capsys, edge, corner, clipped):
    assert main(["control", "--edge", str(edge), "--corner", str(corner), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["clipped"] is bool(clipped)
    assert doc.get("clipped_inputs", []) == clipped
    assert main(["control", "--edge", str(edge), "--corner", str(corner)]) == 0
    err = capsys.readouterr().err
    assert err.count("was clipped") == len(clipped)


def test_experiment_makes_its_output_folder(tmp_path, monkeypatch):
    """The README's `--out results/` on a fresh clone: the folder does not exist yet (the
    checks before any trial refused `all` there: "cannot create results/report.html")."""
    from click.testing import CliRunner

    from evslip.cli.main import cli

    out = tmp_path / "new" / "results"
    r = CliRunner().invoke(cli, ["experiment", "detectors", "--trials", "1", "--quick",
                                 "--quiet", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "detectors" / "results.json").is_file()
    # `all` passes the same checks (the run itself is the quick smoke test's job)
    import evslip.experiments.protocols as protocols

    class Reached(Exception):
        pass

    def reached(*args, **kwargs):
        raise Reached  # only once every output check has passed

    monkeypatch.setattr(protocols, "run_experiment", reached)
    r = CliRunner().invoke(cli, ["experiment", "all", "--quiet", "--out", str(tmp_path / "x")])
    assert isinstance(r.exception, Reached), r.output
