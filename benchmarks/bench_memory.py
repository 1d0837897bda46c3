"""Peak memory of ``evslip detect`` and ``evslip features`` against the recording's length
(issue 17 item 6): both stream, so a recording 4x longer must not need more memory.

Run::

    .venv/bin/python benchmarks/bench_memory.py [--events 15000000 60000000] [--keep DIR]

Two recordings are synthesised at the same event rate (so the long one lasts 4x longer): sensor
noise over the whole DAVIS 240C, plus, after a quiet first second (the sampling interval), a
bright bar sweeping across the sensor and back (its two edges fire, its ends make corners).
They are written chunk by chunk as evslip HDF5 files in a temporary folder (never held whole)
and deleted afterwards. Each command then runs as its own process; its peak resident set size
is the kernel's ``ru_maxrss`` of that child (``os.wait4``), so nothing of this script counts.

Commands: ``evslip detect --approach feature`` (e-Harris, the paper's preset, 500 us windows),
``evslip features`` (counts only) and ``evslip features --out labels.npy`` (labels written as
they are produced), and, as the named baseline, what ``evslip detect`` did before it streamed:
``read_events`` (``read_all``) then ``detect`` on the array, in one process.

Prints the table (events, command, peak RSS MiB, wall s, ratio of the long to the short
recording) and exits with status 1 if a streaming command's ratio exceeds 1.10.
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

from _machine import describe  # benchmarks/ is on sys.path when a script runs

ROOT = Path(__file__).resolve().parents[1]
EVSLIP = [sys.executable, "-m", "evslip"]
#: Events per second of the synthetic recordings: a busy DAVIS scene (15 M events last 7.5 s).
RATE_EPS = 2_000_000
#: Share of the events that are noise (the rest are the bar's edges once it moves).
NOISE_SHARE = 0.3
#: Quiet lead-in: only noise for this long (the sampling interval given to detect).
QUIET_S = 1.0
#: Bar sweep: pixels per second (one sweep across the 240 pixels and back in 2.4 s).
SPEED_PX_S = 200.0
#: Events per chunk written and, by the commands' default, read (evslip.io.DEFAULT_CHUNK_SIZE).
CHUNK = 1 << 20
#: A streaming command whose peak RSS grows by more than this from the short to the long
#: recording fails the benchmark (the issue's "equal within 10 %").
MAX_RATIO = 1.10


def chunks(n_events: int, seed: int = 0):
    """The recording, ``CHUNK`` events at a time (sorted, DAVIS 240C, deterministic)."""
    from evslip.core import make_events

    rng = np.random.default_rng(seed)
    w, h = 240, 180
    dt_us = 1e6 / RATE_EPS
    for start in range(0, n_events, CHUNK):
        m = min(CHUNK, n_events - start)
        t = np.round((start + np.arange(m)) * dt_us).astype(np.int64)
        x = rng.integers(0, w, m)
        y = rng.integers(0, h, m)
        p = rng.integers(0, 2, m)
        moving = t >= QUIET_S * 1e6
        edge = moving & (rng.random(m) >= NOISE_SHARE)
        if edge.any():
            te = (t[edge] - QUIET_S * 1e6) * 1e-6
            phase = (te * SPEED_PX_S) % (2 * (w - 40))
            left = np.where(phase < w - 40, phase, 2 * (w - 40) - phase).astype(np.int64)
            side = rng.integers(0, 2, te.size)  # leading or trailing edge of the 40 px bar
            x[edge] = np.clip(left + 40 * side + rng.integers(-1, 2, te.size), 0, w - 1)
            y[edge] = rng.integers(40, 140, te.size)  # the bar spans rows 40..139
            p[edge] = side
        yield make_events(t, x, y, p)


def peak_rss(argv: list[str], cwd: Path) -> tuple[float, float]:
    """Run ``argv``; its peak RSS in MiB (``ru_maxrss`` of that child) and wall seconds."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode()
    proc.stderr.close()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}):\n{err}")
    return usage.ru_maxrss / 1024.0, wall  # Linux: KiB


def commands(path: Path, out: Path) -> dict[str, list[str]]:
    sampling = f"0:{QUIET_S:g}"
    return {
        "evslip detect --approach feature": [*EVSLIP, "detect", str(path), "--approach",
                                             "feature", "--sampling-s", sampling, "--json"],
        "evslip features": [*EVSLIP, "features", str(path), "--json"],
        "evslip features --out": [*EVSLIP, "features", str(path), "--json", "--out", str(out),
                                  "--overwrite"],
        "baseline: read_all + detect (before)": [
            sys.executable, "-c",
            "import sys; from evslip.io import read_events; "
            "from evslip.detection.pipeline import detect; "
            f"detect(read_events(sys.argv[1]), approach='feature', sampling=(0, {QUIET_S}))",
            str(path)],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--events", type=int, nargs=2, default=[15_000_000, 60_000_000],
                        metavar=("SHORT", "LONG"))
    parser.add_argument("--keep", type=Path, default=None,
                        help="Write the recordings here and keep them (default: a temporary "
                             "folder, deleted).")
    args = parser.parse_args()
    from evslip.core import DAVIS240C
    from evslip.io import write_events

    print(describe())
    folder = args.keep or Path(tempfile.mkdtemp(prefix="evslip-bench-memory-"))
    folder.mkdir(parents=True, exist_ok=True)
    try:
        rows: dict[str, dict[int, tuple[float, float]]] = {}
        for n in args.events:
            path = folder / f"rec_{n}.h5"
            if not path.exists():
                clock = time.perf_counter()
                write_events(path, chunks(n), geometry=DAVIS240C)
                print(f"wrote {n:,} events ({n / RATE_EPS:.1f} s) to {path.name} in "
                      f"{time.perf_counter() - clock:.1f} s, {path.stat().st_size / 2**20:.0f} "
                      "MiB", flush=True)
            if n == args.events[0]:  # every numba kernel compiled and cached before measuring
                subprocess.run([*EVSLIP, "features", str(path), "--json", "--chunk-size",
                                "100000"], cwd=folder, stdout=subprocess.DEVNULL, check=True)
            for name, argv in commands(path, folder / "labels.npy").items():
                rows.setdefault(name, {})[n] = peak_rss(argv, folder)
                print(f"  {n:>12,}  {name:<38} {rows[name][n][0]:8.1f} MiB "
                      f"{rows[name][n][1]:7.1f} s", flush=True)
        short, long_ = args.events
        print(f"\nload average after the runs: {os.getloadavg()[0]:.2f}")
        print("| command | events | peak RSS (MiB) | wall (s) | RSS ratio long/short |")
        print("|---|---:|---:|---:|---:|")
        failed = []
        for name, by_n in rows.items():
            ratio = by_n[long_][0] / by_n[short][0]
            for n in (short, long_):
                print(f"| {name} | {n / 1e6:g} M | {by_n[n][0]:.1f} | {by_n[n][1]:.1f} | "
                      + (f"{ratio:.3f}" if n == long_ else "") + " |")
            if not name.startswith("baseline") and ratio > MAX_RATIO:
                failed.append(f"{name}: {ratio:.3f}")
        if failed:
            print(f"FAIL: peak RSS grows by more than {MAX_RATIO}x: {', '.join(failed)}")
            return 1
        print(f"every streaming command within {MAX_RATIO}x")
        return 0
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
