"""The runtime says when its sampling stage was not quiet (issue 14 item 7), as detect does."""

from __future__ import annotations

from detection.synthetic import noise_recording
from evslip.runtime.stages import TaskScript
from runtime.helpers import offline_reference, run_replay

TASK = TaskScript(sampling_us=1_000_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0,
                  approach="baseline")


def _recording(burst_at_us=None, seed=0):
    return noise_recording(burst_at_us=burst_at_us, seed=seed)


def test_a_burst_in_sampling_is_a_sampling_fault_and_matches_detect():
    rec = _recording(burst_at_us=400_100)
    res, _ = offline_reference(rec, TASK)
    pipeline = run_replay(rec, TASK)
    pipeline.close()
    faults = [f for f in pipeline.faults if f.kind == "sampling"]
    assert len(faults) == 1 and "burst" in faults[0].message
    # the same finding as the offline check of the same windows (the online side has no "rest")
    assert pipeline.sampling_warnings == [w for w in res.warnings if "burst" in w]
    assert pipeline.thresholds.raw == res.thresholds.raw >= 300  # used all the same


def test_quiet_sampling_gives_no_fault():
    rec = _recording()
    pipeline = run_replay(rec, TASK)
    pipeline.close()
    assert pipeline.sampling_warnings == []
    assert not [f for f in pipeline.faults if f.kind == "sampling"]
