"""Package exports loaded on first use (PEP 562), for the stages whose modules import heavy
optional packages (mujoco, h5py, matplotlib, rerun, dask): ``import evslip.sim`` stays cheap
and ``evslip.sim.Simulation`` still works."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(namespace: dict[str, Any], exports: Mapping[str, tuple[str, ...]]
                 ) -> tuple[list[str], Callable[[str], Any], Callable[[], list[str]]]:
    """``__all__, __getattr__, __dir__`` for a package whose names live in its modules.

    ``exports`` maps a module to the public names it defines; ``namespace`` is the package's
    ``globals()`` (a name, once imported, is cached there). Use::

        __all__, __getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
    """
    where = {name: module for module, names in exports.items() for name in names}
    package = namespace["__name__"]

    def __getattr__(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(where))

    return sorted(where), __getattr__, __dir__
