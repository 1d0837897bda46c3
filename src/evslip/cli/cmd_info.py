"""``evslip info``: describe an event recording (streaming) or an evslip run log."""

from __future__ import annotations

import json

import click

from evslip.cli.checks import CHUNK_SIZE
from evslip.cli.io_options import (
    columns_option,
    geometry_options,
    on_unsorted_option,
    open_stream,
    summarize,
)
from evslip.errors import ConfigError, EvslipError
from evslip.io import DEFAULT_CHUNK_SIZE, detect_format


def _is_runlog(path: str) -> bool:
    """``path`` is an evslip run log; h5py and the runtime are imported only for an HDF5 file
    (``evslip info`` of a text or bag recording starts as fast as before)."""
    try:
        if detect_format(path) != "hdf5":
            return False
    except (OSError, EvslipError):  # the reader's own error follows, with its message
        return False
    from evslip.runtime.runlog import is_runlog

    return is_runlog(path)


@click.command("info")
@click.argument("path")
@click.option("--topic", default=None, help="Event topic of a ROS bag (default: found by type).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--chunk-size", type=CHUNK_SIZE, default=DEFAULT_CHUNK_SIZE,
              show_default=True, help="Events read per chunk.")
@on_unsorted_option
@columns_option
@geometry_options
def info(path: str, topic: str | None, as_json: bool, chunk_size: int, on_unsorted: str,
         columns: str | None, width: int | None, height: int | None) -> None:
    """Describe the event recording PATH: counts, time span, rate, sensor size, bag topics;
    or the run log PATH written by ``evslip run --log``: its source, task, stages, episodes,
    commands, latency and faults."""
    if _is_runlog(path):
        from evslip.runtime.runlog import read_runlog

        given = [name for name, value in (("--topic", topic), ("--width", width),
                                          ("--height", height), ("--columns", columns))
                 if value is not None]
        given += ["--on-unsorted"] if on_unsorted != "error" else []
        if given:
            raise ConfigError(f"{', '.join(given)} apply to event recordings; {path} is an "
                              "evslip run log")
        log = read_runlog(path)
        click.echo(json.dumps(log.overview(), allow_nan=False) if as_json else log.describe())
        return
    with open_stream(path, topic, chunk_size, width, height, on_unsorted, columns) as stream:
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


COMMANDS = [info]
