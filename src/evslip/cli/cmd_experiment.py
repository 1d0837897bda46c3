"""``evslip experiment``: rerun the paper's experiments on the simulator, locally or on Dask; a
thin shell over :func:`evslip.experiments.protocols.run_experiment`."""

from __future__ import annotations

import os

import click

from evslip.cli.checks import (
    SEED,
    alias_value,
    check_folder_outputs,
    check_outputs,
    overwrite_option,
)
from evslip.errors import ConfigError

NAMES = ("accuracy", "accuracy-noise", "sampling-rate", "noise-levels", "features", "detectors",
         "suppression", "all")


@click.command("experiment")
@click.argument("name", type=click.Choice(NAMES))
@click.option("--trials", type=click.IntRange(1, 100_000), default=None,
              help="Trials per experiment (suppression: per condition). Default: the paper's.")
@click.option("--workers", type=click.IntRange(1, 256), default=1, show_default=True,
              help="Worker processes of the local Dask cluster (1 = in this process, no Dask; "
                   "more than the machine's cores only adds overhead).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on an existing Dask cluster, e.g. tcp://host:8786.")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Base seed of the trials.")
@click.option("--quick", is_flag=True,
              help="Shortened scenarios without the moving LED (smoke runs, CI; see "
                   "docs/experiments.md). Not comparable with the paper.")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True,
              help="Output directory: OUT/<experiment>/results.json, *.csv, *.png, report.html.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--no-progress", is_flag=True, hidden=True,
              help="Deprecated spelling of --quiet.")
@overwrite_option
def experiment(name, trials, workers, scheduler, seed, quick, out, quiet, no_progress,
               overwrite):
    """Run experiment NAME of the paper (or `all`) and write its results and report.

    Trials are independent Dask tasks: the results do not depend on --workers; a failed trial
    is reported with its seed and the others are kept.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from evslip.experiments.protocols import ALL, run_experiment

    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    quiet = alias_value(quiet, no_progress, "--quiet", "--no-progress", unset=False)
    # before any trial: OUT/<experiment>/ holds no file yet (unless --overwrite) and none that
    # is a link, a device or a FIFO; every file is then written aside and renamed into place
    check_folder_outputs("--out", out, [], overwrite=overwrite)
    for each in (ALL if name == "all" else (name,)):
        check_folder_outputs("--out", os.path.join(out, each), None, overwrite=overwrite)
    if name == "all" and os.path.isdir(out):  # (a folder still to be made holds no report)
        check_outputs({"--out": os.path.join(out, "report.html")}, overwrite=overwrite)
    failed: list[str] = []
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[last]}"), TimeElapsedColumn(),
                  disable=quiet, transient=False) as bar:
        task_id = {}

        def progress(outcome, done, total):
            key = outcome.spec.experiment
            if key not in task_id:
                task_id[key] = bar.add_task(key, total=total, last="")
            status = "ok" if outcome.ok else f"FAILED (seed {outcome.spec.seed})"
            if not outcome.ok:
                failed.append(f"{key} trial {outcome.spec.index} seed {outcome.spec.seed}: "
                              f"{outcome.error}")
            bar.update(task_id[key], completed=done,
                       last=f"trial {outcome.spec.index} {status}")

        results = run_experiment(name, trials=trials, workers=workers, scheduler=scheduler,
                                 seed=seed, quick=quick, out=out, progress=progress)
    for res in results.values():
        click.echo(f"{res['experiment']}: {res['n_trials'] - res['n_failed']}/{res['n_trials']} "
                   f"trials ok, {res['wall_s']:.1f} s")
        for c in res.get("claims", []):
            click.echo(f"  {c['claim']}: {c['measured']} (paper: {c['paper']}) -> {c['verdict']}")
        click.echo(f"  report: {out}/{res['experiment']}/report.html")
    if name == "all":
        click.echo(f"report: {out}/report.html")
    for line in failed:
        click.echo(f"failed: {line}", err=True)
    if failed:
        raise SystemExit(1)


COMMANDS = [experiment]
