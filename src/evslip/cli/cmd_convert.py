"""``evslip convert``: convert an event recording into another format (streaming)."""

from __future__ import annotations

import os

import click

from evslip.cli.checks import CHUNK_SIZE, check_outputs, overwrite_option
from evslip.cli.io_options import (
    columns_option,
    dropped_count,
    on_unsorted_option,
    open_stream,
    progress_bar,
    tracked,
)
from evslip.errors import ConfigError
from evslip.io import DEFAULT_CHUNK_SIZE, write_events
from evslip.io.atomic import check_interrupt, deferred_interrupts
from evslip.io.open import WRITE_FORMATS, write_format


@click.command("convert")
@click.argument("src")
@click.argument("dst")
@click.option("--topic", default=None, help="Event topic of a ROS bag input.")
@click.option("--chunk-size", type=CHUNK_SIZE, default=DEFAULT_CHUNK_SIZE,
              show_default=True, help="Events per chunk (memory stays bounded by it).")
@click.option("--format", "fmt", default=None,
              type=click.Choice(list(WRITE_FORMATS)),
              help="Output format (default: from DST's extension; a path ending in / is a ROS 2 bag).")
@click.option("--layout", type=click.Choice(["evslip", "dsec"]), default=None,
              help="HDF5 output only: evslip's layout (default) or DSEC's (/events with t after "
                   "/t_offset, /ms_to_idx).")
@click.option("--width", type=click.IntRange(min=1), default=None, help="Sensor width of SRC.")
@click.option("--height", type=click.IntRange(min=1), default=None, help="Sensor height of SRC.")
@columns_option
@on_unsorted_option
@overwrite_option
def convert(src: str, dst: str, topic: str | None, chunk_size: int, fmt: str | None,
            layout: str | None, width: int | None, height: int | None, columns: str | None,
            on_unsorted: str, overwrite: bool) -> None:
    """Convert the recording SRC into DST (text, .npy, .npz, .h5, .bag, .aedat4, ROS 2 folder),
    streaming.

    DST is written aside and renamed into place when complete: an error or Ctrl-C leaves no
    DST (and an existing one, replaced only with --overwrite, untouched)."""
    out_format = write_format(dst, fmt)
    check_outputs({"DST": dst}, inputs={"SRC": src}, overwrite=overwrite, kinds={"DST": "any"})
    options = {"overwrite": True} if overwrite and out_format.startswith("rosbag") else {}
    if layout is not None:
        if out_format != "hdf5":
            raise ConfigError(f"--layout applies to HDF5 output; {dst} is {out_format}")
        options["layout"] = layout
    # Ctrl-C is taken between chunks (never inside h5py's callbacks, where it would be lost)
    with deferred_interrupts():
        with open_stream(src, topic, chunk_size, width, height, on_unsorted,
                         columns) as stream:
            check_interrupt()
            total = len(stream) if hasattr(stream, "__len__") else None
            with progress_bar(f"{os.path.basename(src)} -> {os.path.basename(dst.rstrip('/'))}",
                              total) as bar:
                task = bar.add_task("convert", total=total)
                write_events(dst, tracked(stream, bar, task), geometry=stream.geometry,
                             format=fmt, **options)
                done = int(bar.tasks[0].completed)
            dropped = dropped_count(stream) if on_unsorted == "drop" else None
    note = "" if dropped is None else f" (dropped {dropped:,} unsorted events)"
    click.echo(f"wrote {done:,} events to {dst}{note}", err=True)


COMMANDS = [convert]
