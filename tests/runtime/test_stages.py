"""Task scripts and the stage state machine."""

from __future__ import annotations

from importlib.resources import files

import pytest

from evslip.errors import ConfigError
from evslip.runtime.stages import TASK_PRESETS, Stage, StageMachine, TaskScript, load_task


def test_shipped_task_files_load():
    paper = load_task(files("evslip") / "data" / "task_paper.toml")
    assert (paper.window_us, paper.sampling_us, paper.grasp_us, paper.monitoring_us) == \
        (500, 1_000_000, 200_000, None)
    assert paper == TASK_PRESETS["paper"] and paper.edge_range is None and paper.timed
    ext = load_task(files("evslip") / "data" / "task_external.toml")
    assert ext.sampling_us is None and ext.grasp_us is None and not ext.timed
    assert (ext.min_force_pct, ext.max_force_pct) == (20.0, 80.0)
    assert ext.name == "external-example"  # other forces than the preset: another name


@pytest.mark.parametrize("text,line,needle", [
    ("[detection]\nwindow_us = 500\nbogus = 1\n", 3, "unknown key 'bogus'"),
    ("[nope]\nx = 1\n", 1, "unknown section [nope]"),
    ("[force]\nmin_pct = 90\nmax_pct = 20\n", None, "min_force_pct < max_force_pct"),
    ("[stages]\nsampling_us = 100\n", None, "shorter than one window"),
    ("[detection]\nwindow_us = = 3\n", 2, "invalid TOML"),
    ("[task]\npreset = \"fast\"\n", 2, "unknown task preset"),
])
def test_bad_task_files_name_the_problem(tmp_path, text, line, needle):
    path = tmp_path / "task.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_task(path)
    assert needle in str(err.value)
    assert str(path) in str(err.value)
    if line is not None:
        assert err.value.line == line


def test_controller_file_is_relative_to_the_task(tmp_path):
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "task.toml"
    path.write_text('[controller]\nfile = "ctl.toml"\n')
    assert load_task(path).controller == str((tmp_path / "sub" / "ctl.toml").resolve())


def test_timed_machine_runs_the_three_stages():
    m = StageMachine(TaskScript(window_us=500, sampling_us=2000, grasp_us=1000,
                                monitoring_us=3000))
    assert m.stage == Stage.IDLE
    assert [(c.stage, c.t_us) for c in m.advance_to(100)] == [(Stage.SAMPLING, 100)]
    assert m.advance_to(2099) == []
    assert [(c.stage, c.t_us) for c in m.advance_to(2100)] == [(Stage.GRASPING, 2100)]
    assert [(c.stage, c.t_us) for c in m.advance_to(10_000)] == \
        [(Stage.MONITORING, 3100), (Stage.DONE, 6100)]
    assert m.advance_to(20_000) == [] and m.stage == Stage.DONE


def test_start_us_delays_sampling():
    m = StageMachine(TaskScript(start_us=5000, sampling_us=1000, grasp_us=0))
    assert m.advance_to(4999) == [] and m.stage == Stage.IDLE
    assert [c.stage for c in m.advance_to(6000)] == \
        [Stage.SAMPLING, Stage.GRASPING, Stage.MONITORING]


def test_external_machine_waits_and_refuses_going_back():
    m = StageMachine(TASK_PRESETS["external"])
    assert m.advance_to(10**9) == [] and m.stage == Stage.IDLE
    assert [c.stage for c in m.trigger(Stage.MONITORING, 50)] == \
        [Stage.SAMPLING, Stage.GRASPING, Stage.MONITORING]
    assert all(c.reason == "trigger" for c in m.history)
    with pytest.raises(ConfigError, match="cannot go back"):
        m.trigger(Stage.GRASPING, 60)
    assert m.trigger(Stage.MONITORING, 70) == []


def test_recalibration_returns_to_the_stage_it_left():
    m = StageMachine(TaskScript(sampling_us=1000, grasp_us=0))
    m.advance_to(0)
    m.advance_to(1000)
    assert m.stage == Stage.MONITORING
    (change,) = m.recalibrate(5000, duration_us=2000)
    assert (change.stage, change.previous, change.reason) == \
        (Stage.SAMPLING, Stage.MONITORING, "recalibrate")
    assert m.advance_to(6999) == []
    # back to MONITORING directly: the object is still held, no second grasp
    assert [(c.stage, c.t_us) for c in m.advance_to(7000)] == [(Stage.MONITORING, 7000)]
    with pytest.raises(ConfigError, match="shorter than one window"):
        m.recalibrate(8000, duration_us=10)
    m.finish(9000)
    with pytest.raises(ConfigError, match="DONE"):
        m.recalibrate(9500)


@pytest.mark.parametrize("kwargs", [dict(approach="nope"), dict(window_us=0),
                                    dict(min_force_pct=50, max_force_pct=50),
                                    dict(edge_range=(5, 1)), dict(grasp_us=-1)])
def test_task_script_validates(kwargs):
    with pytest.raises(ConfigError):
        TaskScript(**kwargs)
