"""``evslip control``: force, JSON, no command, bad input, the surface figure."""

from __future__ import annotations

import json

import pytest

from evslip.cli.main import main
from evslip.control import make_paper_controller, spec_to_toml

from .control_oracle import gap_spec


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_force_plain_and_json(capsys):
    code, out, _ = run(capsys, "control", "--edge", "40", "--corner", "12")
    ref = make_paper_controller().decide(40.0, 12.0)
    assert code == 0 and out.strip() == f"{ref:.4f} %"
    code, out, _ = run(capsys, "control", "--edge", "40", "--corner", "12", "--json")
    assert code == 0 and json.loads(out) == {"force": ref, "clipped": False}


def test_ranges_change_the_force(capsys):
    code, out, _ = run(capsys, "control", "--edge", "40", "--corner", "12", "--edge-range",
                       "0:80", "--corner-range", "0:24", "--json")
    assert code == 0
    assert json.loads(out)["force"] == make_paper_controller((0, 80), (0, 24)).decide(40, 12)
    assert json.loads(out)["force"] == pytest.approx(50.0, abs=1e-9)   # both "M"


def test_config_file_and_no_command(capsys, tmp_path):
    spec = gap_spec()
    text = spec_to_toml(spec).replace("[inputs.a]", "[inputs.edge]").replace(
        "[inputs.a.sets]", "[inputs.edge.sets]").replace("[inputs.b", "[inputs.corner").replace(
        '"a is', '"edge is').replace(" b is", " corner is")
    path = tmp_path / "gaps.toml"
    path.write_text(text, encoding="utf-8")
    code, out, _ = run(capsys, "control", "--edge", "5", "--corner", "5", "--config",
                       str(path), "--json")
    assert code == 0 and json.loads(out) == {"force": None, "reason": "no rule fires",
                                             "clipped": False}
    code, out, _ = run(capsys, "control", "--edge", "5", "--corner", "5", "--config", str(path))
    assert code == 0 and "no command" in out
    code, out, _ = run(capsys, "control", "--edge", "1", "--corner", "2", "--config",
                       str(path), "--json")
    assert code == 0 and json.loads(out)["force"] is not None
    # a config whose inputs are not edge/corner is refused
    other = tmp_path / "other.toml"
    other.write_text(spec_to_toml(spec), encoding="utf-8")
    code, _, err = run(capsys, "control", "--edge", "1", "--corner", "2", "--config", str(other))
    assert code == 2 and "'edge' and 'corner'" in err


@pytest.mark.parametrize("args,message", [
    (["--edge", "nan", "--corner", "3"], "finite"),
    (["--edge", "1", "--corner", "inf"], "finite"),
    (["--edge", "1"], "--edge and --corner"),
    (["--edge", "1", "--corner", "2", "--edge-range", "9:3"], "MIN < MAX"),
    (["--edge", "1", "--corner", "2", "--corner-range", "abc"], "MIN:MAX"),
    (["--edge", "1", "--corner", "2", "--config", "x.toml", "--edge-range", "0:5"], "preset"),
])
def test_bad_input_is_an_error_not_a_traceback(capsys, args, message):
    code, _, err = run(capsys, "control", *args)
    assert code == 2 and err.startswith("error: ") and message in err


def test_bad_config_file_names_the_line(capsys, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n[inputs.edge]\nrange = [3, 1]\n', encoding="utf-8")
    code, _, err = run(capsys, "control", "--edge", "1", "--corner", "2", "--config", str(path))
    assert code == 2 and f"{path}:3: inputs.edge.range" in err


def test_surface_figure(capsys, tmp_path):
    out_png = tmp_path / "surface.png"
    code, out, _ = run(capsys, "control", "--surface", str(out_png))
    assert code == 0 and "wrote" in out
    data = out_png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
