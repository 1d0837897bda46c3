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
    """Run this process (and the threads Rerun starts in it) only on CPU time nothing else
    wants: ``SCHED_IDLE`` on Linux, else ``nice 19``. The loop's process keeps its cores; when
    the machine is busy the view falls behind, and its queue drops, counted."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return
    except (AttributeError, OSError):
        pass
    try:
        os.nice(19)
    except (AttributeError, OSError):
        pass


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # Ctrl-C reaches the whole foreground process group: the loop's process then finishes
    # its run and ends this one (``end``, or its socket closing); dying here first would lose
    # the last batches.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if "--normal-priority" not in argv[1:]:
        lowest_priority()  # (before Rerun is imported: its threads inherit the policy)
    conn = Connection(int(argv[0]))
    from evslip.viz.rerun_view import _view_process

    return _view_process(conn)


if __name__ == "__main__":
    sys.exit(main())
