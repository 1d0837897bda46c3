"""How the view process is scheduled beside the control loop (Linux; elsewhere a no-op).

The view process (:mod:`evslip.viz.view_process`) leaves any real-time policy it inherits
(:func:`normal_scheduling`), runs at ``SCHED_IDLE`` while the run lasts
(:func:`lowest_priority`), and is lifted back to the normal policy by the loop's process when
the run ends (:func:`lift`), so it can finish its file on a busy machine. Measured effect on
the loop: docs/benchmarks/view.md.
"""

from __future__ import annotations

import os
import threading

__all__ = ["lowest_priority", "can_leave_idle", "lift", "normal_scheduling"]


def lowest_priority() -> str:
    """Lower every thread of this process (Rerun's included) as far as it can come back:
    ``SCHED_IDLE`` when this process may leave it again (:func:`can_leave_idle`; the loop's
    process lifts it at the end, :func:`lift`), else ``nice 19``. Returns which
    (``"idle"`` or ``"nice 19"``). Called once the destination is open: the imports and
    Rerun's start run at normal priority (behind two busy cores they took minutes at nice 19,
    and never ran at ``SCHED_IDLE``).

    Why ``SCHED_IDLE``: the kernel preempts an idle-policy thread as soon as a normal one
    wakes; a ``nice 19`` thread on the core the loop wakes on keeps it until its slice ends
    (EEVDF's run-to-parity: 1-2 ms stalls of the loop, measured, docs/benchmarks/view.md).
    An idle-policy thread gets no CPU while anything else runs, so the view falls behind and
    its queue drops, counted, and it must not stay idle when the run ends, or closing would
    wait for a CPU it never gets: hence the lift (and ``nice 19`` where it is not allowed:
    an unprivileged process leaves ``SCHED_IDLE`` only within ``RLIMIT_NICE``).
    On Linux the policy and the nice value are per thread: each thread of
    ``/proc/self/task`` is set (a thread they start later inherits it)."""
    tids = _tids("self")
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, 19)
        except (AttributeError, OSError):  # (another platform, or a thread gone)
            pass
    if not can_leave_idle():
        return "nice 19"
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
        except OSError:  # (a thread gone)
            pass
    return "idle"


def _tids(pid: int | str) -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return [0] if pid == "self" else []


def can_leave_idle() -> bool:
    """Whether a thread of this process can go from ``SCHED_IDLE`` back to the normal policy
    (root, ``CAP_SYS_NICE``, or ``RLIMIT_NICE`` >= 1): tried on a thread of its own."""
    if not hasattr(os, "SCHED_IDLE"):
        return False
    result: list[bool] = []

    def probe() -> None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, 19)
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            result.append(True)
        except OSError:
            result.append(False)

    thread = threading.Thread(target=probe, name="evslip-view-probe")
    thread.start()
    thread.join()
    return bool(result and result[0])


def lift(pid: int) -> None:
    """(Called by the loop's process when the run ends) every thread of view process ``pid``
    from ``SCHED_IDLE`` back to the normal policy at ``nice 19``: it then gets its share of
    a busy machine and finishes the file."""
    for tid in _tids(pid):
        try:
            if os.sched_getscheduler(tid) == os.SCHED_IDLE:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:  # (a thread gone, or not allowed after all: closing waits)
            pass


def normal_scheduling() -> None:
    """Leave a real-time policy the loop's process has (a node started with ``chrt -f``, as
    docs/ros2.md advises, passes it on to its children): at ``SCHED_FIFO`` the view would
    compete with the loop as its equal, and could keep a core from it. Every thread (the
    package's imports may have started some, e.g. numpy's BLAS pool)."""
    if not hasattr(os, "sched_getscheduler"):  # (another platform)
        return
    for tid in _tids("self"):
        try:
            if os.sched_getscheduler(tid) not in (os.SCHED_OTHER, os.SCHED_IDLE):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:  # (a thread gone)
            pass
