"""Reproductions of the paper's experiments on the simulator, run as independent trials (Dask).

Every public name is importable from the package (``from evslip.experiments import
run_experiment``), loaded on first use. Two functions share their module's name and are
imported from the module: :func:`evslip.experiments.slip_metric.slip_metric` and
:func:`evslip.experiments.environment.environment` (as package attributes those names are
the modules).
"""

import importlib

#: The public names of the stage and the module each lives in.
_EXPORTS = {
    "evslip.experiments.protocols": (
        "EXPERIMENTS", "Experiment", "run_experiment", "build_specs", "aggregate", "trial_seed",
    ),
    "evslip.experiments.runner": (
        "TrialSpec", "TrialOutcome", "run_one", "run_trials",
    ),
    "evslip.experiments.trials": (
        "detection_trial", "run_scenario", "combine_labels", "variant_key", "DETECTOR_PRESETS",
    ),
    "evslip.experiments.suppression": (
        "run_closed_loop", "suppression_trial", "drive_pipeline", "phase_table",
    ),
    "evslip.experiments.slip_metric": (
        "SlipMetric", "QsmParams", "MarkerTrack", "track_marker", "CornerPoints", "corner_points",
        "match_corners", "true_displacement",
    ),
    "evslip.experiments.demo": (
        "demo_simulation", "demo_recording",
    ),
    "evslip.experiments.output": (
        "write_experiment", "write_all", "sections_for",
    ),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    # Each name is imported from its module on first use, so that importing the package
    # stays cheap (trials need dask and mujoco).
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
