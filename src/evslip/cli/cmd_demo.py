"""``evslip demo``: one complete closed-loop manipulation trial on the simulator (or a user's
recording) with a per-phase table, Q_sm and an HTML report; a thin shell over
:mod:`evslip.experiments.demo`."""

from __future__ import annotations

import sys
import time

import click

from evslip.cli.checks import SEED, Seconds, check_folder_outputs, overwrite_option


def _fmt(v, spec="{:.1f}") -> str:
    return "-" if v is None else spec.format(v)


@click.command("demo")
@click.option("--out", "out", type=click.Path(file_okay=False), default="results/demo",
              show_default=True, help="Where report.html, task.png and summary.json go.")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of the trial.")
@click.option("--scenario", default="manipulation", show_default=True,
              help="Simulator scenario (manipulation, lift-slip, load, ...).")
@click.option("--input", "input_path", type=click.Path(exists=True), default=None,
              help="Run detection and control on this recording instead of the simulator.")
@click.option("--sampling-s", type=Seconds(positive=True), default=0.5, show_default=True,
              help="With --input: noise-sampling interval, the first N seconds (nothing moves).")
@overwrite_option
def demo(out, seed, scenario, input_path, sampling_s, overwrite):
    """Event-based slip detection and fuzzy grip-force control, end to end, with a report."""
    # before any work: the files it writes are not links, devices, FIFOs or the input, and
    # exist only with --overwrite (the report and the figure are written aside, then renamed)
    check_folder_outputs("--out", out, ["report.html", "task.png", "summary.json"],
                         overwrite=overwrite, inputs={"--input": input_path})
    from rich.console import Console
    from rich.table import Table

    from evslip.experiments import demo as d

    # A report table must not be squeezed into 80 columns when the output is a pipe or a log.
    console = Console(width=None if sys.stdout.isatty() else 110)
    start = time.perf_counter()
    if input_path is not None:
        s = d.demo_recording(input_path, out, sampling_s=sampling_s)
        table = Table(title=f"{input_path}: slip episodes")
        for col in ("#", "start s", "length ms", "incipient edges", "incipient corners",
                    "force commanded %"):
            table.add_column(col, justify="right")
        for r in s["episode_rows"]:
            table.add_row(str(r[0]), f"{r[1]:.4f}", f"{r[2]:.1f}", str(r[3]), str(r[4]),
                          _fmt(r[5]))
        console.print(f"times from the first event at t0 = {s['t0_us']} us")
        console.print(table)
        console.print(f"{len(s['episodes'])} slip episodes, N_control = {s['n_control']}")
    else:
        console.print(f"evslip demo: '{scenario}' closed loop on the simulator, seed {seed} "
                      "(feature-based detector + fuzzy controller)...")
        s = d.demo_simulation(out, seed=seed, scenario=scenario)
        table = Table(title=f"{scenario}, seed {seed}: per phase")
        for col in ("phase", "start s", "slips detected", "commands", "grip force commanded %",
                    "true slips", "true slip travel mm"):
            table.add_column(col, justify="right")
        for p in s["phases"]:
            table.add_row(p["phase"], f"{p['start_s']:.2f}", str(p["slips_detected"]),
                          str(p["commands"]), _fmt(p["force_commanded_pct"]),
                          str(p["true_slips"]), f"{p['true_travel_mm']:.2f}")
        console.print(table)
        q = s["qsm"]
        if q.get("qsm_mm") is None:
            console.print(f"Q_sm: not computed ({q.get('reason')})")
        else:
            console.print(f"N_control = {s['n_control']};  Q_sm = {q['qsm_mm']:.2f} mm "
                          f"({q['qsm_px']:.1f} px) from corner events; true displacement "
                          f"{q['true_mm']:.2f} mm")
    console.print(f"report: {out}/report.html  ({time.perf_counter() - start:.1f} s)")


COMMANDS = [demo]
