"""The shipped task files and the built-in presets: one source of truth (issue 15, item 14),
and task times in int64 (item 8)."""

from __future__ import annotations

from importlib.resources import files

import pytest

from evslip.cli.main import main
from evslip.control import make_paper_controller, paper_spec
from evslip.errors import ConfigError
from evslip.runtime.runlog import read_runlog
from evslip.runtime.stages import (
    INT64_MAX,
    TASK_PRESETS,
    Stage,
    StageMachine,
    TaskScript,
    load_task,
)

DATA = files("evslip") / "data"


@pytest.mark.parametrize("path", sorted(p.name for p in DATA.iterdir()
                                        if p.name.startswith("task_")))
def test_a_shipped_task_named_like_a_preset_is_that_preset(path):
    # task_paper.toml said edges 0-150 / corners 0-50 and the preset (which the experiments
    # and `evslip run` without --task use) 0-100 / 0-30, both printing task 'paper'
    task = load_task(DATA / path)
    if task.name in TASK_PRESETS:
        assert task == TASK_PRESETS[task.name], f"{path} differs from the preset {task.name!r}"


def test_the_paper_task_uses_the_paper_controller_defaults():
    task = TASK_PRESETS["paper"]
    assert load_task(DATA / "task_paper.toml") == task
    assert task.edge_range is None and task.corner_range is None
    ranges = {v.name: (v.low, v.high) for v in paper_spec().inputs}
    assert ranges == {"edge": (0.0, 100.0), "corner": (0.0, 30.0)}
    assert [(v.low, v.high) for v in make_paper_controller().spec.inputs] == \
        [(0.0, 100.0), (0.0, 30.0)]


def test_run_with_the_shipped_paper_task_is_the_builtin_task(tmp_path, capsys):
    src = tmp_path / "ev.txt"
    src.write_text("".join(f"0.{k:06d} 3 4 1\n" for k in range(0, 3000, 10)))
    tasks = []
    for extra in (["--task", str(DATA / "task_paper.toml")], []):
        log = tmp_path / f"run{len(tasks)}.h5"
        assert main(["run", str(src), "--log", str(log), *extra]) == 0
        assert "task 'paper'" in capsys.readouterr().err
        tasks.append(read_runlog(log).task)
    assert tasks[0] == tasks[1] and tasks[0]["edge_range"] is None


# -- item 8: task times are int64 microseconds --------------------------------------------

def test_durations_fit_int64_and_a_stage_end_past_it_is_never_reached():
    task = TaskScript(sampling_us=INT64_MAX, grasp_us=0, window_us=500)
    m = StageMachine(task)
    m.advance_to(10**18)
    assert m.stage == Stage.SAMPLING and m.next_due_us() == INT64_MAX
    for name in ("sampling_us", "grasp_us", "monitoring_us", "deadline_us"):
        with pytest.raises(ConfigError, match=f"task {name} must be None or an integer from 0 "
                                              "to 9223372036854775807"):
            TaskScript(**{name: INT64_MAX + 1})
    with pytest.raises(ConfigError, match="task start_us"):
        TaskScript(start_us=INT64_MAX)
    with pytest.raises(ConfigError, match="task window_us"):
        TaskScript(window_us=2**41)
    with pytest.raises(ConfigError, match="recalibration duration"):
        StageMachine(task).recalibrate(0, duration_us=2**63)


@pytest.mark.parametrize("value,code", [(INT64_MAX, 0), (INT64_MAX + 1, 2)])
def test_run_with_a_sampling_of_int64_max(tmp_path, capsys, value, code):
    # sampling_us = 2**63 - 1 was an OverflowError traceback in fused_windows (the stage's end,
    # first event + sampling_us, past int64); now the sampling just never ends, and 2**63 is
    # one error line
    task = tmp_path / "task.toml"
    task.write_text(f"[stages]\nsampling_us = {value}\n")
    src = tmp_path / "ev.txt"
    src.write_text("".join(f"0.{k:06d} 3 4 1\n" for k in range(1000, 4000, 10)))
    assert main(["run", str(src), "--task", str(task), "--approach", "baseline"]) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if code:
        lines = [line for line in err.splitlines() if line.startswith("error:")]
        assert len(lines) == 1 and "sampling_us" in lines[0] and "int64" in lines[0]
