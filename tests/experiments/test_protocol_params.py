"""Scenario parameters for every trial of an experiment (the earlier protocols, issue 14)."""

import pytest

from evslip.errors import ConfigError
from evslip.experiments.protocols import BEFORE_ISSUE_14, EXPERIMENTS, build_specs, run_experiment
from evslip.sim.scenarios import make_scenario


def test_before_issue_14_reaches_every_trial_and_builds():
    for name in ("accuracy", "accuracy-noise", "sampling-rate", "suppression"):
        exp = EXPERIMENTS[name]
        for spec in build_specs(exp, trials=2, scenario_params=BEFORE_ISSUE_14):
            params = spec.params["scenario_params"]
            assert params["noise_in_sampling"] is False
            sc = make_scenario(exp.scenario, seed=spec.seed, **params)
            assert sc.vibration.start_s >= sc.sampling_s
    acc = build_specs(EXPERIMENTS["accuracy"], trials=1)[0]
    assert acc.params["judge_from_phase"] == "stationed"
    assert acc.params["scenario_params"] == {}


def test_bad_scenario_params_are_refused():
    with pytest.raises(ConfigError):
        run_experiment("accuracy", trials=1, scenario_params={"load": 3})


def test_a_list_of_experiments_is_checked_name_by_name():
    with pytest.raises(ConfigError, match="'nope'"):
        run_experiment("features, nope", trials=1)
