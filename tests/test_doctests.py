"""Docstrings that run: every ``>>>`` example in src/evslip is executed as a test."""

import doctest
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import evslip


def _modules():
    for info in pkgutil.walk_packages(evslip.__path__, prefix="evslip."):
        name = info.name
        # The ROS node imports rospy (Debian's ROS 1), tested by tests/ros/ when present.
        if name.startswith("evslip.ros.") or name == "evslip.ros" or name.endswith("__main__"):
            continue
        yield name


@pytest.mark.parametrize("module_name", sorted(_modules()))
def test_docstring_examples(module_name):
    module = importlib.import_module(module_name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = finder.find(module, module_name)
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} docstring example(s) failed in {module_name}"


# --- docs/api.md: the public API by stage, its examples run in order ----------------------
API_PAGE = Path(__file__).resolve().parents[1] / "docs" / "api.md"
API_STAGES = ["core", "io", "events", "features", "detection", "control", "sim", "runtime",
              "viz", "experiments"]


def test_api_page_examples(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # (the examples write into a temporary folder of their own)
    result = doctest.testfile(str(API_PAGE), module_relative=False, report=False,
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0, f"{result.failed} example(s) of docs/api.md failed"


@pytest.mark.parametrize("stage", API_STAGES)
def test_api_page_lists_every_public_name(stage):
    text = API_PAGE.read_text(encoding="utf-8")
    heading = f"## `evslip.{stage}`"
    assert heading in text, f"docs/api.md has no section {heading}"
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", section))
    exported = set(importlib.import_module(f"evslip.{stage}").__all__)
    assert not exported - listed, f"not in docs/api.md: {sorted(exported - listed)}"
    assert ">>> " in section, f"the {heading} section has no example"
