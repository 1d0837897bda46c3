"""``evslip detect``: slip detection of a recording (Algorithm 2), a thin shell over
:func:`evslip.detection.pipeline.detect`."""

from __future__ import annotations

import json
import math

import click

from evslip.cli.checks import (
    WINDOW_US,
    alias_value,
    check_outputs,
    figure_path,
    overwrite_option,
)
from evslip.cli.io_options import (
    columns_option,
    dropped_count,
    geometry_options,
    on_unsorted_option,
    reader_options,
)
from evslip.detection.detectors import APPROACHES
from evslip.errors import ConfigError, DetectionError, EventFormatError
from evslip.io.atomic import atomic_outputs


def parse_sampling(text: str) -> tuple[float, float]:
    """``"START:END"`` (seconds from the first event) -> ``(start_s, end_s)``."""
    parts = text.split(":")
    if len(parts) != 2:
        raise ConfigError(f"--sampling-s must be START:END in seconds, got {text!r}")
    try:
        start, end = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(f"--sampling-s must be START:END in seconds, got {text!r}") from None
    if not (math.isfinite(start) and math.isfinite(end)):
        raise ConfigError(f"--sampling-s bounds must be finite, got {text!r}")
    return start, end


def _read_wrench(path: str, fmt: str, topic: str | None):
    """The F/T series of a bag input: required with ``--ft-topic``, optional otherwise."""
    is_bag = fmt.startswith("rosbag")
    if not is_bag:
        if topic is not None:
            raise DetectionError(f"--ft-topic needs a ROS bag input; {path} is {fmt!r}")
        return None
    from evslip.io.rosbag import read_wrench

    if topic is not None:
        wrench = read_wrench(path, topic)
        if wrench.size == 0:
            raise DetectionError(f"the F/T topic {topic!r} of {path} holds no sample")
        return wrench
    try:
        wrench = read_wrench(path)
    except EventFormatError as exc:
        click.echo(f"note: no F/T series used ({exc.reason})", err=True)
        return None
    return wrench if wrench.size else None


@click.command("detect")
@click.argument("input_path", metavar="IN", type=click.Path(exists=True))
@click.option("--approach", type=click.Choice(sorted(APPROACHES)), required=True,
              help="baseline (raw counts), feature (edge AND corner), edge or corner only.")
@click.option("--detector", type=click.Choice(["harris", "fast", "arcstar"]), default="harris",
              show_default=True, help="Feature detector labelling edges and corners.")
@click.option("--preset", default="paper", show_default=True,
              help="Feature detector preset (paper, rpg, ...).")
@click.option("--window-us", type=WINDOW_US, default=500, show_default=True,
              help="Window length in microseconds (paper: 500; 10000 for its 10 ms comparison).")
@click.option("--step-us", type=int, default=None,
              help="Step between window starts (default: the window; must divide it).")
@click.option("--sampling-s", "sampling_s", default=None, metavar="START:END",
              help="Motion-free noise-sampling interval, seconds from the first event "
                   "(required).")
@click.option("--sampling", "old_sampling", default=None, metavar="START:END", hidden=True,
              help="Deprecated spelling of --sampling-s.")
@click.option("--sbias", type=float, default=0.1, show_default=True, help="Sampling bias S_bias.")
@click.option("--floor", type=float, default=1.0, show_default=True,
              help="Least noise threshold in events per window (see docs/detection.md).")
@click.option("--features/--no-features", "with_features", default=None,
              help="Also label features for the baseline (to plot them); default: when needed.")
@click.option("--topic", default=None,
              help="Event topic of a ROS bag input (default: found by message type).")
@click.option("--ft-topic", default=None,
              help="WrenchStamped topic of a bag input (default: the bag's only one, if any).")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Write the result as JSON.")
@click.option("--windows", "windows_path", type=click.Path(dir_okay=False), default=None,
              help="Write the per-window counts and decisions as CSV.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Draw the paper-style figure (PNG, PDF or SVG).")
@click.option("--json", "as_json", is_flag=True, help="Print the result JSON on stdout.")
@overwrite_option
@on_unsorted_option
@columns_option
@geometry_options
def detect(input_path, approach, detector, preset, window_us, step_us, sampling_s, old_sampling,
           sbias, floor, with_features, topic, ft_topic, out_path, windows_path, plot_path,
           as_json, overwrite, on_unsorted, columns, width, height):
    """Detect incipient and gross slip in the recording IN (any format evslip reads)."""
    from evslip.detection.pipeline import detect as run_detect
    from evslip.io import detect_format, open_events

    sampling = alias_value(sampling_s, old_sampling, "--sampling-s", "--sampling")
    if sampling is None:
        raise ConfigError("--sampling-s START:END is required (the motion-free interval, "
                          "seconds from the first event)")
    start_end = parse_sampling(sampling)
    figure_path(plot_path, "--plot")
    outputs = {"--out": out_path, "--windows": windows_path, "--plot": plot_path}
    check_outputs(outputs, inputs={"IN": input_path}, overwrite=overwrite)
    options = reader_options(on_unsorted, width, height, path=input_path, topic=topic,
                             columns=columns)
    # The F/T series first: a missing topic is reported before the (longer) event decoding.
    wrench = _read_wrench(input_path, detect_format(input_path), ft_topic)
    # Streamed chunk by chunk: memory bounded by a chunk and the per-window results (the
    # figure draws the per-window counts; no per-event labels are kept).
    with open_events(input_path, **options) as stream:
        result = run_detect(stream, approach=approach, detector=detector, preset=preset,
                            window_us=window_us, step_us=step_us, sampling=start_end,
                            sbias=sbias, floor=floor, with_features=with_features,
                            wrench=wrench, keep_labels=False)
        dropped = dropped_count(stream) if on_unsorted == "drop" else None
    if on_unsorted == "drop":
        click.echo(f"note: dropped {'an unknown number of' if dropped is None else f'{dropped:,}'} "
                   "unsorted events (--on-unsorted drop)", err=True)
    doc = result.to_json()
    for warning in result.warnings:  # also in the JSON ("warnings", "sampling.quiet")
        click.echo(f"warning: {warning}", err=True)
    # written aside, renamed into place together once all are complete (evslip.io.atomic)
    with atomic_outputs(outputs) as part:
        if out_path:
            with open(part["--out"], "x", encoding="utf-8") as fh:
                json.dump(doc, fh, indent=2)
        if windows_path:
            result.write_windows(part["--windows"])
        if plot_path:
            from evslip.viz.slip_figure import plot_detection  # matplotlib only when plotting

            plot_detection(result, part["--plot"])
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    # One convention for printed times (docs/detection.md): seconds from the first event, whose
    # absolute time is said once; the JSON keeps absolute microseconds.
    click.echo(result.summary(input_path))


COMMANDS = [detect]
