"""evslip-ros's ``~view`` parameter (the live Rerun view) against a real ROS 1 master.

roscore on a free port, the node with ``_view:=<tmp>/node.rrd`` and a run log (no sensor size:
the session, and with it the view, starts at the first event message), the shared ROS 1 bag
``test_events_1.bag`` (EVT3 ``event_camera_msgs/EventPacket``) played as recorded by the
packet player of ``test_ros1_tools.py``, then SIGINT: the .rrd, read back with Rerun's own
reader, holds every window of the node's run log (counts, thresholds, stage changes), nothing
dropped, and the node's output reports the view. A bad ``~view`` stops the node at its start
(exit 2). Every process is stopped by its PID in ``finally``; skipped without Debian's ROS."""

from __future__ import annotations

import subprocess
import sys

import pytest
from tests.ros.test_ros1_tools import (
    BAG,
    GRASP_US,
    REPO,
    SAMPLING_US,
    _ros_missing,
    _stop,
    play_bag,
    start_roscore,
)
from tests.viz.view_checks import assert_rrd_equals_runlog

pytestmark = pytest.mark.ros


@pytest.fixture
def ros(tmp_path):
    reason = _ros_missing()
    if reason:
        pytest.skip(reason)
    core, env = start_roscore(tmp_path)
    try:
        yield env
    finally:
        _stop(core)


def test_node_view_rrd_equals_its_run_log(tmp_path, ros):
    pytest.importorskip("rerun")
    if not BAG.exists():
        pytest.skip(f"{BAG} is not there (../shared/data)")
    from evslip.io import read_events
    from evslip.runtime.runlog import read_runlog

    t = read_events(BAG).events["t"]
    t0, t_last = int(t[0]), int(t[-1])
    wait_end = t0 + (t_last - t0) // 500 * 500  # the last window the data close
    rrd, log = tmp_path / "node.rrd", tmp_path / "node_run.h5"
    node = None
    node_out = open(tmp_path / "node.out", "wb")
    try:
        node = subprocess.Popen(
            [sys.executable, "-m", "evslip.ros.node", "__name:=evslip",
             "_events_type:=packet", "_events_topic:=/event_camera/events",
             f"_sampling_us:={SAMPLING_US}", f"_grasp_us:={GRASP_US}", "_min_force_pct:=10.0",
             "_stall_timeout_s:=60.0", f"_log:={log}", f"_view:={rrd}"],
            env=ros, cwd=REPO, stdout=node_out, stderr=subprocess.STDOUT,
            start_new_session=True)
        play_bag(tmp_path, ros, wait_end)
        _stop(node, timeout=60)
        assert node.returncode == 0, (tmp_path / "node.out").read_text()
    finally:
        _stop(node)
        node_out.close()
    text = (tmp_path / "node.out").read_text(errors="replace")
    assert f"view: 0 item(s) dropped; saved to {rrd}" in text, text[-3000:]
    run = read_runlog(log)
    assert int(run.windows["start_us"][0]) == t0  # (the view's origin: the first event)
    assert_rrd_equals_runlog(rrd, run)


def test_a_bad_view_value_stops_the_node_at_its_start(tmp_path, ros):
    out = subprocess.run([sys.executable, "-m", "evslip.ros.node", "__name:=evslip",
                          f"_view:={tmp_path / 'no_such_folder' / 'v.rrd'}"], env=ros,
                         cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "view: the folder of" in out.stderr and "does not exist" in out.stderr
