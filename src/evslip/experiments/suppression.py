"""The closed-loop manipulation trial of the suppression experiment (paper Section VI-B).

One trial is the complete task of the ``manipulation`` scenario (caging, a lift that slips under
caging, lift, fast move, loading, lowering with surface contact) with the scenario's scripted
grip commands switched off: the online pipeline of :mod:`evslip.runtime.pipeline` samples the
noise during the quiet stage, grasps with the caging force, then monitors slip with the
feature-based detector (e-Harris, 500 us) and sends the fuzzy controller's force, through the
safety unit, to the simulated gripper (:class:`evslip.runtime.sinks.SimulatedGripperSink`).
Monitoring ends at the release (a grip command after it would close the gripper again).

Reported per trial: N_control (the slip-driven force adjustments), the force commanded per task
phase, slips detected and true slips per phase, and the slip metric Q_sm from the marker's
corner points (:mod:`evslip.experiments.slip_metric`), beside the simulator's true displacement
of the marker between the same two event frames.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from evslip.errors import ConfigError
from evslip.experiments.slip_metric import (
    DEFAULT_PARAMS,
    end_frame,
    slip_metric,
    start_frame,
    true_displacement,
)
from evslip.experiments.trials import SERIES_POINTS, _downsample, _ft_series

#: Phase after which the grasp counts as established (the caging slip has been handled).
GRASPED_PHASE = "lift"


class _Recorder:
    """The simulation as seen by :class:`~evslip.runtime.sources.SimulationSource`, keeping the
    events and truth rows it hands out (the source passes on events and F/T only)."""

    def __init__(self, simulation: Any) -> None:
        self._sim = simulation
        self.events: list[np.ndarray] = []
        self.wrench: list[np.ndarray] = []
        self.truth: list[np.ndarray] = []

    def advance_to(self, t_us: int):
        step = self._sim.advance_to(t_us)
        self.events.append(step.events)
        self.wrench.append(step.wrench)
        self.truth.append(step.truth_rows)
        return step

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sim, name)


def run_closed_loop(scenario, *, seed: int, noise: str = "davis240c",
                    edge_range: tuple[float, float] | None = None,
                    corner_range: tuple[float, float] | None = None,
                    approach: str = "feature", detector: str = "harris",
                    window_us: int = 500, end_us: int | None = None) -> dict[str, Any]:
    """Run ``scenario`` closed loop through the runtime pipeline; returns the raw material.

    ``end_us``: stop there (default: the release, or the scenario's end without one).
    Returns a dict with the pipeline, the simulation, the events / truth rows / wrench handed
    out and the per-window series (``start_us``, ``raw``, ``edge``, ``corner``, ``slip``,
    ``force_pct``, ``stage``).
    """
    from evslip.runtime.pipeline import Pipeline
    from evslip.runtime.sinks import SimulatedGripperSink
    from evslip.runtime.sources import SimulationSource
    from evslip.runtime.stages import TaskScript
    from evslip.sim.simulation import Simulation

    sim = Simulation(scenario, seed=seed, noise=noise, scripted_grip=False)
    sc = sim.scenario
    sampling_us = round(sc.sampling_s * 1e6)
    release_us = None if sc.release_s is None else round(sc.release_s * 1e6)
    if end_us is None:
        end_us = release_us if release_us is not None else round(sc.duration_s * 1e6)
    end_us = int(end_us)
    if end_us <= sampling_us:
        raise ConfigError(f"the closed-loop run must end after the sampling stage "
                          f"({sampling_us} us), not at {end_us} us")
    monitor_until = end_us if release_us is None else min(end_us, release_us)
    task = TaskScript(name=f"closed-loop {sc.name}", approach=approach, detector=detector,
                      window_us=int(window_us), sampling_us=sampling_us, grasp_us=0,
                      monitoring_us=monitor_until - sampling_us,
                      min_force_pct=float(sc.grip_percent),
                      edge_range=None if edge_range is None else tuple(map(float, edge_range)),
                      corner_range=None if corner_range is None
                      else tuple(map(float, corner_range)))
    recorder = _Recorder(sim)
    source = SimulationSource(recorder, duration_us=end_us, window_us=int(window_us))
    pipeline = Pipeline(task, geometry=source.geometry, sink=SimulatedGripperSink(sim))
    series = drive_pipeline(pipeline, source)
    from evslip.core import EVENT_DTYPE
    from evslip.sim.ft import WRENCH_DTYPE
    from evslip.sim.truth import TRUTH_DTYPE

    def join(parts, dtype):
        parts = [p for p in parts if len(p)]
        return np.concatenate(parts) if parts else np.zeros(0, dtype)

    return {"pipeline": pipeline, "simulation": sim, "task": task, "series": series,
            "events": join(recorder.events, EVENT_DTYPE),
            "truth_rows": join(recorder.truth, TRUTH_DTYPE),
            "wrench": join(recorder.wrench, WRENCH_DTYPE),
            "end_us": end_us, "release_us": release_us}


def drive_pipeline(pipeline, source) -> dict[str, np.ndarray]:
    """Feed every packet of ``source`` to ``pipeline`` (as :func:`evslip.runtime.runner.run`
    does), finish and close it; returns the per-window series the pipeline decided."""
    pipeline.warmup()
    steps = []
    status = "failed"
    try:
        for packet in source:
            steps.append(pipeline.feed(packet.events, until_us=packet.until_us,
                                       wrench=packet.wrench))
        steps.append(pipeline.finish())
        status = "complete"
    finally:
        pipeline.close(status)
        source.close()
    steps = [s for s in steps if len(s)]
    if not steps:
        raise ConfigError("the pipeline completed no window")
    cat = np.concatenate
    return {
        "start_us": cat([s.counts.start_us for s in steps]),
        "raw": cat([s.counts.raw for s in steps]), "edge": cat([s.counts.edge for s in steps]),
        "corner": cat([s.counts.corner for s in steps]), "slip": cat([s.slip for s in steps]),
        "force_pct": cat([s.force_pct for s in steps]), "stage": cat([s.stage for s in steps]),
    }


def phase_table(run: Mapping[str, Any]) -> list[dict]:
    """Per task phase: slips detected, commands and the force in force, true slips."""
    pipeline, sim = run["pipeline"], run["simulation"]
    truth = sim.truth_dict()
    rows = []
    episodes = list(pipeline.episodes)
    commands = [c for c in pipeline.commands if c.sent]
    true_eps = truth["slip_episodes"]
    end_us = run["end_us"]
    force = None
    for ph in truth["phases"]:
        a, b = int(ph["start_us"]), min(int(ph["end_us"]), end_us)
        if a >= end_us:
            break
        in_ph = [c for c in commands if a <= c.t_us < b]
        slip_cmds = [c for c in in_ph if c.reason != "grasp"]
        if in_ph:
            force = in_ph[-1].force_pct
        rows.append({
            "phase": ph["name"], "start_s": a * 1e-6, "end_s": b * 1e-6,
            "slips_detected": sum(1 for e in episodes if a <= e.start_us < b),
            "commands": len(slip_cmds),
            "force_commanded_pct": None if force is None else float(force),
            "max_force_in_phase_pct": max((c.force_pct for c in in_ph), default=None),
            "true_slips": sum(1 for e in true_eps if a <= e["onset_us"] < b),
            "true_travel_mm": round(sum(e["travel_mm"] for e in true_eps
                                        if a <= e["onset_us"] < b), 4),
        })
    return rows


def marker_corner_count(scenario) -> int | None:
    """Corner points of the scenario's marker (its polygon's vertices); ``None`` for a circle
    (a 256-gon: no corner to detect) or a texture."""
    from evslip.sim.marker import shape_vertices_mm

    if scenario.marker_shape in ("circle", "texture"):
        return None
    return int(len(shape_vertices_mm(scenario.marker_shape, scenario.marker_size_mm)))


def qsm_of_run(run: Mapping[str, Any], *, frame_us: int = 20_000, min_corner_events: int = 3,
               detector: str = "harris") -> dict[str, Any]:
    """Q_sm of a closed-loop run from its corner points, and the true displacement.

    Corner labels come from a fresh e-Harris over the whole recording (the pipeline labelled the
    same events the same way: labels do not depend on chunking). A corner point is a cluster of
    at least ``min_corner_events`` corner events of a ``frame_us`` frame
    (:mod:`evslip.experiments.slip_metric`). Start frame (the marker "after the initial
    grasp"): the last frame showing all the marker's corners between the end of sampling and the
    start of the ``lift`` phase, i.e. where the marker came to rest after the grasp adjustments
    (if there is none, the first such frame after the lift starts). End frame ("before the
    release"): the last frame ending at or before the release that shows every corner expected
    inside the sensor. Q_sm: the distance between the centroids of the same corner points in the
    two frames. ``true_mm``: the distance between the simulator's marker positions at the ends
    of the same two frames (where the corner points place the corners); ``error_mm = qsm_mm -
    true_mm``, ``abs_error_mm`` its size; ``true_to_release_mm``: the true displacement from the
    end of the start frame to the release, for the motion no frame after the end frame shows;
    ``centroid_vs_true_px``: how far the marker centre estimated in each frame (start: centroid
    of all its corner points; end: that plus the measured displacement) lies from the projected
    true centre (e-Harris fires about 1 px inside the corners: a constant offset).
    """
    from dataclasses import replace

    from evslip.core import EventArray
    from evslip.experiments.trials import DETECTOR_PRESETS
    from evslip.features import make_detector

    sim = run["simulation"]
    ev = run["events"]
    truth = sim.truth_dict()
    phases = {p["name"]: p for p in truth["phases"]}
    t_sampled = int(truth["sampling_us"][1])
    t_grasped = int(phases[GRASPED_PHASE]["start_us"]) if GRASPED_PHASE in phases else t_sampled
    t_to = int(run["release_us"] if run["release_us"] is not None else run["end_us"])
    t_to = min(t_to, int(run["end_us"]))
    params = replace(DEFAULT_PARAMS, frame_us=int(frame_us), min_events=int(min_corner_events))
    n_corners = marker_corner_count(sim.scenario)
    mm_px = sim.camera.mm_per_pixel
    out: dict[str, Any] = {"method": "corner points", "params": dict(params.__dict__),
                           "frame_us": int(frame_us), "grasped_us": t_grasped,
                           "release_us": t_to, "n_corners": n_corners, "mm_per_pixel": mm_px}
    none = {"qsm_px": None, "qsm_mm": None, "true_mm": None, "error_mm": None,
            "abs_error_mm": None}
    if n_corners is None:
        return {**out, **none, "reason": f"the {sim.scenario.marker_shape} marker has no corner "
                                          "points"}
    if ev.size == 0:
        return {**out, **none, "reason": "no events"}
    labels = make_detector(detector, preset=DETECTOR_PRESETS[detector],
                           geometry=sim.geometry).process(EventArray(ev, sim.geometry))[0]
    size = (int(sim.geometry.width), int(sim.geometry.height))
    kw = {"n_corners": n_corners, "sensor_size": size, "params": params}
    start = start_frame(ev, labels, t_sampled, t_grasped, **kw)
    if start is None:
        start = start_frame(ev, labels, t_grasped, t_to, last=False, **kw)
    if start is None:
        return {**out, **none, "reason": f"no {frame_us} us frame shows all {n_corners} "
                                          "corners of the marker after the grasp"}
    end = end_frame(ev, labels, start, t_to, sensor_size=size, params=params)
    if end is None:
        return {**out, **none, "start_frame_us": list(start),
                "reason": f"no {frame_us} us frame after the start frame shows every corner "
                          "expected inside the sensor"}
    m = slip_metric(ev, labels, start, end, mm_per_pixel=mm_px, **kw)
    if m.qsm_mm is None:
        return {**out, **none, **m.to_json()}
    true = true_displacement(run["truth_rows"], start, end)
    to_release = true_displacement(run["truth_rows"], start, (t_to - int(frame_us), t_to))
    cam = sim.camera
    projected = [cam.project(*true["start_mm"]), cam.project(*true["end_mm"])]
    err = m.qsm_mm - true["distance_mm"]
    return {**out, **m.to_json(), "true_mm": true["distance_mm"],
            "true_px": true["distance_mm"] / mm_px, "true": true,
            "error_mm": err, "abs_error_mm": abs(err),
            "true_to_release_mm": to_release["distance_mm"],
            "centroid_vs_true_px": [float(np.hypot(a[0] - float(b[0]), a[1] - float(b[1])))
                                    for a, b in zip(m.centre_px, projected, strict=True)]}


def suppression_trial(*, seed: int, scenario_params: Mapping[str, Any] | None = None,
                      noise: str = "davis240c", edge_range: tuple[float, float] | None = None,
                      corner_range: tuple[float, float] | None = None,
                      frame_us: int = 20_000, min_corner_events: int = 3,
                      keep_series: bool = False, condition: str = "") -> dict:
    """One closed-loop manipulation trial (see the module docstring); JSON-able result.

    ``condition`` is a free label echoed back. ``held``: at the end of monitoring the box is
    still between the fingers (marker centre within half the box edge of the camera axis) and
    pressed by the camera finger (a grasp failure drops it out of both).
    """
    from evslip.sim.scenarios import make_scenario

    sc = make_scenario("manipulation", seed=seed, **dict(scenario_params or {}))
    run = run_closed_loop(sc, seed=seed, noise=noise, edge_range=edge_range,
                          corner_range=corner_range)
    pipeline = run["pipeline"]
    commands = [c for c in pipeline.commands if c.sent]
    slip_commands = [c for c in commands if c.reason != "grasp"]
    truth = run["simulation"].truth_dict()
    out = {
        "scenario": "manipulation", "scenario_params": dict(scenario_params or {}),
        "noise": noise, "edge_range": None if edge_range is None else list(edge_range),
        "corner_range": None if corner_range is None else list(corner_range),
        "n_events": int(run["events"].size), "end_us": run["end_us"],
        "thresholds": None if pipeline.thresholds is None else pipeline.thresholds.to_json(),
        "n_control": len(slip_commands),
        "commands": [{"t_us": c.t_us, "force_pct": c.force_pct, "proposed_pct": c.proposed_pct,
                      "reason": c.reason} for c in commands],
        "episodes": [e.to_json() for e in pipeline.episodes],
        "phases": phase_table(run),
        "final_force_pct": pipeline.force_pct,
        "true_slips": truth["slip_episodes"],
        "faults": [{"t_us": f.t_us, "kind": f.kind, "message": f.message}
                   for f in pipeline.faults],
        "condition": condition, "held": _held(run),
        "qsm": qsm_of_run(run, frame_us=frame_us, min_corner_events=min_corner_events),
    }
    if keep_series:
        out["series"] = task_series(run)
    return out


def _held(run: Mapping[str, Any]) -> bool:
    rows = run["truth_rows"]
    if rows.size == 0:
        return False
    last = rows[-1]
    half_mm = run["simulation"].scenario.scene.box_size_m / 2 * 1e3
    # "grasped" (fingers driven closed, marker face at the camera plate) rather than the
    # momentary normal force, which MuJoCo's plate chatter can zero in a step (docs/sim.md)
    return bool(abs(float(last["x_mm"])) < half_mm and abs(float(last["y_mm"])) < half_mm
                and bool(last["grasped"]))


def task_series(run: Mapping[str, Any]) -> dict:
    """Down-sampled per-window series, F/T and grip forces of a run (for the task figure)."""
    s = run["series"]
    wins = _downsample(s["start_us"], {k: s[k] for k in ("raw", "edge", "corner", "slip")},
                       run["task"].window_us)
    k = wins["merge"]
    m = s["start_us"].size // k * k
    force = np.asarray(s["force_pct"], dtype=float)[:m].reshape(-1, k)[:, -1]
    wins["force_pct"] = np.where(np.isnan(force), None, np.round(force, 3)).tolist()
    rows = run["truth_rows"]
    j = max(1, -(-rows.size // SERIES_POINTS))
    r = rows[::j]
    truth = {"t_s": (r["t"] * 1e-6).round(6).tolist(),
             "grip_actual_n": r["grip_actual_n"].round(4).tolist(),
             "grip_cmd_pct": r["grip_cmd_pct"].round(3).tolist(),
             "slipping": r["slipping"].astype(int).tolist(),
             "x_mm": r["x_mm"].round(4).tolist(), "y_mm": r["y_mm"].round(4).tolist()}
    return {"windows": wins, "ft": _ft_series(run["wrench"]), "truth": truth,
            "phases": run["simulation"].truth_dict()["phases"],
            "commands": [{"t_us": c.t_us, "force_pct": c.force_pct, "reason": c.reason}
                         for c in run["pipeline"].commands if c.sent]}
