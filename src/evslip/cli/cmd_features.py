"""``evslip features``: label every event of a recording as flat / edge / corner (streaming:
memory is one chunk's, with or without ``--out``): a shell over
:func:`evslip.features.recording.label_recording` and :class:`evslip.io.labels.LabelsFile`."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import click

from evslip.cli.checks import CHUNK_SIZE, check_outputs, overwrite_option
from evslip.cli.io_options import (
    columns_option,
    geometry_options,
    on_unsorted_option,
    reader_options,
)
from evslip.errors import ConfigError
from evslip.features import DETECTORS
from evslip.features.recording import label_recording
from evslip.io import DEFAULT_CHUNK_SIZE
from evslip.io.atomic import atomic_path, deferred_interrupts
from evslip.io.labels import LabelsFile

_PRESETS = sorted({name for _, presets, _ in DETECTORS.values() for name in presets})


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
                            chunk_size=chunk_size, reader_options=options)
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
