"""``evslip demo``: one complete closed-loop trial, or a user's recording, with a report.

:func:`demo_simulation` runs the ``manipulation`` task (or another scenario) closed loop on the
simulator with the feature-based detector and the fuzzy controller (the runtime pipeline, the
suppression experiment's trial), and :func:`demo_recording` runs the same pipeline on a
recording (no gripper attached: the forces are what the controller would have commanded).
Both write ``report.html`` with the task figure and return a JSON-able summary.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from evslip.errors import ConfigError
from evslip.experiments.environment import environment
from evslip.experiments.suppression import (
    drive_pipeline,
    phase_table,
    qsm_of_run,
    run_closed_loop,
    task_series,
)
from evslip.experiments.trials import _downsample, _ft_series
from evslip.viz.experiment_figures import task_figure
from evslip.viz.report import Section, Table, write_report

#: Default noise-sampling interval of a recording: its first 0.5 s (nothing may move then).
DEFAULT_SAMPLING_S = 0.5


def _meta() -> str:
    env = environment()
    return (f"evslip {env['evslip']}, numpy {env['numpy']}, numba {env['numba']}, mujoco "
            f"{env['mujoco']}, python {env['python']}; {env['cpu']} ({env['cpu_count']} CPUs).")


def demo_simulation(out: str | Path, *, seed: int = 0, scenario: str = "manipulation",
                    scenario_params: dict | None = None) -> dict[str, Any]:
    """Closed-loop trial of ``scenario`` -> ``out/report.html``, ``out/task.png``, summary."""
    from evslip.runtime.stages import TASK_PRESETS
    from evslip.sim.scenarios import make_scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    task = TASK_PRESETS["paper"]
    sc = make_scenario(scenario, seed=seed, **dict(scenario_params or {}))
    run = run_closed_loop(sc, seed=seed, edge_range=task.edge_range,
                          corner_range=task.corner_range)
    phases = phase_table(run)
    qsm = qsm_of_run(run)
    pipeline = run["pipeline"]
    commands = [c for c in pipeline.commands if c.sent]
    fig = task_figure(task_series(run), out / "task.png",
                      title=f"{scenario} closed loop, seed {seed}")
    summary = {
        "mode": "simulation", "scenario": scenario, "seed": seed,
        "n_events": int(run["events"].size), "phases": phases, "qsm": qsm,
        "n_control": sum(1 for c in commands if c.reason != "grasp"),
        "commands": [{"t_us": c.t_us, "force_pct": c.force_pct, "reason": c.reason}
                     for c in commands],
        "thresholds": None if pipeline.thresholds is None else pipeline.thresholds.to_json(),
        "figure": str(fig),
    }
    rows = [[p["phase"], p["start_s"], p["end_s"], p["slips_detected"], p["commands"],
             p["force_commanded_pct"], p["true_slips"], p["true_travel_mm"]] for p in phases]
    q = qsm
    qtext = ("Q_sm could not be computed: " + q.get("reason", "")) if q.get("qsm_mm") is None \
        else (f"Q_sm = {q['qsm_mm']:.2f} mm ({q['qsm_px']:.1f} px) from {len(q['corners_used'])}"
              f" of the marker's {q['n_corners']} corner points, seen in the frames "
              f"{q['start']['t_start_us'] / 1e6:.3f}-{q['start']['t_end_us'] / 1e6:.3f}"
              f" s and {q['end']['t_start_us'] / 1e6:.3f}-{q['end']['t_end_us'] / 1e6:.3f} s; "
              f"the simulator's true displacement between them: {q['true_mm']:.2f} mm "
              f"(|Q_sm - true| = {q['abs_error_mm']:.2f} mm).")
    sec = Section(f"{scenario}: closed loop on the simulator", paragraphs=[
        f"Scenario '{scenario}', seed {seed}: the runtime pipeline samples the noise for "
        f"{sc.sampling_s:g} s, grasps with {sc.grip_percent:g} %, monitors slip with the "
        "feature-based detector (e-Harris, 500 us windows, S_bias 10 %) and sends the fuzzy "
        "controller's grip force through the safety unit to the simulated gripper.",
        f"N_control = {summary['n_control']} force adjustments; {qtext}"],
        tables=[Table("Per task phase", ["phase", "start s", "end s", "slips detected",
                                         "commands", "force commanded %", "true slips",
                                         "true slip travel mm"], rows)],
        figures=[(Path(fig), "F/T, events, edge and corner counts, detected and true slip, "
                             "grip force commanded and actual, over the task phases.")])
    sec.notes.append("Paper (Fig. 11, under vibration): grip forces 43 %, 63 % and 72 %; "
                     "Table IV: N_control 2-3, Q_sm 1.4-3.6 mm.")
    write_report(out / "report.html", "evslip demo", "Event-based slip detection and "
                 "suppression, closed loop", [sec], _meta())
    (out / "summary.json").write_text(__import__("json").dumps(summary, indent=1, default=str))
    return summary


def demo_recording(path: str | Path, out: str | Path, *,
                   sampling_s: float = DEFAULT_SAMPLING_S) -> dict[str, Any]:
    """Detection and control on a recording: what the controller would have commanded."""
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.sources import ReplaySource
    from evslip.runtime.stages import TASK_PRESETS

    if not sampling_s > 0:
        raise ConfigError(f"--sampling-s must be > 0, got {sampling_s!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    task = TASK_PRESETS["paper"]
    from dataclasses import replace

    task = replace(task, name="demo-recording", sampling_us=round(sampling_s * 1e6), grasp_us=0)
    source = ReplaySource(str(path), window_us=task.window_us, wrench="auto")
    wrench = source.wrench
    pipeline = Pipeline(task, geometry=source.geometry)
    s = drive_pipeline(pipeline, source)
    commands = [c for c in pipeline.commands if c.sent]
    wins = _downsample(s["start_us"], {k: s[k] for k in ("raw", "edge", "corner", "slip")},
                       task.window_us)
    k = wins["merge"]
    m = s["start_us"].size // k * k
    force = np.asarray(s["force_pct"], dtype=float)[:m].reshape(-1, k)[:, -1]
    wins["force_pct"] = np.where(np.isnan(force), None, np.round(force, 3)).tolist()
    t0 = int(s["start_us"][0])
    series = {"windows": wins, "ft": _ft_series(wrench) if wrench is not None else
              {"t_s": [], "ft_n": [], "fn_n": []},
              "commands": [{"t_us": c.t_us, "force_pct": c.force_pct, "reason": c.reason}
                           for c in commands],
              "phases": [{"name": "sampling", "start_us": t0,
                          "end_us": t0 + task.sampling_us},
                         {"name": "monitoring", "start_us": t0 + task.sampling_us,
                          "end_us": int(s["start_us"][-1]) + task.window_us}]}
    fig = task_figure(series, out / "task.png", title=f"{Path(path).name}: detection and control")
    eps = list(pipeline.episodes)
    # Printed times are seconds from the first event (docs/detection.md, "Times"); the JSON
    # (episodes, commands) keeps absolute microseconds, and t0_us says where the zero is.
    origin = pipeline.counter.origin_us
    t0 = int(origin) if origin is not None else t0
    rows = [[i + 1, (e.start_us - t0) * 1e-6, (e.end_us - e.start_us) / 1000, e.incipient_edge,
             e.incipient_corner,
             next((c.force_pct for c in commands if c.reason != "grasp"
                   and e.start_us <= c.window_start_us < e.end_us), None)]
            for i, e in enumerate(eps)]
    summary = {"mode": "recording", "input": str(path), "sampling_s": sampling_s, "t0_us": t0,
               "n_events": pipeline.n_events, "n_windows": pipeline.n_windows,
               "episodes": [e.to_json() for e in eps],
               "n_control": sum(1 for c in commands if c.reason != "grasp"),
               "commands": series["commands"],
               "thresholds": None if pipeline.thresholds is None
               else pipeline.thresholds.to_json(), "figure": str(fig), "episode_rows": rows}
    sec = Section(f"{Path(path).name}: detection and control", paragraphs=[
        f"Noise sampled over the first {sampling_s:g} s (nothing may move then), then the "
        "feature-based detector (e-Harris, 500 us) and the paper's fuzzy controller; no gripper "
        "is attached, the forces are those the controller would have commanded.",
        f"{len(eps)} slip episodes, {summary['n_control']} force adjustments; times from the "
        f"first event at t0 = {t0} us."],
        tables=[Table("Slip episodes", ["#", "start s", "length ms", "incipient edges",
                                        "incipient corners", "force commanded %"], rows)],
        figures=[(Path(fig), "F/T (when the recording has it), events, edge and corner counts, "
                             "slip signal and the commanded grip force.")])
    write_report(out / "report.html", "evslip demo", "Slip detection and control on a recording",
                 [sec], _meta())
    return summary
