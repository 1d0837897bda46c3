"""Per-window cost and latency of the online loop (evslip.runtime) at slip event rates.

For each stream (a synthetic marker slipping at a chosen event rate, and a real DAVIS 240C
recording when ../shared is there) and each feature detector, the stream is fed to
:class:`evslip.runtime.pipeline.Pipeline` one 500 us window per call (what a live camera
gives), as fast as possible, and the processing time of every window is measured
(features -> windows -> detection -> control -> safety -> sink), three ways:

- ``wall``: wall time of the feed call (perf_counter_ns);
- ``cpu``: CPU time of the thread during it (thread_time_ns): the wall time minus the time the
  thread waited for a core, i.e. our cost without the scheduling noise of a shared machine;
- ``ovh``: wall time minus the feature detector's (timed around its ``process``): the
  runtime + detection + control overhead per window.

Rows ``feature/harris x2`` run e-Harris on two threads (``Pipeline(feature_threads=2)``,
:mod:`evslip.features.threads`): there ``cpu`` is the calling thread's, which spins while it
waits for the worker, so it is ~ the wall time; the worker keeps the second core busy on top.

Each row is run ``--repeat`` times (default 3) and the minimum of each percentile is printed,
beside the target p99 < 100 us per window (issue 7, compared with the CPU p99), ``G p50``: the
p50 of the first runtime (four streaming objects per window, before the fused kernel), and the
offline baseline: ``evslip detect`` on the whole stream at once, per window.

Then one real-time replay (``speed=1``) gives the window-end -> result latency, and the deadline
misses (> 500 us). Same machine; the machine's load average is printed because other
processes share the two cores.

``--view`` measures the live Rerun view instead (issue 18, docs/benchmarks/view.md): the same
replays with and without :func:`evslip.viz.rerun_view.watch` (the view saving to a temporary
.rrd, its logging in its own process), runs alternated off / on / off again (the second "off"
is the control: what two identical setups differ by), the loop's wall time per window measured
around the call the runner makes (the view's hooks included), then ``--pairs`` rounds of
real-time replays (off / on / off again) for the window-end -> result latency, at the normal
policy and at ``SCHED_FIFO`` (medians, with a bootstrap interval of each difference), and with
``--interleaved N`` N long replays in which the view is switched on and off every 0.4 s (the
"on" segments' p99 against the "off" segments' of the same replay; a control switches
nothing). Target: p99 within 5 %.

Run: ``.venv/bin/python benchmarks/bench_runtime.py [--quick] [--repeat N] [--view [--pairs N]
[--interleaved N]]``
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import time
from pathlib import Path

import numpy as np

from evslip.core import DAVIS240C, EVENT_DTYPE, EventArray
from evslip.detection.pipeline import detect
from evslip.runtime.pipeline import Pipeline
from evslip.runtime.runner import realtime_gc, run
from evslip.runtime.sources import ReplaySource
from evslip.runtime.stages import TaskScript

TARGET_P99_US = 100.0
#: p50 per window before the fused kernel (the first runtime, same machine, docs/benchmarks).
PREVIOUS_P50_US = {
    ("synthetic slip 100k ev/s", "feature/harris"): 161.1,
    ("synthetic slip 100k ev/s", "feature/arcstar"): 145.6,
    ("synthetic slip 100k ev/s", "baseline"): 113.8,
    ("synthetic slip 200k ev/s", "feature/harris"): 190.6,
    ("synthetic slip 200k ev/s", "feature/arcstar"): 155.6,
    ("synthetic slip 200k ev/s", "baseline"): 114.4,
    ("synthetic slip 500k ev/s", "feature/harris"): 253.5,
    ("synthetic slip 500k ev/s", "feature/arcstar"): 170.7,
    ("synthetic slip 500k ev/s", "baseline"): 115.6,
    ("real shapes_rotation", "feature/harris"): 189.2,
    ("real shapes_rotation", "feature/arcstar"): 164.4,
    ("real shapes_rotation", "baseline"): 118.7,
}
SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


def slipping_marker(rate_eps: float, *, sampling_s: float = 0.2, slip_s: float = 1.0,
                    noise_eps: float = 20_000.0, seed: int = 0) -> EventArray:
    """Noise for ``sampling_s``, then a 40-px square outline bouncing up and down at 2000 px/s
    whose pixels fire at ``rate_eps`` events/s in total (plus the noise)."""
    rng = np.random.default_rng(seed)
    total_us = int((sampling_s + slip_s) * 1e6)
    n_noise = rng.poisson(noise_eps * total_us * 1e-6)
    cols = [np.column_stack([rng.integers(0, total_us, n_noise), rng.integers(0, 240, n_noise),
                             rng.integers(0, 180, n_noise), rng.integers(0, 2, n_noise)])]
    size, step_us = 40, 50
    per_step = rate_eps * step_us * 1e-6
    p_fire = min(1.0, per_step / (4 * size))
    x0 = 100
    for k in range(int(slip_s * 1e6) // step_us):
        t = int(sampling_s * 1e6) + k * step_us
        travel = (2000.0 * k * step_us * 1e-6) % 260.0
        top = int(10 + (travel if travel < 130 else 260 - travel))
        xs = np.arange(x0, x0 + size)
        ys = np.arange(top, top + size)
        outline = np.concatenate([np.column_stack([xs, np.full(size, top + size - 1)]),
                                  np.column_stack([xs, np.full(size, top)]),
                                  np.column_stack([np.full(size, x0), ys]),
                                  np.column_stack([np.full(size, x0 + size - 1), ys])])
        fire = rng.random(outline.shape[0]) < p_fire
        m = int(fire.sum())
        if m:
            cols.append(np.column_stack([t + rng.integers(0, step_us, m), outline[fire],
                                         rng.integers(0, 2, m)]))
    a = np.concatenate(cols)
    a = a[np.argsort(a[:, 0], kind="stable")]
    ev = np.zeros(a.shape[0], dtype=EVENT_DTYPE)
    ev["t"], ev["x"], ev["y"], ev["p"] = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    return EventArray(ev, DAVIS240C, {"format": "synthetic"})


class TimedFeatures:
    """Wraps a feature detector to time its ``process`` per call (the features' share of a
    window), so that the rest, the runtime + detection + control overhead, can be told apart."""

    def __init__(self, inner, geometry=None) -> None:
        if geometry is not None:  # Pipeline.warmup builds a spare as type(d)(config, geometry)
            inner = TimedFeatures.inner_type(inner, geometry)
        TimedFeatures.inner_type = type(inner)
        self.inner, self.config = inner, inner.config
        self.ns: list[int] = []

    def spare(self):
        return self.inner.spare()

    def start(self):
        self.inner.start()

    def close(self):
        self.inner.close()

    @property
    def t_last(self):
        return self.inner.t_last

    def label(self, events, t_floor=None):
        t0 = time.perf_counter_ns()
        out = self.inner.label(events, t_floor)
        self.ns.append(time.perf_counter_ns() - t0)
        return out

    def process(self, events):
        t0 = time.perf_counter_ns()
        out = self.inner.process(events)
        self.ns.append(time.perf_counter_ns() - t0)
        return out


def _viewed(pipeline: Pipeline, ea: EventArray, tmp: str):
    """``pipeline`` watched by a live Rerun view saving to a file in ``tmp`` (as ``evslip run
    --view-save``: the Rerun calls in the view process)."""
    from evslip.viz import rerun_view as rv

    dest = rv.Destination(save=os.path.join(tmp, f"view{time.monotonic_ns()}.rrd"))
    view = rv.RerunView(dest, ea.geometry, window_us=pipeline.task.window_us)
    return rv.watch(pipeline, view), view


def per_window(ea: EventArray, task: TaskScript, threads: int = 1,
               view_dir: str | None = None) -> dict[str, np.ndarray]:
    """Wall time, CPU time (thread_time_ns: not counting the time the thread was descheduled)
    and the overhead (wall minus the feature detector) of every monitored window, one window
    per feed call (``view_dir``: with the live view, saving there)."""
    features = None
    if task.approach != "baseline":
        from evslip.features import make_detector

        features = TimedFeatures(make_detector(task.detector, preset=task.preset,
                                               geometry=ea.geometry, threads=threads))
    pipeline = Pipeline(task, geometry=ea.geometry, feature_detector=features)
    target, rec = pipeline, None
    if view_dir is not None:
        target, rec = _viewed(pipeline, ea, view_dir)
    pipeline.warmup()
    packets = list(ReplaySource(ea, window_us=task.window_us))
    wall = np.empty(len(packets))
    cpu = np.empty(len(packets))
    feat = np.zeros(len(packets))
    pc, tt = time.perf_counter_ns, time.thread_time_ns
    realtime_gc()
    for i, pk in enumerate(packets):
        c0 = tt()
        w0 = pc()
        target.feed(pk.events, until_us=pk.until_us)
        w1 = pc()
        cpu[i] = tt() - c0
        wall[i] = w1 - w0
        if features is not None and features.ns:
            feat[i] = features.ns.pop()
            features.ns.clear()
    target.finish()
    target.close()
    if rec is not None:
        dropped = sum(target.view_report["dropped"].values())
        if dropped:
            print(f"  (the view dropped {dropped} item(s): {target.view_report['dropped']})")
    gc.unfreeze()
    skip = int(task.sampling_us // task.window_us)
    wall, cpu, feat = wall[skip:] / 1e3, cpu[skip:] / 1e3, feat[skip:] / 1e3
    return {"wall": wall, "cpu": cpu, "overhead": wall - feat, "feat": feat}


def offline_per_window(ea: EventArray, task: TaskScript) -> float:
    start = time.perf_counter()
    res = detect(ea, approach=task.approach, detector=task.detector, preset=task.preset,
                 window_us=task.window_us, sampling=(0, task.sampling_us / 1e6))
    return (time.perf_counter() - start) / len(res.windows) * 1e6


def view_pair(args) -> None:
    """The loop with and without the live view (issue 18): see the module docstring."""
    import tempfile

    streams = [("synthetic slip 200k ev/s", slipping_marker(200_000, slip_s=0.5 if args.quick
                                                            else 1.0), 200_000)]
    real = SHARED / "davis240c" / "shapes_rotation" / "events.txt"
    if real.exists() and not args.quick:
        from evslip.io import read_events

        streams.append(("real shapes_rotation (DAVIS 240C)", read_events(real), 10_000))
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} "
          f"(2 cores shared); {args.repeat} runs each, alternated, the minimum of each figure")
    header = (f"{'stream':<34}{'approach':<16}{'view':<10}{'wall50':>8}{'wall99':>8}{'cpu50':>8}"
              f"{'cpu99':>8}{'d wall99':>9}{'d cpu99':>9}")
    print(header)
    print("-" * len(header))
    with tempfile.TemporaryDirectory() as tmp:
        for name, ea, sampling_us in streams:
            for approach in ("feature", "baseline"):
                task = TaskScript(approach=approach, sampling_us=sampling_us, grasp_us=0,
                                  min_force_pct=5.0)
                # off / on / off again: the second "off" shows what two identical setups
                # differ by on this machine, the resolution of the comparison
                modes = ("off", "on", "off again")
                runs: dict[str, list] = {m: [] for m in modes}
                for _ in range(args.repeat):
                    for mode in modes:
                        runs[mode].append(per_window(ea, task, 1, tmp if mode == "on"
                                                     else None))
                figs = {v: {f"{k}{q}": min(float(np.percentile(r[k], q)) for r in rs)
                            for k in ("wall", "cpu") for q in (50, 99)}
                        for v, rs in runs.items()}
                base = figs["off"]
                label = approach if approach == "baseline" else f"{approach}/harris"
                for v in modes:
                    f = figs[v]
                    d = ((f"{(f['wall99'] / base['wall99'] - 1) * 100:>+8.1f}%"
                          f"{(f['cpu99'] / base['cpu99'] - 1) * 100:>+8.1f}%")
                         if v != "off" else "")
                    print(f"{name:<34}{label:<16}{v:<10}{f['wall50']:>8.1f}"
                          f"{f['wall99']:>8.1f}{f['cpu50']:>8.1f}{f['cpu99']:>8.1f}{d}")
        # Real-time replays: the latency from each window's end to its result.
        name, ea, _ = streams[0]
        for policy in ("normal", "fifo"):
            realtime_pairs(ea, name, tmp, args.pairs, policy)
        if args.interleaved:
            long = slipping_marker(200_000, slip_s=args.interleaved_s)
            for policy in ("normal", "fifo"):
                realtime_interleaved(long, tmp, args.interleaved, policy)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def _median_difference_interval(off: np.ndarray, on: np.ndarray, *, n: int = 4000,
                                level: float = 0.9) -> tuple[float, float]:
    """Bootstrap interval of median(on) - median(off) (resampling each side, seeded)."""
    rng = np.random.default_rng(18)
    d = (np.median(rng.choice(on, (n, on.size)), axis=1)
         - np.median(rng.choice(off, (n, off.size)), axis=1))
    lo, hi = np.percentile(d, [(1 - level) / 2 * 100, (1 + level) / 2 * 100])
    return float(lo), float(hi)


@contextlib.contextmanager
def _scheduling(policy: str, what: str):
    """This thread at ``policy`` for the block: ``normal`` as it is, ``fifo`` at
    ``SCHED_FIFO`` 10 (restored after); yields False (saying why) where that is not
    permitted."""
    if policy != "fifo":
        yield True
        return
    before = os.sched_getscheduler(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (AttributeError, OSError) as exc:
        print(f"{what} at SCHED_FIFO skipped: {exc}")
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, before, os.sched_param(0))


def realtime_pairs(ea: EventArray, name: str, tmp: str, pairs: int, policy: str) -> None:
    """``pairs`` rounds of three real-time replays (``speed=1``): without the view, with it,
    and without it again, at the normal policy or at ``SCHED_FIFO`` 10 (``chrt -f 10``, as
    docs/runtime.md advises for the robot; skipped where not permitted; the view process
    leaves it, see ``evslip.viz.priority.normal_scheduling``). The p99 of one ~2.4 s replay
    moves by tens of us from run to run on a shared machine, so the figures are medians over
    the rounds, with a bootstrap interval of their difference; the second run without the
    view gives the same difference for two identical setups, i.e. what this measurement can
    resolve at all."""
    task = TaskScript(sampling_us=200_000, grasp_us=0, min_force_pct=5.0)
    modes = ("off", "on", "off again")
    p99: dict[str, list[float]] = {m: [] for m in modes}
    misses: dict[str, list[int]] = {m: [] for m in modes}
    dropped = n_windows = 0
    with _scheduling(policy, "real-time replays") as allowed:
        if not allowed:
            return
        for _ in range(pairs):
            for mode in modes:
                pipeline = Pipeline(task, geometry=ea.geometry)
                target = pipeline
                if mode == "on":
                    target, _ = _viewed(pipeline, ea, tmp)
                run(ReplaySource(ea, speed=1.0, window_us=500), target)
                summary = pipeline.latency.summary()
                p99[mode].append(summary.to_dict()["latency"]["p99_us"])
                misses[mode].append(summary.deadline_misses)
                n_windows = len(pipeline.latency.latency_us)
                if mode == "on":
                    dropped += sum(target.view_report["dropped"].values())
    off = np.array(p99["off"])
    m_off = float(np.median(off))
    print(f"real-time window end -> result p99 ({name}, feature/harris, {policy} policy, "
          f"{pairs} rounds of off / on / off again; view dropped {dropped}):")
    for mode in modes:
        print(f"  {mode:<10} {' '.join(f'{v:.0f}' for v in p99[mode])} us")
    for mode in ("on", "off again"):
        other = np.array(p99[mode])
        lo, hi = _median_difference_interval(off, other)
        print(f"  {mode + ' vs off:':<18} median {float(np.median(other)):.1f} vs {m_off:.1f} us: "
              f"{(np.median(other) / m_off - 1) * 100:+.1f}% (90% interval {lo / m_off * 100:+.0f}%"
              f" to {hi / m_off * 100:+.0f}%); min {other.min():.0f} / {off.min():.0f} us; "
              f"deadline misses (> 500 us) median {float(np.median(misses[mode])):.0f} / "
              f"{float(np.median(misses['off'])):.0f} of {n_windows} windows")


class _Toggled:
    """A pipeline watched by a live view only in every second ``segment_us`` of event time
    (the "on" segments; with ``view`` None, never: the control). In an "off" segment the
    pipeline is fed directly and its event tap is off: the view does nothing there but
    finish the batch it was handed (hence the settling time dropped from each segment)."""

    def __init__(self, pipeline: Pipeline, view, segment_us: int, origin_us: int) -> None:
        self.pipeline, self.view = pipeline, view
        self.watched = None
        if view is not None:
            from evslip.viz import rerun_view as rv

            self.watched = rv.watch(pipeline, view)
        self.segment_us, self.origin_us = segment_us, origin_us

    _OWN = ("pipeline", "view", "watched", "segment_us", "origin_us", "view_report")

    def __getattr__(self, name: str):
        return getattr(self.pipeline, name)

    def __setattr__(self, name: str, value) -> None:  # (run() sets the source's clock)
        if name in self._OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.pipeline, name, value)

    def feed(self, events, *, until_us=None, wrench=None):
        on = self.watched is not None and until_us is not None and (
            (until_us - self.origin_us) // self.segment_us) % 2 == 1
        if on:
            self.pipeline.event_tap = self.view.tap
            return self.watched.feed(events, until_us=until_us, wrench=wrench)
        self.pipeline.event_tap = None
        return self.pipeline.feed(events, until_us=until_us, wrench=wrench)

    def advance_to(self, t_us: int):
        return self.feed(np.zeros(0, dtype=EVENT_DTYPE), until_us=int(t_us))

    def finish(self):
        return self.pipeline.finish()

    def close(self, status: str = "complete"):
        summary = self.pipeline.close(status)
        if self.view is not None:
            self.view_report = self.view.close()
        return summary


def realtime_interleaved(ea: EventArray, tmp: str, runs: int, policy: str, *,
                         segment_us: int = 400_000, settle_us: int = 100_000) -> None:
    """The view switched on and off every ``segment_us`` of event time within one long
    real-time replay (e-Harris), and the p99 of the windows of the "on" segments compared with
    that of the "off" segments of the same replay (each segment's first ``settle_us``
    dropped): the machine's slow drifts hit both alike, so the run-to-run spread cancels.
    Segments of 0.4 s stay under the two flush periods (0.5 s) after which the view flushes
    by itself. The control does the same with the view never on: its "on" / "off" difference
    is this measurement's resolution. ``runs`` replays of each, median of the per-run ratios
    with a bootstrap 90 % interval."""
    from evslip.viz import rerun_view as rv

    task = TaskScript(sampling_us=200_000, grasp_us=0, min_force_pct=5.0)
    origin = int(ea.events["t"][0])
    ratios: dict[str, list[float]] = {"view": [], "control": []}
    p99s: dict[str, list[tuple[float, float]]] = {"view": [], "control": []}
    # (the on - off difference at each of these percentiles: a shift of the whole
    # distribution is a per-window cost, one of the tail alone the hand-over steps)
    shift_q = (50, 90, 99)
    shifts: dict[str, list[np.ndarray]] = {"view": [], "control": []}
    dropped = 0
    with _scheduling(policy, "interleaved real-time replays") as allowed:
        if not allowed:
            return
        for _ in range(runs):
            for kind in ("view", "control"):
                pipeline = Pipeline(task, geometry=ea.geometry)
                view = None
                if kind == "view":
                    dest = rv.Destination(save=os.path.join(tmp, f"il{time.monotonic_ns()}.rrd"))
                    view = rv.RerunView(dest, ea.geometry, window_us=task.window_us)
                target = _Toggled(pipeline, view, segment_us, origin)
                run(ReplaySource(ea, speed=1.0, window_us=task.window_us), target)
                if view is not None:
                    dropped += sum(target.view_report["dropped"].values())
                lat = pipeline.latency.latency_us
                start = np.arange(lat.size) * task.window_us  # (from the first window)
                phase = start % segment_us
                seg_on = (start // segment_us) % 2 == 1
                keep = (phase >= settle_us) & (start >= task.sampling_us + segment_us)
                on = float(np.nanpercentile(lat[keep & seg_on], 99))
                off = float(np.nanpercentile(lat[keep & ~seg_on], 99))
                shifts[kind].append(np.nanpercentile(lat[keep & seg_on], shift_q)
                                    - np.nanpercentile(lat[keep & ~seg_on], shift_q))
                ratios[kind].append(on / off - 1)
                p99s[kind].append((on, off))
    rng = np.random.default_rng(18)
    print(f"interleaved real-time replays ({ea.events['t'][-1] / 1e6:.0f} s at 200 k ev/s, "
          f"e-Harris, {policy} policy, view on every second {segment_us / 1e6:g} s; {runs} "
          f"replays each; view dropped {dropped}):")
    for kind in ("view", "control"):
        r = np.array(ratios[kind])
        boot = np.median(rng.choice(r, (4000, r.size)), axis=1)
        lo, hi = np.percentile(boot, [5, 95])
        pairs = " ".join(f"{a:.0f}/{b:.0f}" for a, b in p99s[kind])
        print(f"  {kind:<8} p99 on/off segments per replay: {pairs} us; median "
              f"{np.median(r) * 100:+.1f}% (90% interval {lo * 100:+.1f}% to {hi * 100:+.1f}%)")
        d = np.median(np.array(shifts[kind]), axis=0)
        print(f"  {'':<8} on - off, median over the replays: "
              + ", ".join(f"p{q} {v:+.1f} us" for q, v in zip(shift_q, d, strict=True)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer streams (a smoke run)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per row (the minimum is kept)")
    ap.add_argument("--view", action="store_true",
                    help="with / without the live Rerun view (docs/benchmarks/view.md)")
    ap.add_argument("--pairs", type=int, default=10,
                    help="--view: real-time replays without / with the view per policy")
    ap.add_argument("--interleaved", type=int, default=0, metavar="N",
                    help="--view: also N long real-time replays with the view switched on "
                         "and off every 0.4 s (and N controls), per policy")
    ap.add_argument("--interleaved-s", type=float, default=12.0,
                    help="--interleaved: seconds of slip in each replay")
    args = ap.parse_args()
    if args.view:
        view_pair(args)
        return
    rates = [100_000, 200_000, 300_000, 400_000, 500_000] if not args.quick else [200_000]
    streams = [(f"synthetic slip {r // 1000}k ev/s", slipping_marker(r, slip_s=0.5 if args.quick
                                                                     else 1.0), 200_000)
               for r in rates]
    real = SHARED / "davis240c" / "shapes_rotation" / "events.txt"
    if real.exists() and not args.quick:
        from evslip.io import read_events

        streams.append(("real shapes_rotation (DAVIS 240C)", read_events(real), 10_000))
    detectors = [("feature", "harris", "paper", 1), ("feature", "harris", "paper", 2),
                 # ARC* labels no edges: its own approach is corners alone (the feature approach
                 # refuses it since issue 14)
                 ("corner", "arcstar", "paper", 1), ("baseline", "harris", "paper", 1)]
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} "
          f"(2 cores shared); {args.repeat} runs each, the minimum of each figure")
    header = (f"{'stream':<34}{'approach':<17}{'ev/win':>7}{'wall50':>8}{'wall99':>8}"
              f"{'cpu50':>8}{'cpu99':>8}{'ovh50':>7}{'ovh99':>7}{'target':>7}{'cpu99/t':>8}"
              f"{'G p50':>7}{'offline':>8}{'p50/off':>8}")
    print(header)
    print("-" * len(header))
    offline_us: dict[tuple[str, str, str], float] = {}
    for name, ea, sampling_us in streams:
        duration_s = ea.duration_us * 1e-6
        for approach, det, preset, threads in detectors:
            task = TaskScript(approach=approach, detector=det, preset=preset,
                              sampling_us=sampling_us, grasp_us=0, min_force_pct=5.0)
            runs = [per_window(ea, task, threads) for _ in range(args.repeat)]
            fig = {f"{k}{q}": min(float(np.percentile(r[k], q)) for r in runs)
                   for k in ("wall", "cpu", "overhead") for q in (50, 99)}
            key = (name, approach, det)
            if key not in offline_us:  # (the same for both thread counts)
                offline_us[key] = offline_per_window(ea, task)
            offline = offline_us[key]
            rate = len(ea) / duration_s
            label = approach if approach == "baseline" else f"{approach}/{det}"
            label += " x2" if threads == 2 else ""
            before = PREVIOUS_P50_US.get((name.split(" (")[0], label), float("nan"))
            print(f"{name:<34}{label:<17}{rate * 500e-6:>7.0f}{fig['wall50']:>8.1f}"
                  f"{fig['wall99']:>8.1f}{fig['cpu50']:>8.1f}{fig['cpu99']:>8.1f}"
                  f"{fig['overhead50']:>7.1f}{fig['overhead99']:>7.1f}{TARGET_P99_US:>7.0f}"
                  f"{fig['cpu99'] / TARGET_P99_US:>8.2f}{before:>7.1f}{offline:>8.1f}"
                  f"{fig['wall50'] / offline:>8.2f}")
    # Real-time replay: latency from each window's end to its result (command) leaving.
    ea = streams[1][1] if len(streams) > 1 else streams[0][1]
    task = TaskScript(sampling_us=200_000, grasp_us=0, min_force_pct=5.0)
    for det, threads in (("harris", 1), ("harris", 2), ("arcstar", 1)):
        approach = "corner" if det == "arcstar" else "feature"
        t = TaskScript(**{**task.to_dict(), "detector": det, "approach": approach})
        pipeline = Pipeline(t, geometry=ea.geometry, feature_threads=threads)
        report = run(ReplaySource(ea, speed=1.0, window_us=500), pipeline)
        s = pipeline.latency.summary()
        x2 = " x2" if threads == 2 else ""
        print(f"\nreal-time replay ({streams[1][0] if len(streams) > 1 else streams[0][0]}, "
              f"{approach}/{det}{x2}, speed 1, {report.wall_s:.2f} s): {s.describe()}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
