"""Trial functions of the experiments: one simulated trial in, a plain JSON-able dict out.

Every function here is a module-level callable ``f(*, seed, **params) -> dict`` so that a Dask
worker can import it by name (``"evslip.experiments.trials:detection_trial"``); it depends on
nothing but its arguments, so a trial gives the same result on any worker.

:func:`detection_trial` runs one open-loop scenario on the simulator and judges it with several
*variants* of the detector (approach, feature detector, window, threshold set point), labelling
the events once per feature detector. The closed-loop trial of the suppression experiment is in
:mod:`evslip.experiments.suppression`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from evslip.core import EventArray
from evslip.errors import ConfigError

#: Default preset of each feature detector inside the feature-based slip detector.
DETECTOR_PRESETS: dict[str, str | None] = {"harris": "paper", "fast": None, "arcstar": None}
#: Episode start times kept per variant in a trial's result (the counts are always complete).
MAX_STARTS = 200
#: Windows of the series kept for figures are merged to at most this many points.
SERIES_POINTS = 4000


def variant_key(v: Mapping[str, Any]) -> str:
    """A readable, unique name of a detector variant, e.g. ``feature-harris-500us-x3``, or
    ``feature-fast-edges_harris-500us`` (e-FAST's corners AND e-Harris's edges)."""
    approach = v["approach"]
    det = "" if approach == "baseline" else f"-{v.get('detector', 'harris')}"
    edge = v.get("edge_detector")
    det += "" if approach == "baseline" or not edge else f"-edges_{edge}"
    scale = float(v.get("threshold_scale", 1.0))
    sp = "" if scale == 1.0 else f"-x{scale:g}"
    return f"{approach}{det}-{int(v.get('window_us', 500))}us{sp}"


def combine_labels(corner_labels: np.ndarray, edge_labels: np.ndarray) -> np.ndarray:
    """Corners of one detector, edges of another: the like-for-like corner comparison.

    An event is a corner when the corner detector says so, else an edge when the edge detector
    says so, else flat. With the same detector on both sides this is its own labelling.
    """
    from evslip.features import CORNER, EDGE, FLAT

    out = np.full(corner_labels.shape, FLAT, dtype=np.int8)
    out[edge_labels == EDGE] = EDGE
    out[corner_labels == CORNER] = CORNER
    return out


def _check_variants(variants: Sequence[Mapping[str, Any]]) -> list[dict]:
    from evslip.detection import APPROACHES

    out = []
    for v in variants:
        v = dict(v)
        if v.get("approach") not in APPROACHES:
            raise ConfigError(f"variant {v!r}: approach must be one of {APPROACHES}")
        v.setdefault("detector", "harris")
        if v["detector"] not in DETECTOR_PRESETS:
            raise ConfigError(f"variant {v!r}: unknown detector {v['detector']!r}")
        v.setdefault("edge_detector", None)
        if v["edge_detector"] is not None and v["edge_detector"] not in DETECTOR_PRESETS:
            raise ConfigError(f"variant {v!r}: unknown edge detector {v['edge_detector']!r}")
        v.setdefault("window_us", 500)
        v.setdefault("threshold_scale", 1.0)
        if not float(v["threshold_scale"]) > 0:
            raise ConfigError(f"variant {v!r}: threshold_scale must be > 0")
        v["key"] = variant_key(v)
        out.append(v)
    if not out:
        raise ConfigError("a detection trial needs at least one variant")
    return out


def run_scenario(scenario: str, seed: int, scenario_params: Mapping[str, Any] | None = None,
                 noise: str = "davis240c"):
    """One open-loop run of ``scenario`` (the simulator's scripted protocol)."""
    from evslip.sim.scenarios import make_scenario
    from evslip.sim.simulation import Simulation

    sc = make_scenario(scenario, seed=seed, **dict(scenario_params or {}))
    return Simulation(sc, seed=seed, noise=noise).run_open_loop()


def _downsample(start_us: np.ndarray, series: dict[str, np.ndarray], window_us: int, *,
                step_us: int | None = None, first_us: int | None = None,
                n_windows: int | None = None) -> dict:
    """Merge consecutive windows (sum of counts, any of flags) down to ``SERIES_POINTS``.

    Windows are grouped by their index in time (``(start - first_us) // step_us``), so a sparse
    listing (``evslip detect`` lists no empty window) merges the same spans of time as a dense
    one; ``n_windows`` is the number of windows stood for (default: up to the last listed one).
    A last group cut short is left out, as before.
    """
    start_us = np.asarray(start_us, dtype=np.int64)
    step = int(window_us if step_us is None else step_us)
    if start_us.size == 0:
        return {"t_s": [], "merge": 1, "window_us": window_us,
                **{name: [] for name in series}}
    first = int(start_us[0]) if first_us is None else int(first_us)
    index = (start_us - first) // step
    n = int(index[-1]) + 1 if n_windows is None else int(n_windows)
    k = max(1, -(-n // SERIES_POINTS))
    groups = n // k
    group = index // k
    keep = group < groups
    group = group[keep]
    out = {"t_s": ((first + np.arange(groups, dtype=np.int64) * k * step) * 1e-6)
           .round(6).tolist(), "merge": k, "window_us": window_us}
    for name, arr in series.items():
        a = np.asarray(arr)[keep]
        if a.dtype == bool:
            merged = np.zeros(groups, dtype=bool)
            merged[group[a]] = True
            out[name] = merged.astype(int).tolist()
        else:
            out[name] = np.bincount(group, weights=a, minlength=groups).astype(a.dtype).tolist()
    return out


def _ft_series(wrench: np.ndarray) -> dict:
    if wrench.size == 0:
        return {"t_s": [], "ft_n": [], "fn_n": []}
    k = max(1, -(-wrench.size // SERIES_POINTS))
    w = wrench[::k]
    return {"t_s": (w["t"] * 1e-6).round(6).tolist(),
            "ft_n": np.hypot(w["fx"], w["fy"]).round(5).tolist(),
            "fn_n": w["fz"].round(5).tolist()}


def detection_trial(*, seed: int, scenario: str, variants: Sequence[Mapping[str, Any]],
                    scenario_params: Mapping[str, Any] | None = None, noise: str = "davis240c",
                    sbias: float = 0.1, tolerance_us: tuple[int, int] = (10_000, 50_000),
                    keep_series: bool = False, judge_from_phase: str | None = None) -> dict:
    """Simulate one trial of ``scenario`` and judge it with every detector variant.

    Parameters
    ----------
    seed:
        Seeds the scenario (drop height and time, grasp offset, LED path, vibration) and the
        simulator's noise.
    scenario, scenario_params, noise:
        ``evslip.sim.scenarios.make_scenario(scenario, seed, **scenario_params)``, DVS preset.
    variants:
        Dicts with ``approach`` (baseline, feature, edge, corner), ``detector`` (harris, fast,
        arcstar), ``window_us`` and ``threshold_scale`` (the noise set point: thresholds are
        ``scale x`` the sampled ones, the floor applied first; 1 = the paper's detector), and
        optionally ``edge_detector``: edges from that detector, corners from ``detector``
        (:func:`combine_labels`). An approach that counts edges with a detector that labels
        none is refused (:func:`evslip.detection.detectors.check_labels_fit`).
    sbias, tolerance_us:
        Sampling bias; ``(before, after)`` tolerance of a timely detection
        (:class:`evslip.detection.Tolerance`).
    keep_series:
        Also return the per-window counts and decisions and the F/T series (for figures).
    judge_from_phase:
        Judge the detections from the start of this scenario phase on (the load test's
        ``"stationed"``: the paper judges once the arm is stationed after the lift), with the
        detector's state fresh there; the judgement from the end of sampling is returned too,
        as ``whole_task``. ``None``: judge from the end of sampling only.

    Returns
    -------
    dict
        ``truth`` (onsets, sampling, duration), ``n_events``, and per variant key the
        thresholds, episode starts, the trial's label (TP/FP/FN/TN), latency, false slips in
        the slip-free monitored time and per second of it.
    """
    from evslip.detection import (
        Thresholds,
        Tolerance,
        classify_trial,
        detect,
        false_slips_per_second,
        find_episodes,
        make_slip_detector,
        slip_free_intervals,
    )
    from evslip.detection.detectors import SlipDecisions, check_labels_fit
    from evslip.features import make_detector

    variants = _check_variants(variants)
    tol = Tolerance(int(tolerance_us[0]), int(tolerance_us[1]))
    result = run_scenario(scenario, seed, scenario_params, noise)
    ev = result.events
    if ev.size == 0:
        raise ConfigError(f"scenario {scenario!r} produced no event")
    events = EventArray(ev, result.geometry)
    truth = result.truth
    t_first, t_last = int(ev["t"][0]), int(ev["t"][-1])
    sampling_end_us = int(truth["sampling_us"][1])
    # Sampling in seconds from the first event: exactly the scenario's quiet stage.
    sampling = (0.0, (sampling_end_us - t_first) * 1e-6)
    judge_us = sampling_end_us
    if judge_from_phase is not None:
        starts = {ph["name"]: int(ph["start_us"]) for ph in truth["phases"]}
        if judge_from_phase not in starts:
            raise ConfigError(f"scenario {scenario!r} has no phase {judge_from_phase!r}; it has "
                              f"{', '.join(starts)}")
        judge_us = max(sampling_end_us, starts[judge_from_phase])
    # (label, from): the protocol's judgement, and the whole task's when they differ
    intervals = [("protocol", judge_us)] + ([("whole_task", sampling_end_us)]
                                            if judge_us != sampling_end_us else [])

    detectors: dict[str, Any] = {}
    labels: dict[str, np.ndarray] = {}

    def labels_of(name: str) -> np.ndarray:
        if name not in labels:
            det = make_detector(name, preset=DETECTOR_PRESETS[name], geometry=events.geometry)
            detectors[name] = det
            labels[name] = det.process(events)[0]
        return labels[name]

    variant_labels: dict[str, np.ndarray | None] = {}
    for v in variants:
        if v["approach"] == "baseline":
            variant_labels[v["key"]] = None
            continue
        corners = labels_of(v["detector"])
        edge_src = v["edge_detector"] or v["detector"]
        edges = labels_of(edge_src)
        check_labels_fit(v["approach"], detectors[edge_src])
        variant_labels[v["key"]] = (corners if edge_src == v["detector"]
                                    else combine_labels(corners, edges))

    out_variants: dict[str, dict] = {}
    series: dict[str, Any] = {}
    judged: dict[str, dict] = {}
    for name, t_from in intervals:
        onsets = [int(o) for o in truth["slip_onsets_us"] if o >= t_from]
        judged[name] = {"from_us": t_from, "onsets": onsets,
                        "free": slip_free_intervals(t_from, t_last + 1, onsets, tolerance=tol)}

    def judge(res, th, approach: str, t_from: int):
        """Decisions of a detector whose monitoring starts at ``t_from`` (state fresh there)."""
        first = int(np.searchsorted(res.windows.start_us, t_from, side="left"))
        dec = SlipDecisions.concatenate([
            SlipDecisions.off(res.windows.select(slice(0, first))),
            make_slip_detector(approach, th).update(res.windows.select(slice(first, None)))])
        return dec, find_episodes(dec)

    for v in variants:
        lab = variant_labels[v["key"]]
        res = detect(events, approach=v["approach"], window_us=int(v["window_us"]),
                     sampling=sampling, sbias=sbias, labels=lab)
        th = res.thresholds
        scale = float(v["threshold_scale"])
        if scale != 1.0:
            # Noise set point: the sampled thresholds (after the floor) times ``scale``.
            th = Thresholds(th.off("raw") * scale, th.off("edge") * scale,
                            th.off("corner") * scale, th.sbias, th.floor)
        entry: dict[str, Any] = {
            "approach": v["approach"], "detector": None if v["approach"] == "baseline"
            else v["detector"], "edge_detector": None if v["approach"] == "baseline"
            else (v["edge_detector"] or v["detector"]), "window_us": int(v["window_us"]),
            "threshold_scale": scale, "thresholds": th.to_json()}
        for name, t_from in intervals:
            if scale == 1.0 and t_from == res.sampling_us[1]:
                dec, episodes = res.decisions, res.episodes
            else:
                dec, episodes = judge(res, th, v["approach"], t_from)
            j = judged[name]
            starts = [int(e.start_us) for e in episodes]
            onset = j["onsets"][0] if j["onsets"] else None
            outcome = classify_trial(episodes, onset, tolerance=tol)
            n_false = sum(1 for s in starts for a, b in j["free"] if a <= s < b)
            verdict = {
                "judged_from_us": t_from, "n_episodes": len(starts),
                "episode_starts_us": starts[:MAX_STARTS], "label": outcome.label,
                "latency_us": outcome.latency_us,
                "first_detection_us": outcome.first_detection_us, "n_false": int(n_false),
                "false_per_s": false_slips_per_second(episodes, j["free"]),
                "incipient": None if not episodes else episodes[0].to_json()["incipient"]}
            if name == "protocol":
                entry.update(verdict)
                protocol_dec = dec
            else:
                entry[name] = verdict
        out_variants[v["key"]] = entry
        if keep_series:
            w = res.windows
            series[v["key"]] = _downsample(w.start_us, {"raw": w.raw, "edge": w.edge,
                                                        "corner": w.corner,
                                                        "slip": protocol_dec.slip},
                                           int(v["window_us"]), step_us=w.step_us,
                                           first_us=w.first_start_us, n_windows=w.n_windows)
    out = {
        "scenario": scenario, "scenario_params": dict(scenario_params or {}), "noise": noise,
        "n_events": int(ev.size), "t_first_us": t_first, "t_last_us": t_last,
        "truth": {"onsets_us": judged["protocol"]["onsets"], "sampling_us": [0, sampling_end_us],
                  "judged_from_us": judge_us, "judge_from_phase": judge_from_phase,
                  "whole_task_onsets_us": judged.get("whole_task", judged["protocol"])["onsets"],
                  "slip_free_s": sum(b - a for a, b in judged["protocol"]["free"]) * 1e-6,
                  "episodes": truth["slip_episodes"], "phases": truth["phases"],
                  "drop_us": truth.get("drop_us")},
        "variants": out_variants,
    }
    if keep_series:
        out["series"] = {"windows": series, "ft": _ft_series(result.wrench)}
    return out


__all__ = ["DETECTOR_PRESETS", "combine_labels", "detection_trial", "run_scenario", "variant_key"]
