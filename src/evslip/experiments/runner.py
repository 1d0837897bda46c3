"""Run independent trials as Dask tasks, locally or on an existing cluster.

Every trial is a pure function of its :class:`TrialSpec` (experiment name, trial index, seed and
parameters), so results are identical for any number of workers: they are collected by trial
index, never by completion order. A trial that raises is reported with its seed and traceback
and does not lose the others.
"""

from __future__ import annotations

import importlib
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from evslip.errors import ConfigError, MissingDependencyError


@dataclass(frozen=True)
class TrialSpec:
    """One trial: ``func`` (``"module:function"``) called with ``seed`` and ``params``."""

    experiment: str
    index: int
    seed: int
    func: str
    params: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TrialOutcome:
    """What a trial returned (``result``) or how it failed (``error``, ``traceback``)."""

    spec: TrialSpec
    result: dict[str, Any] | None
    error: str | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def _resolve(func: str) -> Callable[..., dict[str, Any]]:
    module_name, _, attr = func.partition(":")
    if not module_name or not attr:
        raise ConfigError(f"trial function must be 'module:function', got {func!r}")
    return getattr(importlib.import_module(module_name), attr)


def run_one(spec: TrialSpec) -> TrialOutcome:
    """Run one trial in this process, catching its failure (this is the Dask task)."""
    try:
        result = _resolve(spec.func)(seed=spec.seed, **dict(spec.params))
        return TrialOutcome(spec, dict(result))
    except Exception as exc:  # a failed trial must not lose the others
        return TrialOutcome(spec, None, f"{type(exc).__name__}: {exc}", traceback.format_exc())


def run_trials(
    specs: Iterable[TrialSpec],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[TrialOutcome, int, int], None] | None = None,
) -> list[TrialOutcome]:
    """Run ``specs`` and return their outcomes in trial order.

    Parameters
    ----------
    specs:
        The trials.
    workers:
        Worker processes of the local cluster (ignored with ``scheduler``). ``workers=1`` without a
        scheduler runs in this process, with no Dask at all.
    scheduler:
        Address of an existing Dask scheduler (``tcp://host:8786``).
    progress:
        Called as ``progress(outcome, done, total)`` as each trial finishes.
    """
    specs = list(specs)
    total = len(specs)
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    outcomes: dict[int, TrialOutcome] = {}
    if scheduler is None and workers == 1:
        for done, spec in enumerate(specs, start=1):
            outcome = run_one(spec)
            outcomes[spec.index] = outcome
            if progress:
                progress(outcome, done, total)
    else:
        try:
            from dask.distributed import Client, LocalCluster, as_completed
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise MissingDependencyError("running trials on Dask", "dist", "dask[distributed]") from exc
        cluster = None
        try:
            if scheduler is None:
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
                client = Client(cluster)
            else:
                try:
                    client = Client(scheduler, timeout="10s")
                except (OSError, ValueError) as exc:  # ValueError: not an address
                    raise ConfigError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
            with client:
                futures = [client.submit(run_one, spec, pure=False, key=f"trial-{spec.experiment}-{spec.index}")
                           for spec in specs]
                for done, future in enumerate(as_completed(futures), start=1):
                    try:
                        outcome = future.result()
                    except Exception as exc:  # the worker itself died
                        spec = specs[futures.index(future)]
                        outcome = TrialOutcome(spec, None, f"worker failed: {type(exc).__name__}: {exc}",
                                               traceback.format_exc())
                    outcomes[outcome.spec.index] = outcome
                    if progress:
                        progress(outcome, done, total)
        finally:
            if cluster is not None:
                cluster.close()
    return [outcomes[spec.index] for spec in specs]
