"""``evslip run``: a recording through the loop, the summary, the log; Ctrl-C stops cleanly."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from evslip.cli.main import main
from evslip.io import write_events
from evslip.runtime.runlog import read_runlog
from runtime.synthetic import slip_recording

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "slip.npy"
    write_events(path, slip_recording(seed=3))
    return path


def test_run_a_recording(recording, tmp_path, capsys):
    log = tmp_path / "run.h5"
    code = main(["run", str(recording), "--sampling-s", "0.3", "--grasp-s", "0",
                 "--min-force", "5", "--log", str(log), "--json", "--quiet"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "complete" and out["episodes"] == 1 and out["commands"] == 2
    assert out["windows"] == 1199 and out["latency"]["processing"]["n"] == 1199
    got = read_runlog(log)
    assert got.status == "complete" and got.windows.size == 1199
    assert got.task["sampling_us"] == 300_000 and got.source["format"] == "npy"
    assert [int(s) for s in got.stages["stage"]] == [1, 2, 3, 4]


def test_run_on_two_threads_gives_the_same_run(recording, tmp_path, capsys):
    runs = []
    for threads in ("1", "2"):
        log = tmp_path / f"run{threads}.h5"
        assert main(["run", str(recording), "--sampling-s", "0.3", "--grasp-s", "0",
                     "--min-force", "5", "--threads", threads, "--log", str(log), "--json",
                     "--quiet"]) == 0
        out = json.loads(capsys.readouterr().out)
        got = read_runlog(log)
        runs.append((out["episodes"], out["commands"], got.windows["edge"].tolist(),
                     got.windows["corner"].tolist(), got.commands["force_pct"].tolist()))
    assert runs[0] == runs[1] and runs[0][0] == 1
    assert main(["run", str(recording), "--threads", "3"]) == 2
    assert "--threads" in capsys.readouterr().err
    assert main(["run", str(recording), "--threads", "2", "--approach", "baseline"]) == 2
    assert "uses no feature detector" in capsys.readouterr().err


def test_run_refuses_bad_options(recording, capsys):
    assert main(["run", str(recording), "--speed", "fast"]) == 2
    assert "--speed" in capsys.readouterr().err
    assert main(["run", str(recording), "--gripper", "sim"]) == 2
    assert "sim:NAME" in capsys.readouterr().err


#: Bounds that only catch a hang (the machine may be loaded): nothing here is timed.
HANG_S = 120


def test_ctrl_c_stops_and_flushes_the_log(recording, tmp_path):
    # stderr is a terminal, so the run prints its progress line (windows done so far): Ctrl-C
    # comes once some windows are done, whatever the start-up took; at 0.02 x real time the
    # 0.6 s recording takes 30 s, so it is stopped in the middle
    import pty

    log = tmp_path / "run.h5"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "evslip", "run", str(recording), "--speed", "0.02",
         "--sampling-s", "0.3", "--grasp-s", "0", "--log", str(log)],
        stdout=subprocess.PIPE, stderr=slave, env=env, cwd=REPO, start_new_session=True)
    os.close(slave)
    err = bytearray()
    progressed = threading.Event()

    def read_terminal():  # (always drained: a full terminal would block the run)
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the run has ended (EIO)
                return
            if not chunk:
                return
            err.extend(chunk)
            if re.search(rb"Ctrl-C stops.*windows +[1-9]", bytes(err), re.S):
                progressed.set()

    reader = threading.Thread(target=read_terminal, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + HANG_S
        while not progressed.wait(0.1):
            assert proc.poll() is None and time.monotonic() < deadline, bytes(err)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=HANG_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(HANG_S)
        os.close(master)
    assert proc.returncode == 130, bytes(err).decode(errors="replace")
    assert out.decode().startswith("interrupted:")
    got = read_runlog(log)
    assert got.status == "interrupted"
    assert 0 < got.windows.size < 1199   # stopped in the middle, what was done is there
    assert got.summary["windows"] == got.windows.size
