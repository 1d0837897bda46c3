"""The layers of ``evslip.features``: the numba kernels and the constants they share with the
detectors sit at the bottom and import no detector module (issue 19 item 1); the package
itself loads without numba (numba comes with the first chunk, a cold-start cost)."""

import ast
import subprocess
import sys
from pathlib import Path

FEATURES = Path(__file__).resolve().parents[2] / "src" / "evslip" / "features"


def _features_imports(name: str) -> set[str]:
    tree = ast.parse((FEATURES / f"{name}.py").read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(
                "evslip.features"):
            found.add(node.module.removeprefix("evslip.features").lstrip(".") or "__init__")
        elif isinstance(node, ast.Import):
            found |= {a.name.removeprefix("evslip.features.") for a in node.names
                      if a.name.startswith("evslip.features")}
    return found


def test_kernels_import_only_the_bottom_of_the_stage():
    assert _features_imports("_kernels") == {"_sync", "layout"}
    assert _features_imports("layout") == set()
    assert _features_imports("_sync") == set()


def test_the_detectors_take_their_constants_from_layout():
    from evslip.features import _kernels, circles, harris, layout

    assert harris.FIELD_BIAS is layout.FIELD_BIAS and _kernels.FIELD_BIAS is layout.FIELD_BIAS
    assert circles.CIRCLE3 is layout.CIRCLE3 and circles.NEVER == layout.NEVER


def test_the_package_loads_without_numba():
    code = "import sys, evslip.features; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"
