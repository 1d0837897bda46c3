"""What the commands reading recordings share: reader options, opening, progress, summaries."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import click
import numpy as np

from evslip.core import SensorGeometry
from evslip.errors import ConfigError
from evslip.io import EventStream, detect_format, open_events
from evslip.io.atomic import check_interrupt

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


COLUMNS_HELP = (
    "Text/CSV input only: the column order, e.g. txyp or xytp. It wins over the file's header "
    "line, which is then skipped (for a header evslip cannot read, such as other tools' names).")


def columns_option(command: Any) -> Any:
    """``--columns ORDER``: the column order of a text/CSV input (wins over its header)."""
    return click.option("--columns", default=None, metavar="ORDER", help=COLUMNS_HELP)(command)


def geometry_options(command: Any) -> Any:
    """``--width`` / ``--height``: pin the sensor size (events outside it are an error)."""
    command = click.option("--height", type=click.IntRange(min=1), default=None,
                           help="Sensor height in pixels (with --width).")(command)
    return click.option("--width", type=click.IntRange(min=1), default=None,
                        help="Sensor width in pixels (with --height); overrides the size the file "
                             "gives or implies, and any event outside it is an error.")(command)


def reader_options(on_unsorted: str = "error", width: int | None = None,
                   height: int | None = None, *, path: str | None = None,
                   topic: str | None = None, columns: str | None = None) -> dict[str, Any]:
    """The reader options (``geometry``, ``on_unsorted``, ``topic``, ``columns``) asked for by
    the CLI flags; ``--topic`` only for a bag ``path``, ``--columns`` only for a text one."""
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
    if topic is not None or columns is not None:
        fmt = detect_format(path)
        if topic is not None:
            if fmt not in _BAG_FORMATS:
                raise ConfigError(f"--topic applies to ROS bags; {path} is {fmt}")
            options["topic"] = topic
        if columns is not None:
            if fmt != "text":
                raise ConfigError(f"--columns applies to text/CSV files; {path} is {fmt}")
            options["columns"] = columns
    return options


def dropped_count(stream: EventStream) -> int | None:
    """Events a stream dropped under ``on_unsorted="drop"`` (``None`` if it does not count)."""
    dropped = getattr(stream, "dropped", None)
    return None if dropped is None else int(dropped)


def open_stream(path: str, topic: str | None, chunk_size: int, width: int | None = None,
                height: int | None = None, on_unsorted: str = "error",
                columns: str | None = None) -> EventStream:
    """Open PATH for streaming with the CLI's reader options (``--topic`` only for bags,
    ``--columns`` only for text/CSV)."""
    options = reader_options(on_unsorted, width, height, path=path, topic=topic,
                             columns=columns)
    return open_events(path, chunk_size=chunk_size, format=detect_format(path), **options)


def progress_bar(what: str, total: int | None) -> Progress:
    """A transient progress bar on stderr (disabled when stderr is not a terminal)."""
    # rich is imported only by the commands that draw a progress bar (start-up time)
    from rich.console import Console
    from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    columns = [SpinnerColumn(), TextColumn(f"[bold]{what}"), BarColumn(),
               TextColumn("{task.completed:,.0f} events"), TimeElapsedColumn()]
    return Progress(*columns, console=console, transient=True,
                    disable=not console.is_terminal)


def tracked(stream: EventStream, progress: Progress, task: Any) -> Iterator[np.ndarray]:
    """The chunks of ``stream``, advancing ``task`` of ``progress`` by their sizes (and raising
    a Ctrl-C deferred by :func:`evslip.io.atomic.deferred_interrupts` between them)."""
    for chunk in stream:
        check_interrupt()
        progress.update(task, advance=chunk.shape[0])
        yield chunk


def summarize(stream: EventStream, on_unsorted: str = "error") -> dict[str, Any]:
    """The ``evslip info`` figures of a stream (reads it once, chunk by chunk); with
    ``on_unsorted="drop"`` also ``dropped``, the unsorted events skipped."""
    n = on = 0
    t0 = t1 = None
    total = len(stream) if hasattr(stream, "__len__") else None
    with progress_bar("reading", total) as bar:
        task = bar.add_task("read", total=total)
        for chunk in tracked(stream, bar, task):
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
