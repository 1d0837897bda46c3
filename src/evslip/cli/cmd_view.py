"""``evslip view``: a recording, a run log or a simulator output folder in the Rerun viewer; a
thin shell over :mod:`evslip.viz.rerun_view`."""

from __future__ import annotations

import os

import click

from evslip.cli.checks import WINDOW_US, check_outputs, overwrite_option
from evslip.cli.io_options import geometry_options, on_unsorted_option, reader_options
from evslip.detection.detectors import APPROACHES
from evslip.errors import ConfigError

#: The image span option, shared with ``evslip run --view``.
SPAN_MS = click.FloatRange(min=0.5, max=10_000.0)


def serve_until_ctrl_c(viewer) -> None:
    """Keep the web viewer up until Ctrl-C (it holds the data for the browser)."""
    from evslip.viz import rerun_view as rv

    click.echo(rv.web_viewer_message(viewer), err=True)
    click.echo("serving; Ctrl-C stops", err=True)
    try:
        viewer.process.wait()
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()


@click.command("view")
@click.argument("path", metavar="PATH", type=click.Path(exists=True))
@click.option("--save", "save_path", type=click.Path(dir_okay=False), default=None,
              help="Write the view to an .rrd file (open it with 'rerun FILE').")
@click.option("--web", is_flag=True,
              help="Serve the web viewer on 127.0.0.1 (no display needed); Ctrl-C stops.")
@click.option("--span-ms", type=SPAN_MS, default=20.0, show_default=True,
              help="Event time gathered into one event image.")
@click.option("--approach", type=click.Choice(sorted(APPROACHES)), default="feature",
              show_default=True, help="Detection approach (recordings and simulator folders).")
@click.option("--detector", type=click.Choice(["harris", "fast", "arcstar"]), default="harris",
              show_default=True, help="Feature detector labelling edges and corners.")
@click.option("--preset", default="paper", show_default=True, help="Feature detector preset.")
@click.option("--window-us", type=WINDOW_US, default=500, show_default=True,
              help="Window length in microseconds.")
@click.option("--sampling-s", "sampling", default=None, metavar="START:END",
              help="Noise-sampling interval, seconds from the first event (default: the "
                   "simulator's sampling stage, else 0:1).")
@click.option("--sbias", type=float, default=0.1, show_default=True, help="Sampling bias S_bias.")
@click.option("--floor", type=float, default=1.0, show_default=True,
              help="Least noise threshold in events per window.")
@overwrite_option
@on_unsorted_option
@geometry_options
def view(path, save_path, web, span_ms, approach, detector, preset, window_us, sampling, sbias,
         floor, overwrite, on_unsorted, width, height):
    """Show PATH in the Rerun viewer: a recording (any format evslip reads, with its detection
    as `evslip detect` computes it), a run log (`evslip run --log`) or an `evslip simulate`
    folder (with its truth). Without --save or --web it opens the native viewer."""
    from evslip.cli.cmd_detect import parse_sampling
    from evslip.viz import rerun_view as rv

    check_outputs({"--save": save_path}, inputs={"PATH": path}, overwrite=overwrite)
    settings = rv.DetectSettings(approach=approach, detector=detector, preset=preset,
                                 window_us=window_us, sbias=sbias, floor=floor,
                                 sampling=parse_sampling(sampling) if sampling else None)
    options = reader_options(on_unsorted, width, height)
    truth = rv.is_sim_folder(path)
    if not truth and os.path.isdir(path):
        raise ConfigError(f"{path} is a folder but not an 'evslip simulate' output (events.h5 "
                          "and truth.npz expected)")
    destination, viewer = rv.open_destination(save=save_path, web=web, name=str(path),
                                              truth=truth)
    try:
        rec = destination.open()
        summary = rv.view_path(path, rec, settings=settings, span_ms=span_ms,
                               reader_options=options)
    except BaseException:
        if viewer is not None:
            viewer.stop()
        raise
    rec.flush()
    text = f"{path}: {summary['kind']}"
    if "windows" in summary:
        text += f", {summary['windows']} windows"
    if "episodes" in summary:
        text += f", {summary['episodes']} slip episode(s)"
    click.echo(text)
    if save_path:
        rec.disconnect()
        click.echo(f"view: {save_path} (open with 'rerun {save_path}')")
    if viewer is not None:
        serve_until_ctrl_c(viewer)


COMMANDS = [view]
