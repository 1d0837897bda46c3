"""``evslip control``: the grip force the fuzzy controller commands for an incipient slip, and
its control-surface figure; a thin shell over :mod:`evslip.control`."""

from __future__ import annotations

import json
import math

import click

from evslip.cli.checks import check_outputs, figure_path, overwrite_option
from evslip.control import (
    DEFAULT_CORNER_RANGE,
    DEFAULT_EDGE_RANGE,
    FuzzyController,
    load_controller,
    make_paper_controller,
)
from evslip.errors import ConfigError


def parse_range(text: str, option: str) -> tuple[float, float]:
    """``"MIN:MAX"`` -> ``(min, max)``."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(f"{option} must be MIN:MAX, got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ConfigError(f"{option} needs finite MIN < MAX, got {text!r}")
    return lo, hi


def _controller(config: str | None, edge_range: str | None,
                corner_range: str | None) -> FuzzyController:
    if config is not None:
        if edge_range is not None or corner_range is not None:
            raise ConfigError("--edge-range/--corner-range apply to the paper preset; with "
                              "--config edit the ranges in the file")
        ctl = load_controller(config)
        if ctl.input_names != ("edge", "corner"):
            raise ConfigError(f"{config}: evslip control needs the inputs 'edge' and 'corner' "
                              f"(in that order), the file has {', '.join(ctl.input_names)}")
        return ctl
    er = DEFAULT_EDGE_RANGE if edge_range is None else parse_range(edge_range, "--edge-range")
    cr = DEFAULT_CORNER_RANGE if corner_range is None else parse_range(corner_range,
                                                                        "--corner-range")
    return make_paper_controller(er, cr)


@click.command("control")
@click.option("--edge", type=float, help="Edge count is_e of the incipient-slip window.")
@click.option("--corner", type=float, help="Corner count is_c of the incipient-slip window.")
@click.option("--edge-range", metavar="MIN:MAX",
              help=f"Range of the edge sets (default {DEFAULT_EDGE_RANGE[0]:g}:"
                   f"{DEFAULT_EDGE_RANGE[1]:g}).")
@click.option("--corner-range", metavar="MIN:MAX",
              help=f"Range of the corner sets (default {DEFAULT_CORNER_RANGE[0]:g}:"
                   f"{DEFAULT_CORNER_RANGE[1]:g}).")
@click.option("--config", type=click.Path(dir_okay=False),
              help="Controller TOML file instead of the paper preset.")
@click.option("--json", "as_json", is_flag=True, help="Print {\"force\": ...} as JSON.")
@click.option("--surface", type=click.Path(dir_okay=False),
              help="Draw the control surface and membership functions to this image file.")
@overwrite_option
def control(edge, corner, edge_range, corner_range, config, as_json, surface, overwrite):
    """Grip force (% of the holding force) for an incipient slip of EDGE and CORNER events,
    by the paper's Mamdani controller (Algorithm 3, Table III) or a --config file."""
    figure_path(surface, "--surface")
    check_outputs({"--surface": surface}, inputs={"--config": config}, overwrite=overwrite)
    for name, value in (("--edge", edge), ("--corner", corner)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{name} is a count of events: a finite number >= 0, got {value}")
    ctl = _controller(config, edge_range, corner_range)
    if surface is None and (edge is None or corner is None):
        raise ConfigError("give --edge and --corner (or --surface FILE)")
    if (edge is None) != (corner is None):
        raise ConfigError("give both --edge and --corner")
    if surface is not None:
        from evslip.viz.control_surface import plot_control_surface

        plot_control_surface(ctl, surface)
        if not as_json:
            click.echo(f"wrote {surface}")
    if edge is None:
        return
    force = ctl.decide(edge, corner)
    clipped = ctl.clipped(edge, corner)
    if as_json:
        doc = {"force": force} if force is not None else {"force": None,
                                                          "reason": "no rule fires"}
        doc["clipped"] = bool(clipped)
        if clipped:
            doc["clipped_inputs"] = list(clipped)
        click.echo(json.dumps(doc))
        return
    for name in clipped:  # the controller decided on the universe's bound, not the value
        var = next(v for v in ctl.spec.inputs if v.name == name)
        value = edge if name == ctl.input_names[0] else corner
        click.echo(f"note: {name} = {value:g} lies outside its universe {var.low:g}:{var.high:g} "
                   "and was clipped to it", err=True)
    if force is None:
        click.echo("no command (no rule fires)")
    else:
        click.echo(f"{force:.4f} %")


COMMANDS = [control]
