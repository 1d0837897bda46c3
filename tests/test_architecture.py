"""Data flows one way: a stage imports only stages to its left (CONTRIBUTING.md)."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "evslip"
# Shared vocabulary first, then the stages in data-flow order.
ORDER = ["core", "errors", "io", "events", "features", "detection", "control", "sim",
         "runtime", "viz", "ros", "ros2", "experiments", "cli"]
RANK = {name: i for i, name in enumerate(ORDER)}
# viz draws results of detection/control/runtime; above it only the ROS nodes (their ~view
# parameter: the live Rerun view), experiments and cli may import it.


def _stage_of(module_parts: list[str]) -> str | None:
    if not module_parts or module_parts[0] != "evslip" or len(module_parts) < 2:
        return None
    return module_parts[1]


def _imports(path: Path) -> list[tuple[str, int, bool]]:
    """``(module, line, in_plot)``: every absolute import of ``path``, and whether it is
    written inside a function named ``plot`` (see ``PLOT_EXCEPTION``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    in_plot: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name == "plot":
            in_plot |= {id(n) for n in ast.walk(node)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append((alias.name, node.lineno, id(node) in in_plot))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module, node.lineno, id(node) in in_plot))
    return found


#: The one sanctioned import to the right: a result's ``plot`` method draws it with
#: ``evslip.viz`` (issue 19 item 4: results have the obvious methods), importing viz inside
#: the method only, so that the stage itself never loads matplotlib. Nothing else may.
PLOT_EXCEPTION = "viz"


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
    for module, line, in_plot in _imports(path):
        target = _stage_of(module.split("."))
        if target is None or target == stage or (in_plot and target == PLOT_EXCEPTION):
            continue
        assert RANK[target] < RANK[stage], (
            f"{path.relative_to(SRC)}:{line} imports evslip.{target}, "
            f"which is not to the left of evslip.{stage}"
        )


# --- no import circle inside a stage -------------------------------------------------------
# Rule: every import counts, at module level or inside a function (a lazy import) or under
# ``if TYPE_CHECKING``. A module-level circle breaks at import time, depending on which module
# is imported first; a lazy one only hides the same design circle (two modules that each need
# the other). Within a stage the modules form layers: kernels and shared constants at the
# bottom importing nothing of the stage, the classes above them, the package ``__init__`` on
# top. The implicit import of a parent package (importing ``evslip.io.text`` runs
# ``evslip/io/__init__.py`` first) is no edge: every module has it; only written imports are.


def _module_name(path: Path, src: Path = SRC) -> str:
    parts = ("evslip",) + path.relative_to(src).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _stage_modules(stage: str, src: Path = SRC) -> dict[str, Path]:
    return {_module_name(p, src): p for p in sorted((src / stage).rglob("*.py"))}


def _imported_modules(path: Path, known: dict[str, Path], src: Path = SRC) -> set[str]:
    """The modules of ``known`` that ``path`` imports, relative imports resolved and
    ``from package import submodule`` read as an import of the submodule."""
    name = _module_name(path, src)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in known:
                    found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                if sub in known:
                    found.add(sub)
                elif module in known:
                    found.add(module)
    found.discard(name)
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One circle per strongly connected component of more than one module (Tarjan), each
    written as a path that starts and ends at its alphabetically first module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    circles = []
    for component in components:
        members = set(component)
        start = component[0]
        # shortest way back to the start inside the component (breadth first)
        parent = {start: None}
        frontier = [start]
        end = None
        while frontier and end is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & members):
                    if w == start:
                        end = v
                        break
                    if w not in parent:
                        parent[w] = v
                        nxt.append(w)
                if end is not None:
                    break
            frontier = nxt
        path = [start]
        v = end
        while v is not None and v != start:
            path.insert(1, v)
            v = parent[v]
        circles.append(path + [start] + ([f"(component: {', '.join(component)})"]
                                         if len(component) > len(path) else []))
    return circles


def _package_stages() -> list[str]:
    return [s for s in ORDER if (SRC / s / "__init__.py").exists()]


@pytest.mark.parametrize("stage", _package_stages())
def test_no_import_circle_inside_a_stage(stage):
    known = _stage_modules(stage)
    graph = {name: _imported_modules(path, known) for name, path in known.items()}
    circles = _cycles(graph)
    assert not circles, f"import circles inside evslip.{stage}:\n" + "\n".join(
        " -> ".join(c) for c in circles)


def test_only_a_plot_method_may_import_viz(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("class R:\n    def plot(self):\n        from evslip.viz.slip_figure import x\n"
                 "    def save(self):\n        import evslip.viz.report\n")
    assert _imports(f) == [("evslip.viz.slip_figure", 3, True), ("evslip.viz.report", 5, False)]


def test_the_circle_finder_finds_circles():
    # the checker itself: a known circle and a known layered graph
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(graph) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set(), "c": {"a", "b"}}) == []
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": {"c"}}) == [["a", "b", "a"]]


def test_relative_and_package_imports_are_resolved(tmp_path):
    src = tmp_path / "evslip"
    pkg = src / "demo"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from evslip.demo.a import A\n")
    (pkg / "a.py").write_text("def f():\n    from . import b\nA = 1\n")  # lazy: counts
    (pkg / "b.py").write_text("from evslip.demo import a\nimport evslip.demo.c\n")
    (pkg / "c.py").write_text("from ..demo.d import D\n")
    (pkg / "d.py").write_text("from evslip.demo import D_VALUE\n")  # a name of __init__
    known = _stage_modules("demo", src)
    graph = {n: _imported_modules(p, known, src) for n, p in known.items()}
    assert graph == {"evslip.demo": {"evslip.demo.a"}, "evslip.demo.a": {"evslip.demo.b"},
                     "evslip.demo.b": {"evslip.demo.a", "evslip.demo.c"},
                     "evslip.demo.c": {"evslip.demo.d"}, "evslip.demo.d": {"evslip.demo"}}
    assert _cycles(graph) == [["evslip.demo", "evslip.demo.a", "evslip.demo.b", "evslip.demo.c",
                               "evslip.demo.d", "evslip.demo"]]
