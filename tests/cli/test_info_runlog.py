"""``evslip info run.h5`` reads evslip's own run logs (issue 17 item 7): the run's source, task,
stages, episodes, commands, latency and faults, from logs written by ``evslip run`` and by the
runtime with faults injected; a recording is still described as one."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.core import DAVIS240C, EventArray
from evslip.errors import GripperError
from evslip.io import write_events
from evslip.runtime.runlog import COMMAND_FAILED, RunLogWriter, is_runlog, read_runlog
from evslip.runtime.stages import TaskScript
from runtime.helpers import run_replay
from runtime.synthetic import slip_recording


@pytest.fixture(scope="module")
def run_made(tmp_path_factory):
    """A real run log of ``evslip run`` on a short replay, and the run's own --json summary
    (in a child process: a module-scoped fixture has no captured output of its own)."""
    folder = tmp_path_factory.mktemp("run")
    rec = folder / "slip.npy"
    write_events(rec, slip_recording(seed=3))
    log = folder / "run.h5"
    out = subprocess.run([sys.executable, "-m", "evslip", "run", str(rec), "--sampling-s", "0.3",
                          "--grasp-s", "0", "--min-force", "5", "--log", str(log), "--json",
                          "--quiet"], capture_output=True, text=True, check=True)
    return rec, log, json.loads(out.stdout)


def test_info_of_an_evslip_run_log_says_what_the_run_did(run_made, capsys):
    rec, log, run_summary = run_made
    assert is_runlog(log) and not is_runlog(rec)
    assert main(["info", str(log), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    got = read_runlog(log)
    assert doc["kind"] == "evslip-runlog" and doc["status"] == "complete"
    assert doc["source"]["format"] == "npy" and doc["task"]["sampling_us"] == 300_000
    assert doc["sensor"] == {"width": 240, "height": 180} and doc["window_us"] == 500
    assert doc["windows"]["n"] == run_summary["windows"] == 1199
    assert doc["windows"]["slip"] == run_summary["slip_windows"]
    t0 = int(got.windows["start_us"][0])
    assert doc["origin_us"] == t0
    assert [s["stage"] for s in doc["stages"]] == ["SAMPLING", "GRASPING", "MONITORING", "DONE"]
    sampling = doc["stages"][0]
    assert sampling["start_s"] == 0.0 and sampling["duration_s"] == pytest.approx(0.3)
    assert doc["stages"][-1]["reason"] == "end" and doc["stages"][-1]["duration_s"] is None
    assert doc["episodes"]["n"] == run_summary["episodes"] == 1
    ep = got.episode_list()[0]
    assert doc["episodes"]["list"][0]["start_s"] == pytest.approx((ep.start_us - t0) * 1e-6)
    cm = doc["commands"]
    assert cm["n"] == run_summary["commands"] == 2 and cm["failed"] == 0
    assert cm["first"]["t_us"] == int(got.commands["t_us"][0])
    assert cm["last"]["t_us"] == int(got.commands["t_us"][-1])
    assert cm["first"]["force_pct"] == 5.0
    assert cm["max_force_pct"] == pytest.approx(run_summary["force_pct"])
    # the latency figures the run measured (stored as float32 per window in the log)
    lat, ran = doc["latency"], run_summary["latency"]
    assert lat["deadline_us"] == ran["deadline_us"] == 500.0
    assert lat["processing"]["n"] == ran["processing"]["n"] == 1199
    for key in ("p50_us", "p99_us", "max_us"):
        assert lat["processing"][key] == pytest.approx(ran["processing"][key], rel=1e-5)
    assert lat["deadline_misses"] == ran["deadline_misses"]
    assert lat["latency"]["n"] == 0 and lat["latency"]["p50_us"] is None  # no clock: null
    assert doc["faults"] == {"n": 0, "by_kind": {}}

    assert main(["info", str(log)]) == 0
    text = capsys.readouterr().out
    assert f"t0 = {t0} us" in text and "status complete" in text
    for line in ("stages      4 change(s)", "episodes    1 ", "commands    2 (0 failed",
                 "processing p50", "faults      0"):
        assert line in text, line
    assert "SAMPLING    from 0.000000 s for 0.300000 s (time)" in text


class DownAfterGrasp:
    """A gripper accepting the grasp, then refusing the next ``fail`` commands."""

    name = "down"

    def __init__(self, fail: int) -> None:
        self.fail, self.calls = fail, 0

    def send(self, force_pct: float, t_us: int) -> None:
        self.calls += 1
        if 1 < self.calls <= 1 + self.fail:
            raise GripperError("bus off")

    def close(self) -> None:
        pass


def test_faults_failed_commands_and_an_unfinished_log(tmp_path, capsys):
    """Faults by kind, failed commands (not counted in the largest force sent), and a log
    without a summary attribute (a run that never closed it): the figures come from the
    tables."""
    ea = slip_recording(seed=3)
    ev = ea.events.copy()
    late = np.flatnonzero(ev["t"] > int(ev["t"][0]) + 450_000)[:3]
    ev["t"][late] -= 50_000  # three events back in time: dropped, a "backwards" fault
    task = TaskScript(sampling_us=300_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0)
    path = tmp_path / "run.h5"
    log = RunLogWriter(path, task={"name": "faulty", "approach": "feature"},
                       source={"path": "injected"}, width=240, height=180, window_us=500)
    p = run_replay(EventArray(ev, DAVIS240C, validate=False), task, sink=DownAfterGrasp(fail=5),
                   retries=1, log=log)
    log.close(status="interrupted")  # no summary written
    got = read_runlog(path)
    assert got.summary == {} and got.faults.size > 0
    assert main(["info", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    kinds = [k for _, k, _ in got.fault_list()]
    assert doc["status"] == "interrupted"
    assert doc["faults"]["n"] == len(kinds)
    assert doc["faults"]["by_kind"] == {k: kinds.count(k) for k in sorted(set(kinds))}
    assert doc["faults"]["by_kind"]["gripper"] >= 2 and "backwards" in doc["faults"]["by_kind"]
    failed = got.commands["status"] == COMMAND_FAILED
    assert doc["commands"]["failed"] == int(failed.sum()) == sum(
        1 for c in p.commands if c.status == COMMAND_FAILED)
    assert doc["commands"]["max_force_pct"] == float(got.commands["force_pct"][~failed].max())
    proc = got.windows["processing_us"].astype(np.float64)
    assert doc["latency"]["processing"]["n"] == proc.size
    assert doc["latency"]["processing"]["max_us"] == pytest.approx(float(proc.max()))
    assert doc["latency"]["deadline_misses"] == int((proc > 500.0).sum())
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "status interrupted" in text and "gripper" in text and "backwards" in text


def test_a_recording_is_still_a_recording_and_run_options_are_refused(run_made, tmp_path,
                                                                        capsys):
    rec, log, _ = run_made
    h5 = tmp_path / "events.h5"
    write_events(h5, slip_recording(seed=1))  # evslip's own event HDF5: not a run log
    assert not is_runlog(h5)
    assert main(["info", str(h5), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["events"] == len(slip_recording(seed=1))
    renamed = tmp_path / "run.log"  # found by its content, not its name
    renamed.write_bytes(log.read_bytes())
    assert main(["info", str(renamed), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["kind"] == "evslip-runlog"
    assert main(["info", str(log), "--topic", "/events"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "run log" in err and "Traceback" not in err
    assert not is_runlog(tmp_path / "absent.h5")
