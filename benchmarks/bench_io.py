"""Read throughput of the event readers (M events/s), each beside a named baseline.

    .venv/bin/python benchmarks/bench_io.py [--events N]

- text: a synthetic ``t x y p`` file (t in seconds with 6 decimals, as the Event Camera
  Dataset but with 6 instead of 9 decimals), read by evslip's numba parser: streamed chunk by
  chunk, and whole with ``read_events`` with the sensor size given and without it (then a
  first pass finds the size: the file is parsed twice), vs ``numpy.loadtxt`` on the same file;
- HDF5: the same events in the evslip layout (gzip level 1 + shuffle), read by evslip
  (chunked, checked, assembled into the event dtype), streamed and whole, vs plain h5py
  reading the four datasets whole;
- AEDAT4 (when the ``aedat`` decoder is installed): the same events written by evslip's
  streaming writer (uncompressed, packets of 10,000) vs writing the same 16-byte records with
  ``ndarray.tofile`` (the byte-copy floor), and read back by evslip (``aedat`` decoder plus
  evslip's checks) vs dv-processing's ``MonoCameraRecording`` batches (when installed);
- the rows of ``benchmarks/_bench_io_binary.py`` (bags, EVT3; io-binary's part) when present.

One run per row on this machine, after a warm-up on a small file (numba's compiled kernels
are cached on disk; the warm-up only loads them). The files go to a temporary folder.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from _machine import describe  # benchmarks/ is on sys.path when a script runs
from evslip.core import DAVIS240C, make_events
from evslip.io import open_events, read_events, write_events

HERE = Path(__file__).resolve().parent


def _events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = 10**7 + np.cumsum(rng.integers(0, 3, n))  # ~1 M events/s: realistic line lengths
    return make_events(t, rng.integers(0, 240, n), rng.integers(0, 180, n), rng.integers(0, 2, n))


def _timed(fn) -> tuple[float, float, object]:
    """(wall seconds, CPU seconds of this process, result)."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - wall, time.process_time() - cpu, out


def _row(name: str, n: int, ours: tuple, baseline_name: str, base: tuple) -> dict:
    return {"name": name, "value_meps": n / ours[0] / 1e6, "baseline_name": baseline_name,
            "baseline_meps": n / base[0] / 1e6, "value_cpu_meps": n / ours[1] / 1e6,
            "baseline_cpu_meps": n / base[1] / 1e6}


def _stream(path: Path, **options) -> int:
    """Iterate a file chunk by chunk (the constant-memory way), touching every chunk."""
    n = 0
    with open_events(path, **options) as stream:
        for chunk in stream:
            n += chunk.shape[0]
    return n


def _rows(n: int, tmp: Path) -> list[dict]:
    ev = _events(n)
    small = tmp / "warm.txt"
    write_events(small, ev[:1000], geometry=DAVIS240C, header=False)
    read_events(small)
    text = tmp / "events.txt"
    write_events(text, ev, geometry=DAVIS240C, header=False)  # no evslip comment: like ECD
    size_mb = text.stat().st_size / 1e6

    loadtxt = _timed(lambda: np.loadtxt(text))
    assert loadtxt[2].shape == (n, 4)
    streamed = _timed(lambda: _stream(text, geometry=DAVIS240C))
    assert streamed[2] == n
    whole = _timed(lambda: read_events(text, geometry=DAVIS240C))
    assert np.array_equal(whole[2].events, ev)
    scanned = _timed(lambda: read_events(text))
    assert scanned[2].geometry == DAVIS240C
    rows = [
        _row(f"text {size_mb:.0f} MB: stream chunks (size given)", n, streamed,
             "numpy.loadtxt", loadtxt),
        _row("text: read_events (size given)", n, whole, "numpy.loadtxt", loadtxt),
        _row("text: read_events (size found, one pass)", n, scanned, "numpy.loadtxt", loadtxt),
    ]

    h5 = tmp / "events.h5"
    write_events(h5, ev, geometry=DAVIS240C)
    read_events(h5, chunk_size=1000)

    def plain():
        with h5py.File(h5) as f:
            return [f["events"][r][:] for r in "txyp"]

    base = _timed(plain)
    assert np.array_equal(base[2][0], ev["t"])
    streamed = _timed(lambda: _stream(h5))
    whole = _timed(lambda: read_events(h5))
    assert np.array_equal(whole[2].events, ev)
    label = f"HDF5 {h5.stat().st_size / 1e6:.0f} MB gzip-1"
    rows += [_row(f"{label}: stream chunks", n, streamed, "h5py: 4 datasets [:]", base),
             _row(f"{label}: read_events", n, whole, "h5py: 4 datasets [:]", base)]
    if importlib.util.find_spec("aedat") is not None:
        rows += _aedat4_rows(ev, tmp)
    return rows


def _aedat4_rows(ev: np.ndarray, tmp: Path) -> list[dict]:
    from evslip.io.aedat_writer import _EVENT

    n = ev.shape[0]
    out = tmp / "events.aedat4"
    write_events(tmp / "warm.aedat4", ev[:1000], geometry=DAVIS240C)
    read_events(tmp / "warm.aedat4")
    records = np.zeros(n, dtype=_EVENT)
    records["t"], records["x"], records["y"], records["on"] = ev["t"], ev["x"], ev["y"], ev["p"]
    floor = _timed(lambda: records.tofile(tmp / "records.bin"))
    written = _timed(lambda: write_events(out, np.array_split(ev, max(1, n // 100_000)),
                                          geometry=DAVIS240C))
    label = f"AEDAT4 {out.stat().st_size / 1e6:.0f} MB uncompressed"
    rows = [_row(f"{label}: write_events", n, written, "ndarray.tofile of the records", floor)]
    whole = _timed(lambda: read_events(out))
    assert np.array_equal(whole[2].events, ev)
    if importlib.util.find_spec("dv_processing") is not None:
        import dv_processing as dv

        def dv_read() -> int:
            rec, count = dv.io.MonoCameraRecording(str(out)), 0
            while (batch := rec.getNextEventBatch()) is not None:
                count += batch.numpy().shape[0]
            return count

        base = _timed(dv_read)
        assert base[2] == n
        rows.append(_row(f"{label}: read_events", n, whole, "dv-processing batches", base))
    return rows


def _binary_rows() -> list[dict]:
    path = HERE / "_bench_io_binary.py"
    if not path.exists():
        return []
    spec = importlib.util.spec_from_file_location("_bench_io_binary", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.rows()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=4_000_000)
    parser.add_argument("--no-binary", action="store_true", help="skip io-binary's rows")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="evslip-bench-io-") as tmp:
        rows = _rows(args.events, Path(tmp))
    if not args.no_binary:
        rows += _binary_rows()
    print(f"machine: {describe()}, h5py {h5py.__version__}; {args.events:,} events")
    wn = max(len("reader"), *(len(r["name"]) for r in rows))
    wb = max(len("baseline"), *(len(r.get("baseline_name") or "-") for r in rows))
    head = (f"{'reader':<{wn}} {'M ev/s':>7}  {'baseline':<{wb}} {'M ev/s':>7} {'ratio':>7}"
            f"   CPU-time M ev/s: ours / baseline (ratio)")
    print(head)
    print("-" * len(head))
    for r in rows:
        base = r.get("baseline_meps")
        ratio = f"{r['value_meps'] / base:6.1f}x" if base else "      -"
        base_s = f"{base:7.2f}" if base else "      -"
        cpu = ""
        if "value_cpu_meps" in r:
            cpu = (f"{r['value_cpu_meps']:6.2f} / {r['baseline_cpu_meps']:6.2f} "
                   f"({r['value_cpu_meps'] / r['baseline_cpu_meps']:4.1f}x)")
        print(f"{r['name']:<{wn}} {r['value_meps']:7.2f}  {r.get('baseline_name') or '-':<{wb}} "
              f"{base_s} {ratio}   {cpu}")
    print("M ev/s = events / wall-clock seconds of one run; the CPU-time columns divide by "
          "this process's CPU seconds instead (robust when other work shares the cores).")
    try:
        print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
