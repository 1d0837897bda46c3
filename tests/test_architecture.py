"""Data flows one way: a stage imports only stages to its left (CONTRIBUTING.md)."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "evslip"
# Shared vocabulary first, then the stages in data-flow order.
ORDER = ["core", "errors", "io", "events", "features", "detection", "control", "sim",
         "runtime", "ros", "ros2", "viz", "experiments", "cli"]
RANK = {name: i for i, name in enumerate(ORDER)}
# viz draws results of detection/control/runtime but is imported by detection's CLI only
# through the cli stage; library stages may not import viz except experiments and cli.


def _stage_of(module_parts: list[str]) -> str | None:
    if not module_parts or module_parts[0] != "evslip" or len(module_parts) < 2:
        return None
    return module_parts[1]


def _imports(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append((alias.name, node.lineno))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module, node.lineno))
    return found


def _stage_files():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).parts
        stage = rel[0].removesuffix(".py") if len(rel) > 1 or rel[0] != "__init__.py" else None
        if stage in RANK:
            yield stage, path


def test_every_stage_is_known():
    stages = {p.name for p in SRC.iterdir() if p.is_dir() and not p.name.startswith("__")}
    stages |= {p.stem for p in SRC.glob("*.py") if not p.name.startswith("__")}
    stages.discard("data")
    assert stages <= set(RANK), f"unknown stages {stages - set(RANK)}: add them to ORDER"


@pytest.mark.parametrize("stage,path", list(_stage_files()), ids=lambda v: str(v))
def test_imports_flow_left(stage, path):
    for module, line in _imports(path):
        target = _stage_of(module.split("."))
        if target is None or target == stage:
            continue
        assert RANK[target] < RANK[stage], (
            f"{path.relative_to(SRC)}:{line} imports evslip.{target}, "
            f"which is not to the left of evslip.{stage}"
        )
