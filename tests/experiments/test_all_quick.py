"""`evslip experiment all --trials 1 --quick`: every experiment end to end (the CI smoke run),
and the reports it writes: tables beside the paper's published numbers, verdicts, figures."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from evslip.cli.main import cli
from evslip.experiments.protocols import ALL


@pytest.fixture(scope="module")
def all_quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    result = CliRunner().invoke(cli, ["experiment", "all", "--trials", "1", "--quick",
                                      "--no-progress", "--out", str(out)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    return out, result.output


def test_every_experiment_writes_its_results(all_quick):
    out, output = all_quick
    for name in ALL:
        d = out / name
        res = json.loads((d / "results.json").read_text())
        assert res["experiment"] == name and res["n_failed"] == 0
        assert res["environment"]["numpy"] and res["environment"]["python"]
        assert res["config"]["quick"] is True and res["config"]["seed"] == 0
        assert all(t["seed"] for t in res["trials"])
        assert (d / "report.html").is_file() and (d / "trials.csv").is_file()
        assert list(d.glob("*.png")), name
        assert res["claims"], name
        assert f"{name}: " in output
    assert (out / "report.html").is_file()


def test_report_holds_the_papers_numbers(all_quick):
    out, _ = all_quick
    html = (out / "accuracy" / "report.html").read_text()
    for number in ("80", "20", "98", "2"):
        assert f"<td>{number}</td>" in html
    assert "class=\"agree\"" in html or "class=\"differ\"" in html
    assert "data:image/png;base64," in html
    sup = (out / "suppression" / "report.html").read_text()
    for number in ("3.6", "1.4", "1.8", "2.1", "1.7", "3.4", "1.2", "3.7", "2.7"):
        assert f"<td>{number}</td>" in sup
    assert "43 / 63 / 72" in sup and "17 / 33 / 37 / 62" in sup
    noise = (out / "noise-levels" / "report.html").read_text()
    assert "10 % and 50 % chance of detecting false slip for set point 1" in noise
    res = json.loads((out / "suppression" / "results.json").read_text())
    for trial in res["trials"]:
        q = trial["qsm"]
        assert q["qsm_mm"] is None or abs(q["qsm_mm"] - q["qsm_px"] * q["mm_per_pixel"]) < 1e-9
        assert trial["n_control"] == sum(c["reason"] != "grasp" for c in trial["commands"])
    combined = (out / "report.html").read_text()
    assert all(f"<h2>{json.loads((out / n / 'results.json').read_text())['title']}" in combined
               for n in ("accuracy", "suppression"))


def test_protocols_follow_the_paper(all_quick):
    """Issue 14: the load tests are judged from the stationed hold (the whole task apart), and
    the detectors are compared like for like."""
    out, _ = all_quick
    for name in ("accuracy", "accuracy-noise"):
        res = json.loads((out / name / "results.json").read_text())
        for trial in res["trials"]:
            truth = trial["truth"]
            assert truth["judge_from_phase"] == "stationed"
            stationed = [p for p in truth["phases"] if p["name"] == "stationed"][0]
            assert truth["judged_from_us"] == stationed["start_us"] > truth["sampling_us"][1]
            for v in trial["variants"].values():
                assert v["judged_from_us"] == stationed["start_us"]
                assert v["whole_task"]["judged_from_us"] == truth["sampling_us"][1]
                assert all(s >= stationed["start_us"] for s in v["episode_starts_us"])
        ids = [t["id"] for t in res["tables"]]
        assert ids == ["confusion", "outcomes", "whole_task"]
        whole = res["tables"][2]
        assert "Not the paper's protocol" in whole["caption"]
    det = json.loads((out / "detectors" / "results.json").read_text())
    assert [t["id"] for t in det["tables"]] == ["false_slips_corners", "false_slips_edges_corners"]
    rows = {r[0] for t in det["tables"] for r in t["rows"]}
    assert rows == {f"{d} {w} ms" for d in ("harris", "fast", "arcstar") for w in ("0.5", "10")}
    keys = set(det["trials"][0]["variants"])
    assert "feature-fast-500us" not in keys  # the combination that could never fire
    assert {"corner-fast-500us", "feature-fast-edges_harris-500us",
            "feature-harris-edges_harris-10000us"} <= keys
