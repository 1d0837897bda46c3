"""``evslip features``: label every event of a recording as flat / edge / corner (streaming:
memory is one chunk's, with or without ``--out``)."""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import click
import numpy as np

from evslip.cli.checks import CHUNK_SIZE, check_outputs, overwrite_option
from evslip.cli.io_options import (
    columns_option,
    dropped_count,
    geometry_options,
    on_unsorted_option,
    reader_options,
)
from evslip.core import SensorGeometry
from evslip.errors import ConfigError
from evslip.features import DETECTORS, LABEL_NAMES, count_labels, make_detector
from evslip.io import DEFAULT_CHUNK_SIZE, open_events
from evslip.io.atomic import atomic_path, check_interrupt, deferred_interrupts

_PRESETS = sorted({name for _, presets, _ in DETECTORS.values() for name in presets})


class LabelsFile:
    """int8 labels appended to an open ``.npy`` file as they are produced: what ``np.save``
    of the whole array writes, without holding it.

    The header is written first for 0 labels and rewritten with the count by :meth:`finish`.
    numpy pads a version 1.0 header to a multiple of 64 bytes (128 here for any count below
    10**19), so the rewritten header has the same length and the data stays where it is; a
    header that would not fit is refused rather than written over the data.
    """

    _DESCR = np.lib.format.dtype_to_descr(np.dtype(np.int8))

    def __init__(self, fh: BinaryIO) -> None:
        self._fh = fh
        self.n_labels = 0
        self._header_bytes = self._write_header(0)

    def _write_header(self, n: int) -> int:
        self._fh.seek(0)
        np.lib.format.write_array_header_1_0(
            self._fh, {"descr": self._DESCR, "fortran_order": False, "shape": (n,)})
        return self._fh.tell()

    def append(self, labels: np.ndarray) -> None:
        """Write a chunk's labels after the previous ones."""
        self._fh.write(np.ascontiguousarray(labels, dtype=np.int8).tobytes())
        self.n_labels += int(labels.shape[0])

    def finish(self) -> None:
        """Rewrite the header with the number of labels written."""
        end = self._fh.tell()
        if self._write_header(self.n_labels) != self._header_bytes:  # never below 10**19
            raise ConfigError(f"{self.n_labels} labels do not fit the .npy header written")
        self._fh.seek(end)


def label_recording(path: str, *, detector: str, preset: str | None, chunk_size: int,
                    topic: str | None = None, on_unsorted: str = "error",
                    geometry: SensorGeometry | None = None, columns: str | None = None,
                    on_labels: Callable[[np.ndarray], None] | None = None) -> dict[str, Any]:
    """Run a detector over a recording chunk by chunk; a summary dict.

    Only the counts are kept: each chunk's labels go to ``on_labels`` (e.g.
    :meth:`LabelsFile.append`) and are let go, so memory is one chunk's whatever the
    recording's length. A Ctrl-C inside :func:`~evslip.io.atomic.deferred_interrupts` is
    taken between chunks. ``on_unsorted`` and ``geometry`` go to the reader; with
    ``on_unsorted="drop"`` the labels are those of the events kept and the summary counts the
    dropped ones in ``dropped``.
    """
    options: dict[str, Any] = {} if topic is None else {"topic": topic}
    if columns is not None:
        options["columns"] = columns
    if geometry is not None:
        options["geometry"] = geometry
    if on_unsorted != "error":
        options["on_unsorted"] = on_unsorted
    counts = dict.fromkeys(LABEL_NAMES, 0)
    n = 0
    with open_events(path, chunk_size=chunk_size, **options) as stream:
        det = make_detector(detector, preset=preset, geometry=stream.geometry)
        busy = 0.0
        t0 = t1 = None
        for chunk in stream:
            check_interrupt()
            if chunk.shape[0] == 0:
                continue
            start = time.perf_counter()
            labels, _ = det.process(chunk)
            busy += time.perf_counter() - start
            for name, k in count_labels(labels).items():
                counts[name] += k
            n += int(labels.shape[0])
            if on_labels is not None:
                on_labels(labels)
            t0 = int(chunk["t"][0]) if t0 is None else t0
            t1 = int(chunk["t"][-1])
        dropped = dropped_count(stream) if on_unsorted == "drop" else None
    duration_us = 0 if t0 is None else t1 - t0
    summary: dict[str, Any] = {
        "events": n,
        **counts,
        "detector": detector,
        "preset": preset if preset is not None else DETECTORS[detector][2],
        "duration_us": duration_us,
        "processing_s": busy,
        "events_per_s": n / busy if busy > 0 else None,
        "ns_per_event": busy * 1e9 / n if n else None,
        "realtime_factor": (duration_us * 1e-6) / busy if busy > 0 and duration_us > 0 else None,
    }
    if on_unsorted == "drop":
        summary["dropped"] = dropped
    return summary


@click.command("features")
@click.argument("path", type=click.Path(exists=True))
@click.option("--detector", type=click.Choice(sorted(DETECTORS)), default="harris",
              show_default=True, help="Feature detector.")
@click.option("--preset", type=click.Choice(_PRESETS), default=None,
              help="Parameter preset (default: paper for harris, rpg for fast, reference for "
                   "arcstar).")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Write the int8 labels (0 flat, 1 edge, 2 corner), one per input event in "
                   "input order (per kept event with --on-unsorted drop), to this .npy file.")
@click.option("--topic", default=None, help="Event topic of a ROS bag.")
@click.option("--chunk-size", type=CHUNK_SIZE, default=DEFAULT_CHUNK_SIZE,
              show_default=True, help="Events per chunk (memory bound).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@overwrite_option
@on_unsorted_option
@columns_option
@geometry_options
def features(path: str, detector: str, preset: str | None, out: str | None, topic: str | None,
             chunk_size: int, as_json: bool, overwrite: bool, on_unsorted: str,
             columns: str | None, width: int | None, height: int | None) -> None:
    """Label each event of PATH with e-Harris, e-FAST or ARC*; print counts and speed."""
    if out is not None and Path(out).suffix != ".npy":
        raise ConfigError(f"--out must be a .npy file, got {out}")
    check_outputs({"--out": out}, inputs={"PATH": path}, overwrite=overwrite)
    options = reader_options(on_unsorted, width, height, path=path, topic=topic,
                             columns=columns)
    run = functools.partial(label_recording, path, detector=detector, preset=preset,
                            chunk_size=chunk_size, topic=topic, on_unsorted=on_unsorted,
                            geometry=options.get("geometry"), columns=columns)
    # Ctrl-C is taken between chunks; the labels are written as they are produced, aside, and
    # renamed into place once complete (an error or Ctrl-C leaves no file)
    with deferred_interrupts():
        if out is None:
            summary = run()
        else:
            with atomic_path(out) as part, open(part, "xb") as fh:
                writer = LabelsFile(fh)
                summary = run(on_labels=writer.append)
                writer.finish()
            summary["out"] = out
    if as_json:
        click.echo(json.dumps(summary))
        return
    n = summary["events"]
    click.echo(f"{summary['detector']} ({summary['preset']}): {n:,} events")
    for name in ("flat", "edge", "corner"):
        share = 100.0 * summary[name] / n if n else 0.0
        click.echo(f"  {name:7s}{summary[name]:>12,}  {share:6.2f} %")
    if summary["events_per_s"] is not None:
        click.echo(f"  speed  {summary['events_per_s'] / 1e6:.2f} M events/s "
                   f"({summary['ns_per_event']:.0f} ns/event)")
    if summary["realtime_factor"] is not None:
        click.echo(f"  real-time factor {summary['realtime_factor']:.1f}x")
    if "dropped" in summary:
        dropped = summary["dropped"]
        click.echo(f"  dropped {'unknown' if dropped is None else f'{dropped:,}'} unsorted events "
                   "(--on-unsorted drop)")
    if out is not None:
        click.echo(f"  labels written to {out}")


COMMANDS = [features]
