"""``evslip info`` and ``evslip convert``: describe and convert event recordings (streaming)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import click
import numpy as np

from evslip.core import SensorGeometry
from evslip.errors import ConfigError
from evslip.io import DEFAULT_CHUNK_SIZE, EventStream, detect_format, open_events, write_events

if TYPE_CHECKING:
    from rich.progress import Progress

_BAG_FORMATS = ("rosbag1", "rosbag2")

ON_UNSORTED_HELP = (
    "What to do with an event whose timestamp is older than the one before it. error: stop "
    "with an error naming the event. drop: skip every event older than the newest event kept "
    "so far (the rest keep their order; nothing is re-sorted) and report how many were dropped.")


def on_unsorted_option(command: Any) -> Any:
    """The ``--on-unsorted [error|drop]`` option of every command that reads a recording."""
    return click.option("--on-unsorted", type=click.Choice(["error", "drop"]), default="error",
                        show_default=True, help=ON_UNSORTED_HELP)(command)


def geometry_options(command: Any) -> Any:
    """``--width`` / ``--height``: pin the sensor size (events outside it are an error)."""
    command = click.option("--height", type=click.IntRange(min=1), default=None,
                           help="Sensor height in pixels (with --width).")(command)
    return click.option("--width", type=click.IntRange(min=1), default=None,
                        help="Sensor width in pixels (with --height); overrides the size the file "
                             "gives or implies, and any event outside it is an error.")(command)


def reader_options(on_unsorted: str = "error", width: int | None = None,
                   height: int | None = None) -> dict[str, Any]:
    """The reader options (``geometry``, ``on_unsorted``) asked for by the CLI flags."""
    options: dict[str, Any] = {}
    if width is not None or height is not None:
        if width is None or height is None:
            raise ConfigError("--width and --height go together")
        try:
            options["geometry"] = SensorGeometry(width, height)
        except ValueError as exc:
            raise ConfigError(f"--width/--height: {exc}") from None
    if on_unsorted != "error":  # the readers' default; only "drop" needs saying
        options["on_unsorted"] = on_unsorted
    return options


def dropped_count(stream: EventStream) -> int | None:
    """Events a stream dropped under ``on_unsorted="drop"`` (``None`` if it does not count)."""
    dropped = getattr(stream, "dropped", None)
    return None if dropped is None else int(dropped)


def _open(path: str, topic: str | None, chunk_size: int, width: int | None = None,
          height: int | None = None, on_unsorted: str = "error") -> EventStream:
    options = reader_options(on_unsorted, width, height)
    fmt = detect_format(path)
    if topic is not None:
        if fmt not in _BAG_FORMATS:
            raise ConfigError(f"--topic applies to ROS bags; {path} is {fmt}")
        options["topic"] = topic
    return open_events(path, chunk_size=chunk_size, format=fmt, **options)


def _progress(what: str, total: int | None) -> Progress:
    # rich is imported only by the commands that draw a progress bar (start-up time)
    from rich.console import Console
    from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    columns = [SpinnerColumn(), TextColumn(f"[bold]{what}"), BarColumn(),
               TextColumn("{task.completed:,.0f} events"), TimeElapsedColumn()]
    return Progress(*columns, console=console, transient=True,
                    disable=not console.is_terminal)


def _tracked(stream: EventStream, progress: Progress, task: Any) -> Iterator[np.ndarray]:
    for chunk in stream:
        progress.update(task, advance=chunk.shape[0])
        yield chunk


def summarize(stream: EventStream, on_unsorted: str = "error") -> dict[str, Any]:
    """The ``evslip info`` figures of a stream (reads it once, chunk by chunk); with
    ``on_unsorted="drop"`` also ``dropped``, the unsorted events skipped."""
    n = on = 0
    t0 = t1 = None
    total = len(stream) if hasattr(stream, "__len__") else None
    with _progress("reading", total) as progress:
        task = progress.add_task("read", total=total)
        for chunk in _tracked(stream, progress, task):
            if chunk.shape[0] == 0:
                continue
            n += chunk.shape[0]
            on += int(np.count_nonzero(chunk["p"] == 1))
            if t0 is None:
                t0 = int(chunk["t"][0])
            t1 = int(chunk["t"][-1])
    duration = 0 if t0 is None else t1 - t0
    meta = stream.metadata
    info: dict[str, Any] = {
        "path": stream.path,
        "format": meta.get("format", stream.format_name),
        "events": n,
        "on": on,
        "off": n - on,
        "t_start_us": t0,
        "t_end_us": t1,
        "duration_us": duration,
        "rate_eps": (n / (duration * 1e-6)) if duration > 0 else None,
        "width": stream.geometry.width,
        "height": stream.geometry.height,
    }
    if on_unsorted == "drop":
        info["dropped"] = dropped_count(stream)
    if "topic" in meta:
        info["topic"] = meta["topic"]
    if "topics" in meta:
        info["topics"] = [dict(t) for t in meta["topics"]]
    return info


@click.command("info")
@click.argument("path")
@click.option("--topic", default=None, help="Event topic of a ROS bag (default: found by type).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--chunk-size", type=click.IntRange(min=1), default=DEFAULT_CHUNK_SIZE,
              show_default=True, help="Events read per chunk.")
@on_unsorted_option
@geometry_options
def info(path: str, topic: str | None, as_json: bool, chunk_size: int, on_unsorted: str,
         width: int | None, height: int | None) -> None:
    """Describe the event recording PATH: counts, time span, rate, sensor size, bag topics."""
    with _open(path, topic, chunk_size, width, height, on_unsorted) as stream:
        summary = summarize(stream, on_unsorted)
    if as_json:
        click.echo(json.dumps(summary))
        return
    rate = summary["rate_eps"]
    lines = [
        f"file        {summary['path']} ({summary['format']})",
        f"events      {summary['events']:,} (ON {summary['on']:,}, OFF {summary['off']:,})",
        f"time        {summary['t_start_us']} .. {summary['t_end_us']} us "
        f"(duration {summary['duration_us'] / 1e6:.6f} s)",
        f"mean rate   {'-' if rate is None else f'{rate / 1e6:.3f} M events/s'}",
        f"sensor      {summary['width']} x {summary['height']}",
    ]
    if "dropped" in summary:
        dropped = summary["dropped"]
        lines.append(f"dropped     {'unknown' if dropped is None else f'{dropped:,}'} unsorted "
                     "events (--on-unsorted drop)")
    if "topic" in summary:
        lines.append(f"event topic {summary['topic']}")
    for t in summary.get("topics", []):
        lines.append(f"  topic {t['name']}  [{t['type']}]  {t['count']} messages")
    click.echo("\n".join(lines))


@click.command("convert")
@click.argument("src")
@click.argument("dst")
@click.option("--topic", default=None, help="Event topic of a ROS bag input.")
@click.option("--chunk-size", type=click.IntRange(min=1), default=DEFAULT_CHUNK_SIZE,
              show_default=True, help="Events per chunk (memory stays bounded by it).")
@click.option("--format", "fmt", default=None,
              type=click.Choice(["text", "npy", "npz", "hdf5", "rosbag1", "rosbag2"]),
              help="Output format (default: from DST's extension; a path ending in / is a ROS 2 bag).")
@click.option("--width", type=click.IntRange(min=1), default=None, help="Sensor width of SRC.")
@click.option("--height", type=click.IntRange(min=1), default=None, help="Sensor height of SRC.")
@on_unsorted_option
def convert(src: str, dst: str, topic: str | None, chunk_size: int, fmt: str | None,
            width: int | None, height: int | None, on_unsorted: str) -> None:
    """Convert the recording SRC into DST (text, .npy, .npz, .h5, .bag, ROS 2 folder), streaming."""
    if os.path.exists(dst) and os.path.exists(src) and os.path.samefile(src, dst):
        raise ConfigError(f"convert: {dst} is the input file")
    with _open(src, topic, chunk_size, width, height, on_unsorted) as stream:
        total = len(stream) if hasattr(stream, "__len__") else None
        with _progress(f"{os.path.basename(src)} -> {os.path.basename(dst.rstrip('/'))}",
                       total) as progress:
            task = progress.add_task("convert", total=total)
            write_events(dst, _tracked(stream, progress, task), geometry=stream.geometry,
                         format=fmt)
            done = int(progress.tasks[0].completed)
        dropped = dropped_count(stream) if on_unsorted == "drop" else None
    note = "" if dropped is None else f" (dropped {dropped:,} unsorted events)"
    click.echo(f"wrote {done:,} events to {dst}{note}", err=True)


COMMANDS = [info, convert]
