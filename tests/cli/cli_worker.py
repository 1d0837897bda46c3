"""Run ``evslip`` commands in one long-lived child process, each with a timeout.

Starting Python (and numba, h5py, matplotlib) per command costs about a second; a worker that
reads one JSON request per line and answers with the exit code and the captured output makes
many command runs cheap, while a command that hangs (a FIFO opened for writing blocks until a
reader comes) is still caught: the parent waits with a timeout and kills the child.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
from dataclasses import dataclass

_WORKER = r"""
import contextlib, io, json, os, resource, sys
proto = os.fdopen(os.dup(1), "w")
from evslip.cli.main import main
proto.write("ready\n"); proto.flush()
for line in sys.stdin:
    req = json.loads(line)
    out, err = io.StringIO(), io.StringIO()
    old = resource.getrlimit(resource.RLIMIT_FSIZE)
    try:
        if req.get("fsize") is not None:   # a "full disk": writes past this size fail (EFBIG)
            resource.setrlimit(resource.RLIMIT_FSIZE, (req["fsize"], old[1]))
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(req["argv"])
            except BaseException as exc:  # what main let through: a bug
                import traceback
                err.write("Traceback (escaped main)\n" + traceback.format_exc())
                rc = -1
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, old)
    proto.write(json.dumps({"rc": rc, "out": out.getvalue(), "err": err.getvalue()}) + "\n")
    proto.flush()
"""


@dataclass
class Result:
    rc: int | None  # None: timed out (the worker was killed)
    out: str
    err: str


class CliWorker:
    """``run(argv)`` -> :class:`Result`; a timed-out command kills the worker (a new one is
    started for the next command)."""

    def __init__(self, cwd: str | None = None) -> None:
        self.cwd = cwd
        self.proc: subprocess.Popen | None = None

    def _start(self) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-X", "faulthandler", "-c", _WORKER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=None if os.environ.get("CLI_WORKER_STDERR") else subprocess.DEVNULL,
                                     text=True, env=env, cwd=self.cwd, start_new_session=True)
        line = self._readline(120)
        assert line == "ready\n", f"the CLI worker did not start: {line!r}"

    def _readline(self, timeout: float) -> str | None:
        assert self.proc is not None and self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            return None
        return self.proc.stdout.readline()

    def run(self, argv: list[str], *, timeout: float = 60.0, fsize: int | None = None) -> Result:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        assert self.proc is not None and self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"argv": [str(a) for a in argv], "fsize": fsize}) + "\n")
        self.proc.stdin.flush()
        line = self._readline(timeout)
        if not line:
            self.close()
            return Result(None, "", f"timed out after {timeout} s (or the worker died)")
        doc = json.loads(line)
        return Result(doc["rc"], doc["out"], doc["err"])

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            self.proc = None
