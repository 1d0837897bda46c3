"""Without a ROS master, `evslip run ros:...` and `evslip-ros` fail fast with a clear error.

rospy.init_node alone would log "Unable to register with master node ... Will keep trying" and
block forever; evslip asks the master for its PID with a socket timeout first.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from evslip.errors import SourceError
from evslip.runtime.ros1_env import check_master, rospy_available

REPO = Path(__file__).resolve().parents[2]
#: Bounds that only catch a hang (an evslip that waits for the master forever); on a loaded
#: machine the start-up alone can take many seconds, so no test measures how long it took.
#: "Fast" is shown instead by the error naming the configured timeout.
HANG_S = 120

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not rospy_available(),
                                 reason="rospy is not importable (Debian: apt-get install "
                                        "ros-core python3-rospy)")]


def _unused_port() -> int:
    """A 127.0.0.1 port nothing listens on (bound, read, released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(uri: str) -> dict[str, str]:
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_IP="127.0.0.1", EVSLIP_ROS_MASTER_TIMEOUT_S="2")
    env.pop("ROS_HOSTNAME", None)
    return env


@pytest.mark.parametrize("command", [
    [sys.executable, "-m", "evslip.cli.main", "run", "ros:/dvs/events"],
    [sys.executable, "-m", "evslip.ros.node"],
], ids=["evslip-run", "evslip-ros"])
def test_no_master_is_a_clear_error_within_seconds(command, tmp_path):
    uri = f"http://127.0.0.1:{_unused_port()}"
    env = _env(uri)
    env["ROS_HOME"] = str(tmp_path)
    try:
        proc = subprocess.run(command, env=env, cwd=REPO, capture_output=True, text=True,
                              timeout=HANG_S)
    except subprocess.TimeoutExpired:  # subprocess.run has killed it by its PID
        pytest.fail(f"no error within {HANG_S} s: it waits for the master instead of failing")
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stderr.startswith("error: "), proc.stderr
    assert f"ROS_MASTER_URI={uri} within 2 s" in proc.stderr  # the check, with its timeout
    assert "Traceback" not in proc.stderr


def test_a_silent_master_times_out():
    """A port that accepts connections but never answers: the socket timeout, not a hang."""
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        uri = f"http://127.0.0.1:{silent.getsockname()[1]}"
        raised = []

        def check():
            try:
                check_master(uri, timeout_s=0.5)
            except SourceError as exc:
                raised.append(str(exc))

        checker = threading.Thread(target=check, daemon=True)
        checker.start()
        checker.join(HANG_S)
        assert not checker.is_alive(), f"check_master hung for {HANG_S} s"
        assert len(raised) == 1 and "within 0.5 s" in raised[0], raised
        assert "timed out" in raised[0], raised  # the socket's timeout ended it


def test_master_uri_argument_and_bad_uri():
    with pytest.raises(SourceError, match="not an http"):
        check_master("localhost:11311")
    port = _unused_port()
    with pytest.raises(SourceError, match=f"ROS_MASTER_URI=http://127.0.0.1:{port}"):
        check_master(argv=["node", f"__master:=http://127.0.0.1:{port}"], timeout_s=1)
