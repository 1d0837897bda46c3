"""Each stage exports its public names from its package (issue 19 item 4): every name of a
package's ``__all__`` resolves, the lazy packages import nothing heavy until a name is used,
and no export is shadowed by a submodule of the same name."""

import importlib
import pkgutil
import subprocess
import sys

import pytest

STAGES = ["core", "events", "features", "detection", "control", "runtime", "sim",
          "experiments", "viz"]
HEAVY = ["matplotlib", "rerun", "mujoco", "dask", "h5py"]


@pytest.mark.parametrize("stage", STAGES)
def test_every_exported_name_resolves(stage):
    pkg = importlib.import_module(f"evslip.{stage}")
    assert pkg.__all__, f"evslip.{stage} exports nothing"
    assert len(set(pkg.__all__)) == len(pkg.__all__)
    for name in pkg.__all__:
        value = getattr(pkg, name)
        assert value is not None
        assert not isinstance(value, type(sys)), f"evslip.{stage}.{name} is a module"
    assert set(pkg.__all__) <= set(dir(pkg))


@pytest.mark.parametrize("stage", STAGES)
def test_no_export_shares_a_submodule_name(stage):
    # (an imported submodule becomes an attribute of its package and would shadow the name)
    pkg = importlib.import_module(f"evslip.{stage}")
    submodules = {info.name for info in pkgutil.iter_modules(pkg.__path__)}
    assert not set(pkg.__all__) & submodules


def test_unknown_names_are_attribute_errors():
    import evslip.viz

    with pytest.raises(AttributeError, match="no attribute 'plot_everything'"):
        evslip.viz.plot_everything  # noqa: B018


def test_importing_the_stages_loads_nothing_heavy():
    code = ("import sys, evslip, evslip.runtime, evslip.sim, evslip.experiments, evslip.viz; "
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_the_plotter_is_found_from_the_package():
    from evslip.viz import plot_detection
    from evslip.viz.slip_figure import plot_detection as where

    assert plot_detection is where
