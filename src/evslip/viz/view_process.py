"""The view process of :class:`evslip.viz.rerun_view.RerunView`: ``python -m
evslip.viz.view_process FD [--normal-priority]``.

Started with :func:`subprocess.Popen` and a socket pair (not :mod:`multiprocessing`, whose
spawned children import the parent's main module: a script without an ``if __name__ ==
"__main__"`` guard would run again in them). ``FD`` is the child's end of the socket. Every
message is length-prefixed frames: a strict-JSON header, then raw byte buffers (their lengths
in the header):
``init`` (the destination, the logger's settings, field by field, and the shared event ring's
descriptors, which this process inherits: :mod:`evslip.viz.event_ring`), then ``batch``
messages (the ring's ranges to read), then ``end`` (see
:func:`evslip.viz.rerun_view._view_process`). Nothing is unpickled or
evaluated: a message that is not such a header is refused and the process ends, exit code 1.
"""

from __future__ import annotations

import signal
import socket
import sys

from evslip.viz.priority import lowest_priority, normal_scheduling


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    normal_scheduling()
    # Ctrl-C reaches the whole foreground process group: the loop's process then finishes
    # its run and ends this one (``end``, or its socket closing); dying here first would lose
    # the last batches.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sock = socket.socket(fileno=int(argv[0]))
    sock.setblocking(True)
    from evslip.viz.rerun_view import _view_process

    low = "--normal-priority" not in argv[1:]
    try:
        return _view_process(sock, on_open=lowest_priority if low else None)
    finally:
        sock.close()


if __name__ == "__main__":
    sys.exit(main())
