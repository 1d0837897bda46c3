"""The Rerun view's parts: the event image against a plain twin, the bounded queue that drops
(counted) instead of waiting, a failing view that leaves the loop alone, the missing extra, the
web viewer on 127.0.0.1. Every .rrd is written to a temporary folder and read back with Rerun's
own reader (no window, no browser)."""

from __future__ import annotations

import os
import socket
import sys
import urllib.request

import numpy as np
import pytest

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.errors import MissingDependencyError

pytest.importorskip("rerun")

from evslip.viz import rerun_view as rv  # noqa: E402

GEOM = SensorGeometry(24, 18)


def _events(n: int, seed: int, t_max: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(0, t_max, n))
    ev["x"] = rng.integers(0, GEOM.width, n)
    ev["y"] = rng.integers(0, GEOM.height, n)
    ev["p"] = rng.integers(0, 2, n)
    lab = rng.choice(np.array([0, 1, 2], dtype=np.int8), n, p=[0.7, 0.2, 0.1])
    return ev, lab


def naive_images(ev, lab, span_us, origin_us):
    """One event at a time: the pixel keeps the highest class, with the polarity of that
    class's latest event; one image per span (the spans between events are empty: none)."""
    out = {}
    for e, c in zip(ev, lab if lab is not None else [0] * len(ev), strict=True):
        k = (int(e["t"]) - origin_us) // span_us
        img = out.setdefault(k, np.zeros((GEOM.height, GEOM.width), dtype=np.uint8))
        cur = img[e["y"], e["x"]]
        cur_cls = (int(cur) - 1) // 2 if cur else -1
        if int(c) >= cur_cls:
            img[e["y"], e["x"]] = 2 * int(c) + 1 + int(e["p"])
    return [(origin_us + (k + 1) * span_us, img) for k, img in sorted(out.items())]


@pytest.mark.parametrize("labelled", [True, False])
def test_event_image_matches_naive_twin_in_any_chunking(labelled):
    ev, lab = _events(3000, seed=1)
    lab = lab if labelled else None
    expected = naive_images(ev, lab, 7_000, 0)
    for cuts in ([], [1, 2, 500, 1499, 1500, 2999], list(range(0, 3000, 37))):
        imager = rv.EventImager(GEOM, 7_000, 0)
        frames = []
        bounds = [0, *cuts, len(ev)]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            frames += imager.push(ev["t"][a:b], ev["x"][a:b], ev["y"][a:b], ev["p"][a:b],
                                  None if lab is None else lab[a:b])
        frames += imager.flush()
        assert [t for t, _ in frames] == [t for t, _ in expected]
        for (_, got), (_, want) in zip(frames, expected, strict=True):
            np.testing.assert_array_equal(got, want)
    if not labelled:
        assert max(int(img.max()) for _, img in expected) <= 2  # flat ON / OFF only


def test_event_image_corner_wins_and_far_edges():
    ev = np.zeros(4, dtype=EVENT_DTYPE)
    ev["t"] = [0, 1, 2, 3]
    ev["x"] = [GEOM.width - 1, GEOM.width - 1, 0, 0]
    ev["y"] = [GEOM.height - 1, GEOM.height - 1, 0, 0]
    ev["p"] = [1, 0, 0, 1]
    lab = np.array([2, 0, 1, 1], dtype=np.int8)  # a later flat event does not hide the corner
    imager = rv.EventImager(GEOM, 10, 0)
    assert imager.push(ev["t"], ev["x"], ev["y"], ev["p"], lab) == []
    (_, img), = imager.flush()
    assert img[GEOM.height - 1, GEOM.width - 1] == 6  # corner ON
    assert img[0, 0] == 4  # edge, polarity of its latest event (ON)
    assert np.count_nonzero(img) == 2


def test_full_queue_drops_and_counts_never_waits(tmp_path):
    rec = rv.open_recording(save=tmp_path / "v.rrd")
    view = rv.RerunView(rec, GEOM, window_us=500, span_ms=1.0, queue_size=3, start=False)
    ev, lab = _events(50, seed=2, t_max=10_000)
    for k in range(5):  # the thread is not started: the queue holds 3, the rest is dropped
        chunk = ev[k * 10:(k + 1) * 10]
        view.tap(chunk, lab[k * 10:(k + 1) * 10])
    assert view.dropped == {"events": 2, "windows": 0, "ft": 0, "truth": 0}
    report = view.close()
    rec.disconnect()
    assert report == {"dropped": {"events": 2, "windows": 0, "ft": 0, "truth": 0},
                      "error": None}
    images = rv.read_rrd_images(tmp_path / "v.rrd")
    # exactly the 30 events queued are drawn (1 ms spans from the first event), the rest not
    t0 = int(ev["t"][0])
    expected = naive_images(ev[:30], lab[:30], 1000, t0)
    assert [t for t, _ in images] == [t - t0 for t, _ in expected]  # (rrd: from the origin)
    for (_, got), (_, want) in zip(images, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    assert rv.read_rrd_scalars(tmp_path / "v.rrd")["view/dropped"][1][-1] == 2


def test_a_failing_view_leaves_the_loop_running(tmp_path):
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.runner import run
    from evslip.runtime.sources import ReplaySource
    from evslip.runtime.stages import TaskScript

    ev, _ = _events(20_000, seed=3, t_max=400_000)
    task = TaskScript(approach="baseline", sampling_us=100_000, grasp_us=0)
    pipeline = Pipeline(task, geometry=GEOM)
    rec = rv.open_recording(save=tmp_path / "v.rrd")
    view = rv.RerunView(rec, GEOM, window_us=task.window_us, flush_s=0.01)

    def broken(rows):
        raise RuntimeError("a viewer bug")

    view.logger.windows = broken
    watched = rv.watch(pipeline, view)
    from evslip.core import EventArray

    report = run(ReplaySource(EventArray(ev, GEOM), window_us=task.window_us), watched)
    assert report.status == "complete"
    assert pipeline.n_windows == 799  # every window processed (the last, cut short, is not)
    assert "a viewer bug" in watched.view_report["error"]
    assert watched.view_report["dropped"] == {"events": 0, "windows": 0, "ft": 0, "truth": 0}


def test_without_rerun_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'evslip\[view\]'"):
        rv.blueprint()


def test_no_destination_is_a_config_error():
    from evslip.errors import ConfigError

    with pytest.raises(ConfigError, match="somewhere to go"):
        rv.open_recording()


def test_web_viewer_serves_on_localhost_only():
    with rv.WebViewer() as viewer:
        viewer.wait_ready(timeout_s=60)
        with urllib.request.urlopen(f"http://127.0.0.1:{viewer.web_port}/", timeout=10) as r:
            assert r.status == 200
            assert b"<html" in r.read(4096).lower()
        import shutil
        import subprocess

        if shutil.which("ss") is None:
            return
        out = subprocess.run(["ss", "-ltn"], capture_output=True, text=True).stdout
        listening = [line for line in out.splitlines()
                     if f":{viewer.web_port} " in line or f":{viewer.grpc_port} " in line]
        assert listening and all("127.0.0.1:" in line for line in listening), listening
    assert viewer.process.poll() is not None  # stopped, and nothing listens any more
    for port in (viewer.web_port, viewer.grpc_port):
        with socket.socket() as s:
            assert s.connect_ex(("127.0.0.1", port)) != 0


def test_view_process_runs_at_idle_priority_and_from_an_unguarded_script(tmp_path):
    """The view process is a plain ``python -m`` child (a script without a main guard works:
    multiprocessing's spawn would have run it again), every thread at ``SCHED_IDLE`` once
    open (``nice 19`` where it could not leave that policy again), and the whole run is in
    its file."""
    import subprocess

    from evslip.viz import priority

    expected = "idle" if priority.can_leave_idle() else "nice 19"
    script = tmp_path / "unguarded.py"
    script.write_text(f"""
import os, numpy as np
from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.runtime.pipeline import Pipeline
from evslip.runtime.runner import run
from evslip.runtime.sources import ReplaySource
from evslip.runtime.stages import TaskScript
from evslip.core import EventArray
from evslip.viz import rerun_view as rv
geom = SensorGeometry(24, 18)
rng = np.random.default_rng(4)
ev = np.zeros(20000, dtype=EVENT_DTYPE)
ev["t"] = np.sort(rng.integers(0, 400000, ev.size))
ev["x"] = rng.integers(0, 24, ev.size); ev["y"] = rng.integers(0, 18, ev.size)
ev["p"] = rng.integers(0, 2, ev.size)
task = TaskScript(approach="baseline", sampling_us=100000, grasp_us=0)
view = rv.RerunView(rv.Destination(save={str(tmp_path / 'v.rrd')!r}), geom, window_us=500,
                    queue_size=1 << 16)  # (the whole run: its items wait in the queue)
tids = os.listdir(f"/proc/{{view._process.pid}}/task")
print("priority", view.priority)
print("nice", sorted({{os.getpriority(os.PRIO_PROCESS, int(t)) for t in tids}}))
print("idle", sorted({{os.sched_getscheduler(int(t)) == os.SCHED_IDLE for t in tids}}))
watched = rv.watch(Pipeline(task, geometry=geom), view)
report = run(ReplaySource(EventArray(ev, geom), window_us=500), watched)
print("status", report.status, watched.view_report)
""")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "status complete {'dropped': {'events': 0, 'windows': 0, 'ft': 0, 'truth': 0}, " \
           "'error': None}" in out.stdout
    assert f"priority {expected}" in out.stdout, out.stdout
    assert "nice [19]" in out.stdout, out.stdout  # every thread, Rerun's too
    assert f"idle [{expected == 'idle'}]" in out.stdout, out.stdout
    counts = rv.read_rrd_scalars(tmp_path / "v.rrd")["counts/raw/count"]
    assert counts[0].size == 799 and counts[1].sum() > 0


def test_lift_brings_an_idle_view_process_back_to_the_normal_policy():
    """At the end of a run the loop's process lifts the view process from ``SCHED_IDLE`` to
    the normal policy (nice 19 kept): at the idle policy, behind busy cores, it would get
    almost no CPU to finish its file. Every thread, those it started after lowering too."""
    import subprocess

    from evslip.viz import priority

    if not priority.can_leave_idle():
        pytest.skip("this process may not leave SCHED_IDLE (no CAP_SYS_NICE, RLIMIT_NICE 0)")
    child = subprocess.Popen([sys.executable, "-c", """
import sys, threading, time
from evslip.viz import priority
print(priority.lowest_priority(), flush=True)
threading.Thread(target=time.sleep, args=(60,), daemon=True).start()  # (started after)
print("thread", flush=True)
sys.stdin.read()
"""], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "idle"
        assert child.stdout.readline().strip() == "thread"
        tids = [int(t) for t in os.listdir(f"/proc/{child.pid}/task")]
        assert len(tids) >= 2
        assert {os.sched_getscheduler(t) for t in tids} == {os.SCHED_IDLE}
        priority.lift(child.pid)
        assert {os.sched_getscheduler(t) for t in tids} == {os.SCHED_OTHER}
        assert {os.getpriority(os.PRIO_PROCESS, t) for t in tids} == {19}
    finally:
        child.kill()
        child.wait()


def test_a_view_process_started_by_a_real_time_loop_leaves_the_real_time_policy(tmp_path):
    """A node run with ``chrt -f`` (as docs/ros2.md advises) passes SCHED_FIFO on to its
    children: the view process goes back to the normal policy at once, whatever priority it
    takes then (at FIFO it would be the loop's equal, and could hold a core from it)."""
    import subprocess

    try:
        out = subprocess.run(["chrt", "-f", "1", sys.executable, "-c", f"""
import os
from evslip.core import SensorGeometry
from evslip.viz import rerun_view as rv
print(os.sched_getscheduler(0) == os.SCHED_FIFO, flush=True)
view = rv.RerunView(rv.Destination(save={str(tmp_path / 'v.rrd')!r}), SensorGeometry(24, 18),
                    window_us=500, low_priority=False)  # (idle would also end FIFO)
tids = os.listdir(f"/proc/{{view._process.pid}}/task")
print(sorted({{os.sched_getscheduler(int(t)) == os.SCHED_FIFO for t in tids}}), flush=True)
print(view.close())
"""], capture_output=True, text=True, timeout=60)
    except FileNotFoundError:
        pytest.skip("no chrt")
    if out.returncode != 0 and "failed to set pid" in out.stderr:
        pytest.skip("this process may not use SCHED_FIFO")
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[:2] == ["True", "[False]"], out.stdout


def test_a_stopped_view_process_never_holds_up_the_loop(tmp_path):
    """The view process frozen (SIGSTOP) for the whole run: the loop still processes every
    window, as fast as without a view; the view's queues fill and drop, counted; once it
    runs again, closing writes what it holds and the file has the windows it was given."""
    import signal

    from evslip.core import EventArray
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.sources import ReplaySource
    from evslip.runtime.stages import TaskScript

    ev, _ = _events(1_600_000, seed=5, t_max=4_000_000)  # 8000 windows, 21 MB of events
    task = TaskScript(approach="baseline", sampling_us=100_000, grasp_us=0)
    pipeline = Pipeline(task, geometry=GEOM)
    view = rv.RerunView(rv.Destination(save=str(tmp_path / "v.rrd")), GEOM,
                        window_us=task.window_us, queue_size=1000, flush_s=0.01,
                        ring_events=100_000)  # (1.6 M events: the ring fills too)
    watched = rv.watch(pipeline, view)
    os.kill(view._process.pid, signal.SIGSTOP)
    try:  # (the runner's loop, without its close: that waits for the view to finish)
        for packet in ReplaySource(EventArray(ev, GEOM), window_us=task.window_us):
            watched.feed(packet.events, until_us=packet.until_us)
    finally:
        os.kill(view._process.pid, signal.SIGCONT)
    watched.finish()
    watched.close()
    assert pipeline.n_windows == 7999  # every window processed (the last, cut short, is not)
    dropped = watched.view_report["dropped"]
    assert watched.view_report["error"] is None
    assert dropped["events"] > 0  # (the ring is full; the steps' columns fit the socket)
    counts = rv.read_rrd_scalars(tmp_path / "v.rrd")["counts/raw/count"]
    # (a dropped step is a window, or a step with a stage change and no window)
    assert 0 < counts[0].size and 7999 <= counts[0].size + dropped["windows"] <= 8001
    images = rv.read_rrd_images(tmp_path / "v.rrd")  # (of the chunks the ring held)
    assert 0 < len(images) < 4_000_000 // 20_000  # (20 ms images of 4 s)


def test_a_failure_of_the_views_own_code_stops_the_view_not_the_loop(tmp_path, monkeypatch):
    """An exception in the hand-over (here the batch encoder) on the loop's thread: the loop
    processes every window, the view stops and reports the error at close, which still
    ends the view process."""
    from evslip.core import EventArray
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.sources import ReplaySource
    from evslip.runtime.stages import TaskScript

    ev, _ = _events(40_000, seed=8, t_max=1_000_000)
    task = TaskScript(approach="baseline", sampling_us=100_000, grasp_us=0)
    pipeline = Pipeline(task, geometry=GEOM)
    view = rv.RerunView(rv.Destination(save=str(tmp_path / "v.rrd")), GEOM,
                        window_us=task.window_us, flush_s=0.0, low_priority=False)
    watched = rv.watch(pipeline, view)

    def fails(payload):
        raise RuntimeError("boom")

    monkeypatch.setattr(rv, "_encode_batch", fails)
    for packet in ReplaySource(EventArray(ev, GEOM), window_us=task.window_us):
        watched.feed(packet.events, until_us=packet.until_us)
    watched.finish()
    watched.close()
    assert pipeline.n_windows == 1999
    assert "boom" in watched.view_report["error"]
    assert view._process.returncode is not None and view._ring is None
