"""TOML controllers: the shipped paper file, round trips, and line-numbered validation errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from evslip.control import (
    FuzzyController,
    load_controller,
    load_spec,
    make_paper_controller,
    paper_controller_path,
    paper_spec,
    parse_spec,
    spec_to_toml,
)
from evslip.control.config import KeyLocator
from evslip.errors import ConfigError

from .control_oracle import gap_spec, second_spec

PAPER_TEXT = paper_controller_path().read_text(encoding="utf-8")


def test_shipped_file_is_the_paper_preset():
    assert paper_controller_path().name == "paper_controller.toml"
    assert load_spec(paper_controller_path()) == paper_spec()
    assert spec_to_toml(paper_spec()).split("name =", 1)[1] == PAPER_TEXT.split("name =", 1)[1]
    ctl = load_controller(paper_controller_path())
    ref = make_paper_controller()
    rows = np.random.default_rng(1).uniform(0, 100, (50, 2))
    assert np.array_equal(ctl.decide_batch(rows), ref.decide_batch(rows))


@pytest.mark.parametrize("make", [second_spec, gap_spec,
                                  lambda: second_spec("discrete-centroid")])
def test_round_trip(make, tmp_path):
    spec = make()
    path = tmp_path / "c.toml"
    path.write_text(spec_to_toml(spec), encoding="utf-8")
    assert load_spec(path) == spec
    ctl = load_controller(path)
    assert isinstance(ctl, FuzzyController) and ctl.input_names == spec.input_names


def line_of(text: str, needle: str, nth: int = 0) -> int:
    lines = [i for i, line in enumerate(text.splitlines(), 1) if needle in line]
    return lines[nth]


def edit(old: str, new: str, count: int = 1) -> str:
    assert old in PAPER_TEXT, old
    return PAPER_TEXT.replace(old, new, count)


# (modified text, marker to find the expected line, nth occurrence, expected message part)
CASES = [
    (edit('range = [0.0, 100.0]', 'range = [100.0, 0.0]'), "range = [100.0, 0.0]", 0,
     "inputs.edge.range: needs low < high"),
    (edit('range = [0.0, 30.0]', 'range = [0.0]'), "range = [0.0]", 0, "must be [low, high]"),
    (edit('range = [0.0, 30.0]', 'range = [0.0, "x"]'), 'range = [0.0, "x"]', 0,
     "must be a number"),
    (edit('points = 1001', 'points = 1', 1), "points = 1\n", 0, "integer in 2.."),
    (edit('M = { shape = "triangle", params = [0.0, 50.0, 100.0] }',
          'M = { shape = "triangle", params = [0.0, 175.0, 100.0] }'), "175.0", 0,
     "inputs.edge.sets.M.params: triangle needs a <= b <= c"),
    (edit('M = { shape = "triangle", params = [0.0, 15.0, 30.0] }',
          'M = { shape = "triangel", params = [0.0, 15.0, 30.0] }'), "triangel", 0,
     "unknown shape 'triangel'"),
    (edit('VS = { shape = "gaussian", params = [0.0, 10.616522503600239] }',
          'VS = { shape = "gaussian", params = [0.0] }'), "params = [0.0] }", 0,
     "gaussian needs 2 parameters"),
    (edit('VL = { shape = "gaussian", params = [100.0, 10.616522503600239] }',
          'VL = { shape = "gaussian", params = [100.0, -1.0] }'), "-1.0", 0, "sigma > 0"),
    (edit('L = { shape = "triangle", params = [50.0, 100.0, 100.0] }',
          'L = { shape = "triangle", params = [200.0, 250.0, 300.0] }'), "200.0", 0,
     "zero everywhere"),
    (edit('S = { shape = "triangle", params = [0.0, 0.0, 50.0] }',
          'S = { shape = "triangle", params = [0.0, 0.0, 50.0], color = "red" }'), "red", 0,
     "unknown key 'color'"),
    (edit('if = "edge is M and corner is M"', 'if = "edge is M and corner is XL"'), "is XL", 0,
     "rules[5].if: input 'corner' has no set 'XL'"),
    (edit('if = "edge is L and corner is M"', 'if = "edge is L and grip is M"'), "and grip is", 0,
     "unknown input variable 'grip'"),
    (edit('if = "edge is S and corner is L"', 'if = "edge is S and corner is L or edge is M"'),
     " or edge", 0, "mixes 'and' and 'or'"),
    (edit('if = "edge is M and corner is L"', 'if = "edge M and corner is L"'), "edge M and", 0,
     "expected 'is'"),
    (edit('if = "edge is L and corner is L"', 'if = "edge is L and"'), 'is L and"', 0,
     "incomplete clause"),
    (edit('then = "force is VL"', 'then = "force is VVL"'), "VVL", 0, "has no set 'VVL'"),
    (edit('then = "force is S"', 'then = "speed is S"'), "speed is S", 0,
     "must be about the output 'force'"),
    (edit('then = "force is M"', 'then = "M"'), 'then = "M"', 0, "must read 'force is SET'"),
    (edit('if = "edge is S and corner is S"', 'if = "force is S and corner is S"'),
     '"force is S and', 0, "cannot appear in a condition"),
    (edit('defuzzification = "centroid"', 'defuzzification = "mean-of-max"'), "mean-of-max", 0,
     "must be one of centroid, discrete-centroid"),
    (edit('name = "paper"', 'name = "paper"\nrule = 3'), "rule = 3", 0, "unknown key 'rule'"),
    (edit('[[rules]]\nif = "edge is S and corner is M"', '[[rules]]\nwhen = "edge is S"'),
     "when =", 0, "unknown key 'when'"),
    (edit('[inputs.corner.sets]', '[inputs.corner.sets]\n"bad name" = { shape = "gaussian", '
          'params = [1.0, 1.0] }'), "bad name", 0, "set name 'bad name'"),
    (edit('unit = "%"', 'unit = 7'), "unit = 7", 0, "must be a string"),
    (edit('range = [0.0, 100.0]', 'range = [0.0, 100.0'), "range = [0.0, 100.0", 0,
     "invalid TOML"),
]


@pytest.mark.parametrize("text,marker,nth,message", CASES,
                         ids=[c[3][:40] for c in CASES])
def test_validation_errors_name_line_and_problem(tmp_path, text, marker, nth, message):
    path = tmp_path / "ctl.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_controller(path)
    err = info.value
    assert message in str(err)
    expected = line_of(text, marker.rstrip("\n"), nth)
    if message == "invalid TOML":
        # tomllib reports where parsing failed: at or just after the broken line
        assert err.line is not None and expected <= err.line <= expected + 2
    else:
        assert err.line == expected, (err.line, expected, str(err))
    assert str(err).startswith(f"{path}:{err.line}: ")


def test_missing_sections_and_multi_output():
    with pytest.raises(ConfigError, match=r"missing the rules \[\[rules\]\]"):
        parse_spec(PAPER_TEXT.split("[[rules]]")[0])
    two_outputs = PAPER_TEXT.replace("[output.force]", "[output.grip]\nrange = [0, 1]\n"
                                     "[output.grip.sets]\nA = { shape = \"triangle\", "
                                     "params = [0, 0, 1] }\n\n[output.force]")
    with pytest.raises(ConfigError, match="exactly one output") as info:
        parse_spec(two_outputs)
    assert info.value.line == line_of(two_outputs, "[output.force]")  # the second output
    with pytest.raises(ConfigError, match="not a UTF-8"):
        p = Path(__file__).with_name("does-not-matter")
        try:
            p.write_bytes(b"\xff\xfe\x00bad")
            load_controller(p)
        finally:
            p.unlink(missing_ok=True)


def test_key_locator():
    text = 'a = 1\n[t.u]  # comment\nb = [\n  1, 2,\n]\nc.d = { e = 1, f = 2 }\n' \
           '[[r]]\nx = "q = 1"\n[[r]]\nx = 2\n'
    loc = KeyLocator(text)
    assert loc.line(("a",)) == 1
    assert loc.line(("t", "u")) == 2
    assert loc.line(("t", "u", "b")) == 3
    assert loc.line(("t", "u", "c", "d", "f")) == 6
    assert loc.line(("r", 0, "x")) == 8
    assert loc.line(("r", 1, "x")) == 10
    assert loc.line(("r", 1, "y")) == 9
    assert loc.line(("nothing",)) is None
