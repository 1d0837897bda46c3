"""What a live view's .rrd must hold against the run log of the same run (the ROS nodes' view
tests: the view of a node equals its run log)."""

from __future__ import annotations

import numpy as np


def assert_rrd_equals_runlog(rrd, run) -> None:
    """Every window of ``run`` (a :class:`~evslip.runtime.runlog.RunLog` with one calibration
    and some MONITORING windows) is in the .rrd ``rrd``: the three counts at the same window
    ends, the thresholds on the monitored windows, the stage changes; nothing dropped."""
    from evslip.runtime.stages import Stage
    from evslip.viz import rerun_view as rv

    w = run.windows
    mon = w["stage"] == int(Stage.MONITORING)
    assert w.size > 100 and mon.any() and run.thresholds.size == 1
    scalars = rv.read_rrd_scalars(rrd)
    origin = int(w["start_us"][0])  # (the view's origin: the first event, the first window)
    for ch in ("raw", "edge", "corner"):
        times, values = scalars[f"counts/{ch}/count"]
        assert times.tolist() == (w["end_us"] - origin).tolist(), ch
        assert values.astype(np.int64).tolist() == w[ch].astype(np.int64).tolist(), ch
    th = run.thresholds[0]
    t_on, on = scalars["counts/raw/on"]
    assert t_on.tolist() == (w["end_us"][mon] - origin).tolist()
    assert np.allclose(on, max(float(th["raw"]), float(th["floor"])) * (1 + float(th["sbias"])))
    # the stage lane: a change wherever the windows' stage changes
    stage = w["stage"].astype(np.int64)
    change = np.flatnonzero(np.r_[True, stage[1:] != stage[:-1]])
    assert rv.read_rrd_states(rrd)["state/stage"] == [
        (int(w["start_us"][k]) - origin, Stage(int(stage[k])).name) for k in change]
    assert scalars["view/dropped"][1].max() == 0
