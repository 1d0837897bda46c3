"""``evslip run``: the online slip-control loop on a recording, the simulator, a ROS topic or a
live camera; a thin shell over :mod:`evslip.runtime`."""

from __future__ import annotations

import dataclasses
import json
import math
import sys

import click

from evslip.cli.checks import SEED, WINDOW_US, Seconds, check_outputs, overwrite_option
from evslip.errors import ConfigError


def _parse_speed(text: str) -> float | None:
    if text.lower() in ("max", "inf"):
        return None
    try:
        speed = float(text)
    except ValueError:
        raise ConfigError(f"--speed must be 'max' or a positive factor, got {text!r}") from None
    if not (math.isfinite(speed) and speed >= 1e-3):
        raise ConfigError(f"--speed must be 'max' or a factor of real time >= 0.001, got "
                          f"{text!r}")
    return speed


def _last_stage_before_done(pipeline) -> str:
    names = [c.stage.name for c in pipeline.machine.history if c.stage.name != "DONE"]
    return names[-1] if names else "IDLE"


def _progress_line(pipeline, _step) -> str:
    s = pipeline.summary()
    lat = s["latency"]
    force = "-" if s["force_pct"] is None else f"{s['force_pct']:.1f} %"
    figure = lat["latency"] if lat["latency"]["n"] else lat["processing"]
    p99 = figure["p99_us"]
    return (f"{s['stage']:<10} windows {s['windows']:>7}  slip windows {s['slip_windows']:>5}  "
            f"episodes {s['episodes']:>3}  force {force:>8}  p99 "
            f"{'-' if p99 != p99 else f'{p99:.0f} us'}  misses {lat['deadline_misses']}")


@click.command("run")
@click.argument("source", metavar="SOURCE")
@click.option("--speed", default="max", show_default=True,
              help="Replay pace: 'max' (as fast as possible) or a factor of real time (1 = live; "
                   "at least 0.001).")
@click.option("--task", "task_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Task script (TOML): stages, detection, forces (see docs/runtime.md).")
@click.option("--gripper", type=click.Choice(["none", "sim", "topic", "baxter"]), default=None,
              help="Where grip commands go (default: sim for sim:NAME sources, else none).")
@click.option("--gripper-topic", default="/evslip/grip_force", show_default=True,
              help="std_msgs/Float64 topic of --gripper topic.")
@click.option("--baxter-side", type=click.Choice(["left", "right"]), default="left",
              show_default=True, help="Arm of --gripper baxter.")
@click.option("--baxter-id", type=int, default=None,
              help="Baxter gripper hardware id (default: read from its properties topic).")
@click.option("--log", "log_path", type=click.Path(dir_okay=False), default=None,
              help="Write the run log (HDF5: windows, thresholds, episodes, commands, F/T...).")
@click.option("--approach", type=click.Choice(["baseline", "feature", "edge", "corner"]),
              default=None, help="Override the task's approach.")
@click.option("--detector", type=click.Choice(["harris", "fast", "arcstar"]), default=None,
              help="Override the task's feature detector.")
@click.option("--threads", type=click.IntRange(1, 2), default=1, show_default=True,
              help="Threads of the e-Harris detector: 2 shares each chunk with a worker on a "
                   "second core (same labels, ~1.5x less time per window; that core stays "
                   "busy while events flow).")
@click.option("--window-us", type=WINDOW_US, default=None, help="Override the task's window.")
@click.option("--sampling-s", type=Seconds(), default=None,
              help="Override the noise-sampling duration (seconds from the start).")
@click.option("--grasp-s", type=Seconds(), default=None, help="Override the grasp duration.")
@click.option("--min-force", type=float, default=None, help="Grasp force g_f^min in %.")
@click.option("--max-force", type=float, default=None, help="Force cap g_f^max in %.")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of sim:NAME.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.option("--quiet", is_flag=True, help="No live progress line.")
@click.option("--view", "view_native", is_flag=True,
              help="Stream the loop to the native Rerun viewer (needs a display; the [view] "
                   "extra). The view never delays a window: it drops frames (counted) instead.")
@click.option("--view-save", type=click.Path(dir_okay=False), default=None,
              help="Stream the view to an .rrd file (open it with 'rerun FILE').")
@click.option("--view-web", is_flag=True,
              help="Stream the view to the web viewer served on 127.0.0.1 (no display needed); "
                   "after the run it keeps serving until Ctrl-C.")
@click.option("--view-span-ms", type=click.FloatRange(min=0.5, max=10_000.0), default=20.0,
              show_default=True, help="Event time gathered into one event image of the view.")
@overwrite_option
def run(source, speed, task_path, gripper, gripper_topic, baxter_side, baxter_id, log_path,
        approach, detector, threads, window_us, sampling_s, grasp_s, min_force, max_force, seed,
        as_json, quiet, view_native, view_save, view_web, view_span_ms, overwrite):
    """Run the three-stage slip-control loop (sample noise, grasp, monitor) on SOURCE.

    SOURCE is a recording (any format `evslip info` reads), sim:SCENARIO (the simulator, closed
    loop), ros:TOPIC (a dvs_msgs/EventArray topic), dv:[CAMERA] (iniVation, dv-processing) or
    nd:[SERIAL] (neuromorphic-drivers). Ctrl-C stops cleanly; the log is flushed.
    """
    from evslip.runtime import runlog, sinks, sources, stages
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.runner import run as run_loop

    pace = _parse_speed(speed)
    check_outputs({"--log": log_path, "--view-save": view_save},
                  inputs={"SOURCE": source, "--task": task_path}, overwrite=overwrite)
    task = stages.load_task(task_path) if task_path else stages.TASK_PRESETS["paper"]
    is_sim = source.startswith("sim:")
    overrides = {}
    if is_sim and task_path is None:
        from evslip.sim.scenarios import make_scenario

        scenario = make_scenario(source[4:], seed=seed)
        # The simulated gripper starts closed at the scenario's grip: that is the grasp force.
        overrides.update(sampling_us=round(scenario.sampling_s * 1e6), grasp_us=0,
                         min_force_pct=float(scenario.grip_percent), name=scenario.name)
    for key, value in (("approach", approach), ("detector", detector), ("window_us", window_us),
                       ("min_force_pct", min_force), ("max_force_pct", max_force)):
        if value is not None:
            overrides[key] = value
    if sampling_s is not None:
        overrides["sampling_us"] = round(sampling_s * 1e6)
    if grasp_s is not None:
        overrides["grasp_us"] = round(grasp_s * 1e6)
    try:
        task = dataclasses.replace(task, **overrides)
    except TypeError as exc:
        raise ConfigError(str(exc)) from None

    src = sources.make_source(source, speed=pace, window_us=task.window_us, seed=seed)
    gripper = gripper or ("sim" if is_sim else "none")
    sink = sinks.make_sink(gripper, simulation=getattr(src, "simulation", None),
                           topic=gripper_topic, side=baxter_side, hardware_id=baxter_id)
    log = None
    if log_path:
        log = runlog.RunLogWriter(log_path, task=task.to_dict(), source=src.metadata,
                                  width=src.geometry.width, height=src.geometry.height,
                                  window_us=task.window_us)
    pipeline = Pipeline(task, geometry=src.geometry, sink=sink, log=log,
                        feature_threads=threads)
    viewer = None
    if view_native or view_save or view_web:
        from evslip.viz.rerun_view import start_view, web_viewer_message

        pipeline, viewer = start_view(pipeline, src, save=view_save, web=view_web, name=source,
                                      span_ms=view_span_ms)
        if viewer is not None:
            click.echo(web_viewer_message(viewer), err=True)
    pipeline.warmup()
    tty = sys.stderr.isatty()
    if not quiet:
        pace_text = "as fast as possible" if pace is None else f"at {pace:g} x real time"
        click.echo(f"evslip run: {source} {pace_text}, task {task.name!r} ({task.approach}, "
                   f"{task.window_us} us windows), gripper {gripper}; Ctrl-C stops", err=True)

    told = []  # sampling warnings already printed (they come when a sampling stage ends)

    def tell_sampling(p):
        for warning in p.sampling_warnings:
            if warning not in told:
                told.append(warning)
                click.echo(("\n" if tty and not quiet else "") + f"warning: {warning}", err=True)

    def progress(p, step):
        tell_sampling(p)
        if not quiet and tty:
            click.echo("\r" + _progress_line(p, step), nl=False, err=True)

    report = run_loop(src, pipeline, progress=progress)
    tell_sampling(pipeline)
    if not quiet and tty:
        click.echo("", err=True)
    s = report.summary
    if as_json:
        click.echo(json.dumps(json_safe({"status": report.status, "wall_s": report.wall_s, **s}),
                              allow_nan=False))
    else:
        final = "-" if s["force_pct"] is None else f"{s['force_pct']:.2f}"
        click.echo(f"{report.status}: {s['windows']} windows, {s['slip_windows']} slip windows, "
                   f"{s['episodes']} episodes, {s['commands']} commands "
                   f"(final force {final} %), {s['faults']} faults, "
                   f"{report.wall_s:.2f} s")
        click.echo(pipeline.latency.summary().describe())
        if log_path:
            click.echo(f"run log: {log_path}")
    if report.status == "complete" and not any(c.stage == stages.Stage.MONITORING
                                               for c in pipeline.machine.history):
        click.echo(f"note: the task never reached MONITORING (the source ended in "
                   f"{_last_stage_before_done(pipeline)}): nothing was monitored; shorten "
                   "--sampling-s / --grasp-s or give a longer recording", err=True)
    if viewer is not None or view_save or view_native:
        from evslip.viz.rerun_view import view_report_text

        click.echo(view_report_text(pipeline.view_report, view_save), err=True)
    if report.status == "interrupted":
        if viewer is not None:
            viewer.stop()
        raise SystemExit(130)
    if viewer is not None:
        from evslip.cli.cmd_view import serve_until_ctrl_c

        serve_until_ctrl_c(viewer)


def json_safe(value):
    """``value`` with every NaN or infinite float (Python or NumPy) made ``None`` (JSON null),
    NumPy scalars and arrays made Python numbers and lists, tuples lists, and anything else
    JSON cannot hold made its ``str``: ``json.dumps(..., allow_nan=False)`` then writes strict
    JSON (no bare ``NaN``, which ``json.loads`` of other languages refuse)."""
    import math

    import numpy as np

    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return str(value)


COMMANDS = [run]
