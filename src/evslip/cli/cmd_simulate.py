"""``evslip simulate``: run a simulated grasp trial open loop and write its files
(a thin shell over :class:`evslip.sim.simulation.Simulation` and :mod:`evslip.sim.outputs`)."""

from __future__ import annotations

import json
import os

import click

from evslip.cli.checks import OVERWRITE_HELP, SEED, Seconds, alias_value, check_folder_outputs
from evslip.errors import ConfigError

_SCENARIOS = ("noise", "load", "load-noise", "lift-slip", "manipulation")
_NOISE = ("clean", "davis240c", "noisy")


@click.command("simulate")
@click.argument("scenario", type=click.Choice(_SCENARIOS))
@click.option("--seed", type=SEED, default=0, show_default=True,
              help="Seeds the scenario (drop height, timing, offsets) and every noise source.")
@click.option("--duration", "duration_s", type=Seconds(3600.0, positive=True), default=None,
              help="Seconds to simulate, at most an hour (default: the scenario's length).")
@click.option("--sampling-s", "sampling_s", type=Seconds(3600.0), default=None,
              help="Seconds of the quiet sampling stage before the grasp; the scenario's "
                   "later phases move with it (default: the scenario's, 1 s).")
@click.option("--sampling", "old_sampling_s", type=Seconds(3600.0), default=None, hidden=True,
              help="Deprecated spelling of --sampling-s.")
@click.option("--noise", type=click.Choice(_NOISE), default="davis240c", show_default=True,
              help="DVS pixel-model preset.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Directory for events.h5, run.bag, truth.json, truth.npz, preview.png.")
@click.option("--no-bag", is_flag=True, help="Skip the ROS 1 bag.")
@click.option("--overwrite", is_flag=True, help=OVERWRITE_HELP)
@click.option("--quiet", is_flag=True, help="No progress bar.")
def simulate(scenario, seed, duration_s, sampling_s, old_sampling_s, noise, out_dir, no_bag,
             overwrite, quiet):
    """Simulate SCENARIO (noise, load, load-noise, lift-slip, manipulation) and write its files.

    Every scenario starts with a quiet sampling stage; truth.json gives the slip onsets
    (``slip_onsets_us``) and the task phases.
    """
    from evslip.io.atomic import atomic_files

    sampling_s = alias_value(sampling_s, old_sampling_s, "--sampling-s", "--sampling")
    if duration_s is not None and not (duration_s > 0):
        raise ConfigError(f"--duration must be positive, got {duration_s}")
    if sampling_s is not None and not (sampling_s >= 0):
        raise ConfigError(f"--sampling-s must be >= 0 s, got {sampling_s}")
    names = ["events.h5", "truth.json", "truth.npz", "preview.png"] + ([] if no_bag
                                                                       else ["run.bag"])
    # before simulating: the files are checked (no link, device, FIFO; none exists unless
    # --overwrite), then written aside and each renamed into --out when all are complete
    check_folder_outputs("--out", out_dir, names, overwrite=overwrite)

    from evslip.sim.outputs import write_outputs
    from evslip.sim.scenarios import make_scenario
    from evslip.sim.simulation import Simulation

    built = make_scenario(scenario, seed=seed,
                          **({} if sampling_s is None else {"sampling_s": sampling_s}))
    sim = Simulation(built, seed=seed, noise=noise)
    end_s = sim.scenario.duration_s if duration_s is None else duration_s
    if quiet:
        result = sim.run_open_loop(duration_s)
    else:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        columns = (TextColumn(f"simulating {scenario}"), BarColumn(),
                   TextColumn("{task.completed:.2f}/{task.total:.2f} s"), TimeElapsedColumn())
        with Progress(*columns, transient=True) as bar:
            task = bar.add_task("sim", total=end_s)
            result = sim.run_open_loop(
                duration_s, progress=lambda t_us, _end: bar.update(task, completed=t_us / 1e6))
    with atomic_files(out_dir, names, overwrite=overwrite) as stage:
        written = write_outputs(result, stage, bag=not no_bag)
    paths = {kind: os.path.join(out_dir, os.path.basename(p)) for kind, p in written.items()}
    summary = {"scenario": scenario, "seed": seed, "duration_s": end_s,
               "events": int(result.events.shape[0]),
               "slip_onsets_us": result.truth["slip_onsets_us"], "files": paths}
    click.echo(json.dumps(summary, indent=1))


COMMANDS = [simulate]
