"""Reproductions of the paper's experiments on the simulator, run as independent trials (Dask).

Every public name is importable from the package (``from evslip.experiments import
run_experiment``), loaded on first use. Two functions share their module's name and are
imported from the module: :func:`evslip.experiments.slip_metric.slip_metric` and
:func:`evslip.experiments.environment.environment` (as package attributes those names are
the modules).
"""

from evslip.core.lazy import lazy_exports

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
__all__, __getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
