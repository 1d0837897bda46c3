"""The import graph inside ``src/evslip/io/`` has no cycle (issue 19 item 2).

The package has three layers: the shared helpers at the bottom (``common``, ``atomic``,
``stream``, the kernels), the formats above them, the registry (``open``) on top. Every import of
an ``evslip.io`` module counts, also one inside a function (a lazy import only hides a cycle), and
so does ``from evslip.io import atomic`` (a submodule) or ``from . import x``. A name imported
from the package itself (``from evslip.io import open_events``) is an edge to ``__init__``, which
imports the registry: a format doing that closes a cycle, and this test sees it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import evslip.io

PACKAGE = "evslip.io"
ROOT = Path(evslip.io.__file__).parent


def _modules() -> dict[str, Path]:
    """Every module of the package by dotted name (``evslip.io`` is its ``__init__``)."""
    found = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join([PACKAGE, *parts])] = path
    return found


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module name of ``from <...> import`` in ``module``."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    """``{module: the evslip.io modules it imports}``, from the source (nothing is imported)."""
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}

    def add(src: str, target: str) -> None:
        # "evslip.io.codecs._kernels" is a module; "evslip.io.open.open_events" is not, its
        # longest module prefix is the edge.
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target.startswith(PACKAGE) and target != src:
            graph[src].add(target)

    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(name, alias.name)
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(name, is_package, node)
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    add(name, full if full in modules else base)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first == last), or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_io_package_has_no_import_cycle():
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in evslip.io: " + " -> ".join(cycle)


def test_the_graph_sees_lazy_relative_and_package_imports():
    # The checker itself: a cycle through a lazy import, a relative import and a package-level
    # name must each be found (else the test above could never fail).
    assert find_cycle({"a": {"b"}, "b": {"a"}}) == ["a", "b", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    node = ast.parse("from .common import x").body[0]
    assert _resolve("evslip.io.text", False, node) == "evslip.io.common"
    node = ast.parse("from . import _kernels").body[0]
    assert _resolve("evslip.io.codecs", True, node) == "evslip.io.codecs"
    node = ast.parse("from ..common import x").body[0]
    assert _resolve("evslip.io.codecs._kernels", False, node) == "evslip.io.common"


def test_the_layers_import_downwards_only():
    graph = import_graph()
    # The shared bottom imports no format and not the registry.
    bottom = {"evslip.io.common", "evslip.io.atomic", "evslip.io.stream", "evslip.io._kernels",
              "evslip.io.codecs._kernels"}
    for module in bottom:
        assert graph[module] <= bottom, (module, graph[module] - bottom)
    # No format imports the registry or the package __init__ (which imports the registry).
    for module, imports in graph.items():
        if module not in ("evslip.io", "evslip.io.open"):
            assert not imports & {"evslip.io", "evslip.io.open"}, (module, imports)
    # The registry reaches every format (the formats are what it registers).
    for fmt in ("text", "numpy_io", "hdf5", "aedat", "prophesee", "rosbag", "rosbag_writer"):
        assert f"evslip.io.{fmt}" in graph["evslip.io.open"], fmt


def test_what_formats_share_is_public_in_common():
    import evslip.io.common as common

    for name in ("COLUMN_ALIASES", "ARRAY_TIME_UNITS", "convert_columns", "array_reader_options",
                 "column_error", "OrderGuard", "geometry_from_options", "check_on_unsorted",
                 "open_part", "commit_part", "remove_part", "check_target", "rechunk"):
        assert hasattr(common, name), name


@pytest.mark.parametrize("path", sorted(ROOT.rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_borrows_a_private_name_of_another(path):
    modules = _modules()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(PACKAGE):
            # a private submodule (``_kernels``) is a module, not a borrowed name
            private = [a.name for a in node.names if a.name.startswith("_")
                       and f"{node.module}.{a.name}" not in modules]
            assert not private, f"{path.name} borrows private {private} from {node.module}"
