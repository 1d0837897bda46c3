"""evslip-ros2's ``view`` parameter (the live Rerun view) against the real ROS 2 middleware.

The node is started with ``view: <tmp>/node.rrd`` and a run log, fed the shared libcaer_cmp
bag by the player of ``test_ros2_node.py`` (same helpers, own ROS domain), and stopped with
SIGINT: the .rrd, read back with Rerun's own reader, holds every window of the node's run log
(counts, stage changes, thresholds), nothing dropped, and the node's log reports the view.
A bad ``view`` value stops the node at its start (exit 2, the reason printed)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from tests.ros2.test_ros2_node import (
    DATA,
    GRASP_US,
    MIN_FORCE,
    SAMPLING_US,
    _env,
    _outputs,
    _write_frames,
    bag_frames,
    needs_ros2,
    run_node,
)
from tests.ros2.test_ros2_node import Domain as _Domain
from tests.viz.view_checks import assert_rrd_equals_runlog

pytestmark = pytest.mark.ros2


@needs_ros2
def test_node_view_rrd_equals_its_run_log(tmp_path):
    pytest.importorskip("rerun")
    from evslip.runtime.runlog import read_runlog

    folder = DATA / "test_events_2"
    if not folder.is_dir():
        pytest.skip(f"{folder} is not there (../shared/data)")
    frames, geometry, _ = bag_frames(folder)
    _write_frames(tmp_path / "frames.bin", frames)
    rrd, log = tmp_path / "node.rrd", tmp_path / "node_run.h5"
    params = {"sampling_us": SAMPLING_US, "grasp_us": GRASP_US,
              "min_force_pct": MIN_FORCE, "qos_reliability": "reliable",
              "stall_timeout_s": 60.0, "log": str(log), "view": str(rrd),
              "width": geometry.width, "height": geometry.height}
    plan = {"qos": "reliable", "type": "packet", "topic": "/event_camera/events",
            "frames": str(tmp_path / "frames.bin"),
            "steps": [{"publish": [0, len(frames)]}, {"wait_stage": "MONITORING", "count": 1},
                      {"sleep": 1.0}]}
    got, code = run_node(tmp_path, params, plan)
    assert code == 0, _outputs(tmp_path)
    run = read_runlog(log)
    node_out = (tmp_path / "node.out").read_text(errors="replace")
    assert f"view: 0 item(s) dropped; saved to {rrd}" in node_out, _outputs(tmp_path)
    assert_rrd_equals_runlog(rrd, run)


@needs_ros2
def test_a_bad_view_value_stops_the_node_at_its_start(tmp_path):
    domain = _Domain()
    try:
        out = subprocess.run([sys.executable, "-m", "evslip.ros2.node", "--ros-args", "-p",
                              "view:=wbe"], env=_env(tmp_path, domain), cwd=tmp_path,
                             capture_output=True, text=True, timeout=60)
    finally:
        domain.release()
    assert out.returncode == 2, out.stdout + out.stderr
    assert "view must be '' (none), 'web', 'native' or an .rrd path, got 'wbe'" in out.stderr
