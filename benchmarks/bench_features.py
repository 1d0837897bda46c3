"""Speed of e-Harris, e-FAST and ARC* (numba, one core, warm JIT) beside their C++ references.

Prints ns/event and M events/s per detector on the eight DAVIS 240C sequences of
``../shared/data/davis240c`` (30k events each) and on a long synthetic stream, beside the
reference implementations' figures on this kind of 2-core machine (rpg_corner_events e-Harris
2.3 us/event, e-FAST 0.42 us/event; arc_star_ros ARC* 0.08 us/event, all on shapes_rotation)
and the DAVIS 240C's maximum rate (12 M events/s, i.e. 83 ns/event). Then the cold start of a
fresh process (import, then the first call of each detector, JIT loaded from the cache). Each
figure is the best of ``--rounds`` x ``--repeats`` runs (``--rounds`` x 1 on the long stream) of
``process`` on the whole stream from a fresh state. The rounds sweep the whole table one after
the other, so each figure's runs are spread over the whole benchmark rather than bunched into a
fraction of a second: on a shared machine a burst of load then spoils one round, not the figure,
and the minimum is the least disturbed run.

ARC* is also compared with a same-machine, same-stream baseline: ``benchmarks/cpp/
arcstar_baseline.cc`` (our own C++17 code with the reference algorithm and its cost structure:
double timestamps, two per-polarity SAEs plus ``sae_latest``, the full modulo-indexed arc growth
without early exits), built here once per run with ``g++ -O3 -std=c++17`` into a temporary
directory and run on the very streams ours runs on, written to temporary files (timestamps as
microseconds in a double, filter 50000). Its labels are first checked to equal evslip's ARC*
labels on every event of every stream (the script stops if they do not); its runs follow ours
on the same stream in every round, with the same repeats, and the best is kept likewise. The
SAEs start at zero as in the reference, except on a stream whose first event is within the
filter period of t = 0 (the synthetic one): there the C++ starts at -infinity like evslip's
``NEVER`` sentinel, since a zero SAE drops such early events. Without a C++ compiler the
baseline is skipped (one line says so).

    .venv/bin/python benchmarks/bench_features.py [--synthetic-events 3000000]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from evslip.core import make_events
from evslip.features import make_detector

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data" / "davis240c"
REPEATS = 3
ROUNDS = 5
#: (detector, preset) -> reference ns/event (C++ -O3, shapes_rotation, this kind of machine)
REFERENCE_NS = {("harris", "rpg"): 2300.0, ("harris", "paper"): 2300.0, ("fast", "rpg"): 420.0,
                ("arcstar", "reference"): 80.0}
DAVIS_MAX_EPS = 12e6
GOAL = {"harris": 5.0, "fast": 2.0, "arcstar": 1.0}
CPP_SOURCE = REPO / "benchmarks" / "cpp" / "arcstar_baseline.cc"
CPP_FLAGS = ("-O3", "-std=c++17")
#: ARC*'s same-polarity filter in microseconds (reference 0.050 s), for the initial-state rule.
ARCSTAR_FILTER_US = 50_000


def synthetic_stream(n: int, seed: int = 0) -> np.ndarray:
    """Moving blobs (edges and corners of many shapes) plus 30 % uniform noise on 240 x 180."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, 3, n)).astype(np.int64)
    k = rng.integers(0, 24, n)
    step = np.arange(n) // 2000
    cx = (rng.integers(0, 240, 24)[k] + step * rng.integers(-2, 3, 24)[k]) % 240
    cy = (rng.integers(0, 180, 24)[k] + step * rng.integers(-2, 3, 24)[k]) % 180
    side = rng.integers(-6, 7, n)
    on_x = rng.random(n) < 0.5  # points on the vertical or horizontal sides of a square
    x = np.where(on_x, cx + 6 * np.sign(side + 0.5), cx + side)
    y = np.where(on_x, cy + side, cy + 6 * np.sign(side + 0.5))
    noise = rng.random(n) < 0.3
    x = np.where(noise, rng.integers(0, 240, n), x) % 240
    y = np.where(noise, rng.integers(0, 180, n), y) % 180
    return make_events(t, x, y, rng.integers(0, 2, n))


def best_ns_per_event(name: str, preset: str, events: np.ndarray, repeats: int) -> float:
    det = make_detector(name, preset=preset)
    det.process(events[:1000])  # warm the JIT
    best = np.inf
    for _ in range(repeats):
        det.reset()
        start = time.perf_counter()
        det.process(events)
        best = min(best, time.perf_counter() - start)
    return best * 1e9 / len(events)


def build_cpp_baseline(workdir: Path) -> tuple[Path, str] | None:
    """Compile the C++ ARC* baseline into ``workdir``; ``None`` without a C++ compiler."""
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        return None
    exe = workdir / "arcstar_baseline"
    build = subprocess.run([cxx, *CPP_FLAGS, "-o", str(exe), str(CPP_SOURCE)],
                           capture_output=True, text=True)
    if build.returncode != 0:
        raise SystemExit(f"building {CPP_SOURCE} with {cxx} failed:\n{build.stderr}")
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout
    return exe, f"{cxx} {' '.join(CPP_FLAGS)} ({version.splitlines()[0] if version else '?'})"


def cpp_run(exe: Path, events_path: Path, repeats: int, init_never: bool,
            labels_path: Path | None = None) -> tuple[float, int]:
    """Best ns/event of ``repeats`` fresh runs of the C++ baseline, and its corner count."""
    args = [str(exe), str(events_path), str(repeats)]
    if labels_path is not None:
        args.append(str(labels_path))
    if init_never:
        args.append("--init-never")
    out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
    fields = dict(item.split("=", 1) for item in out.split())
    return float(fields["ns_per_event"]), int(fields["corners"])


COLD = """
import time
t0 = time.perf_counter()
import numpy as np
from evslip.core import make_events
from evslip.features import make_detector
t1 = time.perf_counter()
ev = make_events(np.arange(100), np.arange(100) % 200, np.arange(100) % 150, np.arange(100) % 2)
make_detector("harris").process(ev)
t2 = time.perf_counter()
for name in ("fast", "arcstar"):
    make_detector(name).process(ev)
t3 = time.perf_counter()
print(t1 - t0, t2 - t0, t3 - t0)
"""


#: Prepended to COLD to emulate the core install, which has no SciPy (the test extras bring it
#: through scikit-fuzzy): numba's target context then skips its SciPy BLAS probe.
HIDE_SCIPY = "import sys; sys.modules['scipy'] = None\n"


def cold_start_s(hide_scipy: bool = False) -> tuple[float, float, float, float]:
    """Best of 5 fresh processes: (import, + first harris call, + fast and arcstar calls, wall
    time of the whole process including the interpreter's start and exit)."""
    run = [sys.executable, "-c", (HIDE_SCIPY if hide_scipy else "") + COLD]
    subprocess.run(run, check=True, capture_output=True)  # fills the cache if it is empty
    runs = []
    for _ in range(5):
        start = time.perf_counter()
        out = subprocess.run(run, check=True, capture_output=True, text=True).stdout
        runs.append((*map(float, out.split()), time.perf_counter() - start))
    return min(runs, key=lambda r: r[3])


def check_cpp_labels(exe: Path, workdir: Path,
                     streams: list[tuple[str, np.ndarray]]) -> dict[str, tuple[Path, bool]]:
    """Write every stream to ``workdir``, run the C++ baseline once on it and stop the benchmark
    unless its labels equal evslip's ARC* corners event for event. Returns, per stream, its
    file and whether the C++ must start from -infinity (evslip's ``NEVER``) instead of zero."""
    files: dict[str, tuple[Path, bool]] = {}
    for i, (label, events) in enumerate(streams):
        path = workdir / f"stream{i}.bin"
        events.tofile(path)
        # a zero SAE drops a pixel's first event within the filter period of t = 0
        init_never = bool(len(events)) and int(events["t"][0]) <= ARCSTAR_FILTER_US
        labels_path = workdir / f"labels{i}.u8"
        _, corners = cpp_run(exe, path, 1, init_never, labels_path)
        cpp = np.fromfile(labels_path, dtype=np.uint8) == 1
        ours = make_detector("arcstar", preset="reference").process(events)[0] == 2
        differ = np.flatnonzero(cpp != ours) if cpp.shape == ours.shape else np.arange(1)
        if differ.size:
            raise SystemExit(
                f"C++ baseline labels differ from evslip ARC* on {label}: {differ.size} of "
                f"{len(events)} events (first at index {differ[0]}); the baseline is not the "
                "reference algorithm, so its timing means nothing")
        print(f"labels: C++ baseline == evslip ARC* on all {len(events)} events of {label} "
              f"({corners} corners; SAE start {'-inf (as NEVER)' if init_never else '0'})")
        files[label] = (path, init_never)
    return files


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synthetic-events", type=int, default=3_000_000)
    parser.add_argument("--repeats", type=int, default=REPEATS)
    parser.add_argument("--rounds", type=int, default=ROUNDS)
    args = parser.parse_args()

    streams: list[tuple[str, np.ndarray]] = []
    if DATA.is_dir():
        from evslip.io import read_events

        for seq in sorted(p.name for p in DATA.iterdir() if p.is_dir()):
            streams.append((seq, read_events(DATA / seq / "events.txt").events))
    else:
        print(f"(no real recordings: {DATA} is absent)")
    streams.append((f"synthetic {args.synthetic_events / 1e6:g}M", synthetic_stream(args.synthetic_events)))

    with tempfile.TemporaryDirectory(prefix="evslip-bench-") as tmp:
        workdir = Path(tmp)
        built = build_cpp_baseline(workdir)
        cpp_files: dict[str, tuple[Path, bool]] = {}
        if built is None:
            print("no C++ compiler (g++ / c++) found: the same-machine ARC* baseline is skipped")
        else:
            exe, how = built
            print(f"same-machine ARC* baseline: {CPP_SOURCE.relative_to(REPO)} built with {how}")
            cpp_files = check_cpp_labels(exe, workdir, streams)
        measure(args, streams, built[0] if built else None, cpp_files)
    return 0


def measure(args: argparse.Namespace, streams: list[tuple[str, np.ndarray]], exe: Path | None,
            cpp_files: dict[str, tuple[Path, bool]]) -> None:
    """The rounds, the table, the summary and the cold start."""
    print(f"load average before the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
          "(figures are only comparable on a quiet machine)")
    header = (f"{'detector':8s} {'preset':9s} {'stream':22s} {'events':>9s} {'ns/ev':>8s} "
              f"{'Mev/s':>7s} {'ref ns/ev':>9s} {'speed-up':>8s} {'goal':>5s} {'x 12Mev/s':>9s} "
              f"{'C++ ns/ev':>9s} {'vs C++':>7s}")
    print(header)
    print("-" * len(header))
    best: dict[tuple[str, str, str], float] = {}
    cpp_best: dict[str, float] = {}
    for _ in range(args.rounds):
        for name, preset in REFERENCE_NS:
            for label, events in streams:
                repeats = 1 if len(events) > 1_000_000 else args.repeats
                ns = best_ns_per_event(name, preset, events, repeats)
                best[(name, preset, label)] = min(best.get((name, preset, label), np.inf), ns)
                if name == "arcstar" and exe is not None:
                    # right after ours on the same stream, so both see the same load
                    path, init_never = cpp_files[label]
                    cpp_ns, _ = cpp_run(exe, path, repeats, init_never)
                    cpp_best[label] = min(cpp_best.get(label, np.inf), cpp_ns)
    worst: dict[tuple[str, str], float] = {}
    for (name, preset), ref in REFERENCE_NS.items():
        for label, events in streams:
            ns = best[(name, preset, label)]
            speedup = ref / ns
            worst[(name, preset)] = min(worst.get((name, preset), np.inf), speedup)
            cpp = ""
            if name == "arcstar" and label in cpp_best:
                cpp = f" {cpp_best[label]:9.1f} {cpp_best[label] / ns:6.2f}x"
            print(f"{name:8s} {preset:9s} {label:22s} {len(events):9d} {ns:8.1f} {1e3 / ns:7.2f} "
                  f"{ref:9.0f} {speedup:7.1f}x {GOAL[name]:4.0f}x {1e9 / ns / DAVIS_MAX_EPS:8.2f}x"
                  f"{cpp}", flush=True)
    print()
    for (name, preset), s in worst.items():
        verdict = "meets" if s >= GOAL[name] else "MISSES"
        if name == "arcstar" and cpp_best:
            # the fixed figure was measured on shapes_rotation only; the same-stream C++
            # build below is the like-for-like reference on every stream
            verdict = "below it" if s < GOAL[name] else "meets it"
            print(f"{name} ({preset}): slowest stream {s:.1f}x the issue's fixed "
                  f"{REFERENCE_NS[(name, preset)]:.0f} ns (a shapes_rotation figure); {verdict} "
                  "(judged against the same-stream C++ build, next line)")
            continue
        print(f"{name} ({preset}): slowest stream {s:.1f}x the reference; {verdict} the "
              f"{GOAL[name]:g}x goal")
    if cpp_best:
        ratios = {label: cpp_best[label] / best[("arcstar", "reference", label)]
                  for label in cpp_best}
        slow = min(ratios, key=ratios.get)
        fast = max(ratios, key=ratios.get)
        slower = sum(r < GOAL["arcstar"] for r in ratios.values())
        verdict = (f"SLOWER than it on {slower} of {len(ratios)} streams: MISSES the 1x goal"
                   if slower else "at least as fast as it on every stream: meets the 1x goal")
        print(f"arcstar (reference) vs the same-machine C++ build of the reference algorithm: "
              f"{ratios[slow]:.2f}x ({slow}) to {ratios[fast]:.2f}x ({fast}); {verdict}")
        if "shapes_rotation" in cpp_best:
            print(f"C++ baseline on shapes_rotation {cpp_best['shapes_rotation']:.1f} ns/event "
                  f"(the issue's figure for the reference: "
                  f"{REFERENCE_NS[('arcstar', 'reference')]:.0f} ns/event)")
    print(f"load average after the run: {os.getloadavg()[0]:.2f}")
    for hide, what in ((False, "this venv (SciPy installed by the test extras)"),
                       (True, "SciPy hidden, as in the core install")):
        imp, first, total, wall = cold_start_s(hide)
        print(f"cold start of a second process (JIT cache), {what}: import numpy + "
              f"evslip.features {imp:.2f} s, + first call (harris) {first:.2f} s, + first calls "
              f"of fast and arcstar {total:.2f} s; whole process incl. interpreter start and "
              f"exit {wall:.2f} s")


if __name__ == "__main__":
    sys.exit(main())
