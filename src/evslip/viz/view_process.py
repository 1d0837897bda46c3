"""The view process of :class:`evslip.viz.rerun_view.RerunView`: ``python -m
evslip.viz.view_process FD [--normal-priority]``.

Started with :func:`subprocess.Popen` and a socket pair (not :mod:`multiprocessing`, whose
spawned children import the parent's main module: a script without an ``if __name__ ==
"__main__"`` guard would run again in them). ``FD`` is the child's end of the socket. Every
message is a strict-JSON header followed by raw byte buffers (their lengths in the header):
``init`` (the destination and the logger's settings, field by field), then ``batch`` messages,
then ``end`` (see :func:`evslip.viz.rerun_view._view_process`). Nothing is unpickled or
evaluated: a message that is not such a header is refused and the process ends, exit code 1.
"""

from __future__ import annotations

import signal
import sys
from multiprocessing.connection import Connection


def lowest_priority() -> None:
    """Lower every thread of this process (Rerun's included) to ``nice 19``, the least CPU
    share the normal scheduler gives: about 1.5 % of a core beside one busy nice-0 task, so
    the loop keeps its cores and, when the machine is busy, the view falls behind and its
    queue drops, counted. Called once the destination is open: the imports and Rerun's start
    run at normal priority (at nice 19 behind two busy cores they took minutes).

    Not ``SCHED_IDLE``: that gets no CPU at all while anything else runs; behind two busy
    loops on this 2-core machine the view process did not even start within 60 s.
    On Linux the nice value is per thread: each thread of ``/proc/self/task`` is set (a thread
    they start later inherits it)."""
    import os

    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, 19)
        except (AttributeError, OSError):  # (another platform, or a thread gone)
            pass


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # Ctrl-C reaches the whole foreground process group: the loop's process then finishes
    # its run and ends this one (``end``, or its socket closing); dying here first would lose
    # the last batches.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn = Connection(int(argv[0]))
    from evslip.viz.rerun_view import _view_process

    low = "--normal-priority" not in argv[1:]
    return _view_process(conn, on_open=lowest_priority if low else None)


if __name__ == "__main__":
    sys.exit(main())
