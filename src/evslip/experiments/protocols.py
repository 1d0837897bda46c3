"""The paper's experiments (Sections V and VI) as protocols over the simulator.

Each :class:`Experiment` names a scenario, a number of trials (the paper's by default), the
detector *variants* every trial is judged with, and an aggregation that turns the trials into
tables beside the paper's published values, with a plain verdict. Trials are independent
:class:`~evslip.experiments.runner.TrialSpec` tasks (Dask); their seeds depend on the base seed
and the trial index only, so the open-loop ``noise`` experiments see the same simulated trials,
and ``all`` simulates them once for the four of them.

========================  ================================================================
``accuracy``              load test (Sec. V-A), 50 trials: baseline vs feature-based confusion
                          matrices (Table I).
``accuracy-noise``        load test under the moving LED and vibration (Sec. V-B), 25 trials
                          (Table II).
``sampling-rate``         illumination test, 16 trials: false slips of both approaches at
                          0.5 ms and 10 ms windows (Fig. "Approaches performance").
``noise-levels``          illumination test, 16 trials: each feature's chance of a false slip
                          with its threshold at the sampled noise (base), 3x and 6x.
``features``              illumination test, 16 trials: edge-only, corner-only, edge AND corner.
``detectors``             illumination test, 3 trials: e-Harris, e-FAST, ARC* inside the
                          feature-based detector at 0.5 ms and 10 ms.
``suppression``           the complete manipulation task closed loop, 5 trials under vibration
                          and 5 under vibration + illumination: N_control, forces per phase,
                          Q_sm (Table IV, Figs. 11-12).
========================  ================================================================

Nothing is tuned to match the paper: the detector, controller and simulator run with their
documented defaults, and the verdict only compares.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evslip.errors import ConfigError
from evslip.experiments.runner import TrialOutcome, TrialSpec, run_trials

DETECTION_FUNC = "evslip.experiments.trials:detection_trial"
SUPPRESSION_FUNC = "evslip.experiments.suppression:suppression_trial"

#: Shortened scenarios of ``--quick`` (smoke runs, CI): shorter stages, and no moving LED,
#: whose full-frame DVS update costs 10-20 s of CPU per simulated second on a 2-core box.
QUICK_PARAMS: dict[str, dict[str, Any]] = {
    "noise": {"duration_s": 1.0, "sampling_s": 0.3, "led": False},
    "load": {"duration_s": 3.2, "sampling_s": 0.3, "lift_m": 0.1},
    "load-noise": {"duration_s": 3.2, "sampling_s": 0.3, "lift_m": 0.1, "led": False},
    "manipulation": {"sampling_s": 0.3, "led": False},
}

# -- the paper's published values ------------------------------------------------------------
PAPER_TABLE_I = {"baseline": [[80.0, 20.0], [20.0, 80.0]],
                 "feature": [[98.0, 2.0], [2.0, 98.0]]}
PAPER_TABLE_II = {"baseline": [[16.0, 84.0], [84.0, 16.0]],
                  "feature": [[92.0, 8.0], [8.0, 92.0]]}
PAPER_TABLE_IV = {
    "vibration": {"n_control": [2, 3, 3, 3, 3], "qsm_mm": [3.6, 1.4, 1.8, 2.1, 1.7],
                  "forces_pct": [43, 63, 72]},
    "vibration+illumination": {"n_control": [3, 3, 4, 4, 4], "qsm_mm": [3.4, 1.2, 3.7, 1.4, 2.7],
                               "forces_pct": [17, 33, 37, 62]},
}
PAPER_QUOTES = {
    "accuracy": "Only one repetition for feature based approach detected false slip whereas "
                "baseline approach detected false slips, ten out of fifty experiments.",
    "accuracy-noise": "the baseline approach fails to be robust against noises and unable to "
                      "distinguish false and actual slips, succeeds only four out of twenty five "
                      "experiments. Only two repetition detected false slips for the feature "
                      "based approach.",
    "sampling-rate": "The baseline approach detected a huge number of false slips caused by the "
                     "lighting noise and small vibrations whereas the feature based approach "
                     "demonstrated its robustness by detecting only few false slips. [...] The "
                     "robust ability of the baseline and feature-based slip detector improved by "
                     "50 % and 20 % with smaller (0.5 ms) sampling rate.",
    "noise-levels": "The noise measured from the sampling stage under controlled lighting "
                    "conditions is taken as the base threshold. The further two set points are "
                    "three times and six times of the base threshold. [...] Experimental results "
                    "from sixteen experiments [...] indicates the corner feature has 10 % and "
                    "50 % chance of detecting false slip for set point 1, whereas the for "
                    "increased noise (set point 2) there is 50 % and 100 % chance for false slip "
                    "detection.",
    "features": "The multiple-feature combination detected less false slips compared to single "
                "feature based slip detection",
    "detectors": "the e-Harris detected few false slips and showed robust performance in both "
                 "sampling rates. [...] ARC* performed worse than the efficient e-fast "
                 "consistently. The e-Harris shows superior accuracy performance over the other "
                 "two corner detectors.",
    "suppression": "The average of slip measures from three trials in (a) and (b) is 2.12 mm and "
                   "2.5 mm. [...] the feature based slip detection and fuzzy logic based "
                   "suppression stratergy achieved a 100 % success rate by avoiding grasp "
                   "failures",
}

#: Percentage points within which a measured confusion-matrix cell "agrees" with the paper.
AGREE_PP = 10.0
#: Millimetres within which a mean Q_sm "agrees" with the paper's mean.
AGREE_QSM_MM = 1.0


def trial_seed(base_seed: int, index: int) -> int:
    """Seed of trial ``index`` (independent of the experiment: the noise experiments share)."""
    return int(np.random.SeedSequence([int(base_seed), int(index)]).generate_state(1)[0]
               & 0x7FFFFFFF)


def _v(approach: str, detector: str = "harris", window_us: int = 500,
       scale: float = 1.0, edge_detector: str | None = None) -> dict:
    v = {"approach": approach, "detector": detector, "window_us": window_us,
         "threshold_scale": scale}
    if edge_detector is not None:
        v["edge_detector"] = edge_detector
    return v


@dataclass(frozen=True)
class Experiment:
    """One experiment: its protocol, trials and aggregation (see the module docstring)."""

    name: str
    title: str
    protocol: str
    scenario: str
    trials: int
    variants: tuple[dict, ...] = ()
    aggregate: Callable[[Experiment, list[dict], list[dict]], dict] | None = None
    conditions: tuple[tuple[str, dict], ...] = ()  # suppression: (name, scenario params)
    params: Mapping[str, Any] = field(default_factory=dict)


# -- aggregations -----------------------------------------------------------------------------
def _verdict(ok: bool, agree: str, differ: str) -> str:
    return f"agree: {agree}" if ok else f"differ: {differ}"


_NOTHING = "differ: no false slip in any variant, nothing to compare"


def _compare(values, ok: bool, agree: str, differ: str) -> str:
    """A verdict that refuses to call a tie of zeros an agreement."""
    vals = [v for v in values if v is not None and not math.isnan(v)]
    if not vals or all(v == 0 for v in vals):
        return _NOTHING
    return _verdict(ok, agree, differ)


def _mean(values) -> float:
    vals = [float(v) for v in values if v is not None and not (isinstance(v, float)
                                                               and math.isnan(v))]
    return float(np.mean(vals)) if vals else math.nan


def _variant_stats(results: list[dict], key: str) -> dict:
    vs = [r["variants"][key] for r in results]
    fps = [v["false_per_s"] for v in vs]
    return {"trials": len(vs), "false_per_trial": _mean([v["n_false"] for v in vs]),
            "false_per_s": _mean(fps), "false_per_s_std": float(np.nanstd(fps)) if vs else math.nan,
            "chance_pct": 100.0 * _mean([v["n_false"] > 0 for v in vs]) if vs else math.nan}


def _judged(r: dict, key: str, whole_task: bool) -> tuple[dict, list[int]]:
    """A variant's verdict and the true onsets it was judged against (protocol or whole task)."""
    v = r["variants"][key]
    if whole_task:
        return v.get("whole_task", v), r["truth"].get("whole_task_onsets_us",
                                                      r["truth"]["onsets_us"])
    return v, r["truth"]["onsets_us"]


def _confusion(results: list[dict], key: str, whole_task: bool = False):
    from evslip.detection.metrics import TrialOutcome as DetOutcome
    from evslip.detection.metrics import confusion_matrix

    outs = []
    for r in results:
        v, onsets = _judged(r, key, whole_task)
        outs.append(DetOutcome(v["label"], onsets[0] if onsets else None,
                               v["first_detection_us"], v["latency_us"], v["n_episodes"]))
    return confusion_matrix(outs)


def aggregate_accuracy(exp: Experiment, results: list[dict], failed: list[dict]) -> dict:
    paper = PAPER_TABLE_I if exp.name == "accuracy" else PAPER_TABLE_II
    rows, verdicts, matrices, claims = [], [], {}, []
    labels_rows, whole_rows = [], []
    acc = {}
    for key, name in (("baseline-500us", "baseline"), ("feature-harris-500us", "feature")):
        cm = _confusion(results, key)
        pct = cm.percent
        matrices[f"{name} (measured)"] = pct.tolist()
        matrices[f"{name} (paper)"] = paper[name]
        for i, truth in enumerate(("Slip", "No-Slip")):
            m = [float(pct[i, 0]), float(pct[i, 1])]
            p = paper[name][i]
            ok = all(not math.isnan(a) and abs(a - b) <= AGREE_PP for a, b in zip(m, p, strict=True))
            rows.append([name, truth, m[0], m[1], p[0], p[1]])
            verdicts.append(_verdict(ok, f"within {AGREE_PP:g} pp", f"more than {AGREE_PP:g} pp apart"))
        lat = [r["variants"][key]["latency_us"] for r in results
               if r["variants"][key]["label"] == "TP"]
        labels_rows.append([name, cm.tp, cm.fp_slip + cm.fp_free, cm.fn, cm.tn, cm.n_trials,
                            _mean(lat) / 1000 if lat else math.nan])
        acc[name] = float(pct[0, 0])
        whole = _confusion(results, key, whole_task=True)
        wl = [_judged(r, key, True)[0] for r in results]
        wlat = [v["latency_us"] for v in wl if v["label"] == "TP"]
        whole_rows.append([name, float(whole.percent[0, 0]), float(whole.percent[0, 1]),
                           whole.tp, whole.fp_slip + whole.fp_free, whole.fn, whole.tn,
                           _mean(wlat) / 1000 if wlat else math.nan])
    ok = acc["feature"] > acc["baseline"]
    claims.append({"claim": "the feature-based approach is more accurate than the baseline",
                   "measured": f"TP {acc['feature']:.0f} % vs {acc['baseline']:.0f} %",
                   "paper": f"{paper['feature'][0][0]:.0f} % vs {paper['baseline'][0][0]:.0f} %",
                   "verdict": _verdict(ok, "feature better", "feature not better")})
    return {
        "tables": [
            {"id": "confusion", "caption": "Confusion matrices (percent; rows truth, columns "
             "detected), measured beside the paper's", "header": [
                 "approach", "truth", "Slip %", "No-Slip %", "paper Slip %", "paper No-Slip %"],
             "rows": rows, "verdicts": verdicts},
            {"id": "outcomes", "caption": "Trial outcomes (TP timely, FP early, FN missed) and "
             "mean latency of timely detections", "header": [
                 "approach", "TP", "FP", "FN", "TN", "trials", "latency ms"],
             "rows": labels_rows},
            {"id": "whole_task", "caption": "Not the paper's protocol: the same trials judged "
             "over the whole task, from the end of sampling (grasp and lift included), the "
             "detector's state fresh there", "header": [
                 "approach", "actual slip: Slip %", "actual slip: No-Slip %", "TP", "FP", "FN",
                 "TN", "latency ms"], "rows": whole_rows},
        ],
        "claims": claims, "matrices": matrices,
    }


def _false_table(results, keys_names, caption, id_="false_slips"):
    rows = []
    stats = {}
    for key, name in keys_names:
        s = _variant_stats(results, key)
        stats[key] = s
        rows.append([name, s["trials"], s["false_per_trial"], s["false_per_s"],
                     s["chance_pct"]])
    return stats, {"id": id_, "caption": caption, "header": [
        "variant", "trials", "false slips / trial", "false slips / s",
        "trials with a false slip %"], "rows": rows}


def aggregate_sampling(exp, results, failed):
    names = [(k, k) for k in ("baseline-500us", "baseline-10000us", "feature-harris-500us",
                              "feature-harris-10000us")]
    stats, table = _false_table(results, names, "False slips in the slip-free monitored time "
                                "(illumination + vibration, no slip)")
    claims = []
    for w in ("500us", "10000us"):
        b, f = stats[f"baseline-{w}"]["false_per_s"], stats[f"feature-harris-{w}"]["false_per_s"]
        claims.append({"claim": f"baseline far worse than feature-based at {w}",
                       "measured": f"{b:.3g} vs {f:.3g} false slips/s", "paper": "baseline "
                       "'a huge number', feature 'only few'",
                       "verdict": _compare([b, f], b > f, "baseline worse",
                                           "baseline not worse")})
    for approach, paper_pct in (("baseline", 50.0), ("feature-harris", 20.0)):
        fine, coarse = (stats[f"{approach}-500us"]["false_per_s"],
                        stats[f"{approach}-10000us"]["false_per_s"])
        imp = (100.0 * (1 - fine / coarse)) if coarse > 0 else math.nan
        ok = not math.isnan(imp) and imp > 0
        claims.append({"claim": f"{approach}: fewer false slips at 0.5 ms than at 10 ms",
                       "measured": f"{fine:.3g} vs {coarse:.3g} /s (improvement "
                       f"{'n/a' if math.isnan(imp) else f'{imp:.0f} %'})",
                       "paper": f"improved by {paper_pct:.0f} %",
                       "verdict": _verdict(ok, "better at 0.5 ms" + (
                           "" if abs(imp - paper_pct) <= 15 else f" (by {imp:.0f} %, paper "
                           f"{paper_pct:.0f} %)"), "not better at 0.5 ms")})
    bars = {"baseline": [stats["baseline-500us"]["false_per_s"],
                         stats["baseline-10000us"]["false_per_s"]],
            "feature": [stats["feature-harris-500us"]["false_per_s"],
                        stats["feature-harris-10000us"]["false_per_s"]]}
    return {"tables": [table], "claims": claims,
            "bars": {"groups": ["0.5 ms", "10 ms"], "bars": bars, "ylabel": "false slips / s"}}


def aggregate_noise_levels(exp, results, failed):
    rows, chance = [], {}
    for scale, sp in ((1.0, "base"), (3.0, "3x (set point 1)"), (6.0, "6x (set point 2)")):
        for feat in ("edge", "corner"):
            key = f"{feat}-harris-500us" + ("" if scale == 1.0 else f"-x{scale:g}")
            s = _variant_stats(results, key)
            chance[(feat, scale)] = s["chance_pct"]
            rows.append([sp, feat, s["trials"], s["chance_pct"], s["false_per_s"]])
    claims = []
    for scale, sp in ((1.0, "base"), (3.0, "3x"), (6.0, "6x")):
        c, e = chance[("corner", scale)], chance[("edge", scale)]
        claims.append({"claim": f"corner more robust than edge at {sp}",
                       "measured": f"corner {c:.0f} % vs edge {e:.0f} % chance",
                       "paper": "corner 10 % / 50 %, edge 50 % / 100 % (one reading of the "
                       "paper's sentence, see the quote)",
                       "verdict": _compare([c, e], c <= e, "corner <= edge",
                                            "corner worse than edge")})
    bars = {feat: [chance[(feat, s)] for s in (1.0, 3.0, 6.0)] for feat in ("edge", "corner")}
    return {"tables": [{"id": "noise_levels", "caption": "Chance of a false slip per feature "
                        "detector (edge-only, corner-only) with the threshold at each set point",
                        "header": ["set point", "feature", "trials", "chance of a false slip %",
                                   "false slips / s"], "rows": rows}],
            "claims": claims,
            "bars": {"groups": ["base", "3x", "6x"], "bars": bars,
                     "ylabel": "trials with a false slip (%)"},
            "notes": ["Set point k here means thresholds k times the sampled noise (base) in a "
                      "trial without slip: a higher set point can only lower the chance. The "
                      "paper's numbers rise from set point 1 to 2 ('for increased noise'), so "
                      "its set points may rather be noise levels; only the corner-vs-edge order "
                      "is compared."]}


def aggregate_features(exp, results, failed):
    names = [("edge-harris-500us", "edge only"), ("corner-harris-500us", "corner only"),
             ("feature-harris-500us", "edge AND corner")]
    stats, table = _false_table(results, names, "False slips with single and multiple features "
                                "(0.5 ms, illumination + vibration, no slip)")
    e, c, f = (stats[k]["false_per_s"] for k, _ in names)
    ok = f <= min(e, c) and f < max(e, c)  # all zero shows nothing
    claims = [{"claim": "multiple features give fewer false slips than a single one",
               "measured": f"AND {f:.3g} /s, edge {e:.3g} /s, corner {c:.3g} /s",
               "paper": "'less false slips compared to single feature'",
               "verdict": _compare([e, c, f], ok, "AND fewest", "AND not fewest")}]
    bars = {"false slips / s": [e, c, f]}
    return {"tables": [table], "claims": claims,
            "bars": {"groups": ["edge", "corner", "edge AND corner"], "bars": bars,
                     "ylabel": "false slips / s"}}


_DETECTORS = ("harris", "fast", "arcstar")
#: The two like-for-like comparisons of the corner detectors: (name, variant key of detector d
#: at window w, caption).
_DETECTOR_COMPARISONS = (
    ("corners", lambda d, w: f"corner-{d}-{w}us",
     "(a) corners alone: the corner-only detector with each detector's corners"),
    ("edges+corners", lambda d, w: f"feature-{d}-edges_harris-{w}us",
     "(b) feature-based: e-Harris's edges AND each detector's corners"),
)


def aggregate_detectors(exp, results, failed):
    tables, claims, bars = [], [], {}
    for cmp_name, key_of, caption in _DETECTOR_COMPARISONS:
        names = [(key_of(d, w), f"{d} {w / 1000:g} ms") for w in (500, 10000)
                 for d in _DETECTORS]
        stats, table = _false_table(results, names, f"{caption}; false slips under "
                                    "illumination + vibration, no slip",
                                    id_=f"false_slips_{cmp_name.replace('+', '_')}")
        tables.append(table)
        for w in (500, 10000):
            fs = {d: stats[key_of(d, w)]["false_per_s"] for d in _DETECTORS}
            best = min(fs.values())
            claims.append({"claim": f"{cmp_name}: e-Harris fewest false slips at "
                           f"{w / 1000:g} ms",
                           "measured": ", ".join(f"{d} {v:.3g}/s" for d, v in fs.items()),
                           "paper": "e-Harris fewest",
                           "verdict": _compare(list(fs.values()), fs["harris"] <= best,
                                               "e-Harris fewest", "another detector has fewer")})
            claims.append({"claim": f"{cmp_name}: ARC* worse than e-FAST at {w / 1000:g} ms",
                           "measured": f"arcstar {fs['arcstar']:.3g}/s, fast {fs['fast']:.3g}/s",
                           "paper": "ARC* worse than e-FAST consistently",
                           "verdict": _compare(list(fs.values()), fs["arcstar"] > fs["fast"],
                                               "ARC* worse", "ARC* not worse")})
        for d in _DETECTORS:
            bars[f"{d} ({cmp_name})"] = [stats[key_of(d, w)]["false_per_s"] for w in (500, 10000)]
    return {"tables": tables, "claims": claims,
            "bars": {"groups": ["0.5 ms", "10 ms"], "bars": bars, "ylabel": "false slips / s"},
            "notes": ["e-FAST and ARC* label corners only (no edge class), so the paper's "
                      "edge AND corner detector cannot fire with their labels alone; evslip "
                      "refuses that combination. The comparison is made (a) on corners alone "
                      "and (b) with e-Harris's edges AND each detector's corners (with e-Harris "
                      "on both sides, (b) is the paper's feature-based detector)."]}


def aggregate_suppression(exp, results, failed):
    tables, claims = [], []
    by_cond: dict[str, list[dict]] = {}
    for r in results:
        by_cond.setdefault(r["condition"], []).append(r)
    for cond, _ in exp.conditions:
        rs = by_cond.get(cond, [])
        paper = PAPER_TABLE_IV[cond]
        rows = []
        # Every row of the paper's table, measured beside it (blank when fewer trials ran).
        for i in range(max(len(rs), len(paper["qsm_mm"]))):
            p_n = paper["n_control"][i] if i < len(paper["n_control"]) else None
            p_q = paper["qsm_mm"][i] if i < len(paper["qsm_mm"]) else None
            if i >= len(rs):
                rows.append([i + 1, None, p_n, None, p_q, None, None, "-", None, "-"])
                continue
            r = rs[i]
            q = r["qsm"]
            forces = [round(c["force_pct"], 1) for c in r["commands"] if c["reason"] != "grasp"]
            rows.append([i + 1, r["n_control"], p_n, q.get("qsm_mm"), p_q, q.get("true_mm"),
                         q.get("error_mm"), " / ".join(f"{f:g}" for f in forces) or "-",
                         r["true_travel_mm"], "yes" if r["held"] else "no"])
        tables.append({"id": f"table_iv_{cond.replace('+', '_')}", "caption": f"Table IV "
                       f"({cond}): measured beside the paper", "header": [
                           "trial", "N_control", "paper N_control", "Q_sm mm", "paper Q_sm mm",
                           "true displacement mm", "Q_sm - true mm", "forces commanded %",
                           "true slip travel mm", "object held"], "rows": rows})
        phase_rows = []
        if rs:
            for ph in rs[0]["phases"]:
                phase_rows.append([ph["phase"], ph["slips_detected"], ph["commands"],
                                   ph["force_commanded_pct"], ph["true_slips"],
                                   ph["true_travel_mm"]])
        tables.append({"id": f"phases_{cond.replace('+', '_')}", "caption": f"Per phase, "
                       f"trial 1 ({cond}); paper forces: "
                       f"{' / '.join(str(f) for f in paper['forces_pct'])} %", "header": [
                           "phase", "slips detected", "commands", "force in force %",
                           "true slips", "true travel mm"], "rows": phase_rows})
        qsm = [r["qsm"].get("qsm_mm") for r in rs]
        mq, pq = _mean(qsm), float(np.mean(paper["qsm_mm"]))
        claims.append({"claim": f"mean Q_sm ({cond})", "measured": f"{mq:.2f} mm",
                       "paper": f"{pq:.2f} mm",
                       "verdict": _verdict(not math.isnan(mq) and abs(mq - pq) <= AGREE_QSM_MM,
                                           f"within {AGREE_QSM_MM:g} mm",
                                           f"more than {AGREE_QSM_MM:g} mm apart")})
        mn, pn = _mean([r["n_control"] for r in rs]), float(np.mean(paper["n_control"]))
        claims.append({"claim": f"mean N_control ({cond})", "measured": f"{mn:.1f}",
                       "paper": f"{pn:.1f}", "verdict": _verdict(
                           not math.isnan(mn) and abs(mn - pn) <= 1.0, "within 1",
                           "more than 1 apart")})
        err = [r["qsm"].get("error_mm") for r in rs]
        me = _mean([abs(e) for e in err if e is not None])
        claims.append({"claim": f"Q_sm from events matches the true displacement ({cond})",
                       "measured": f"mean |Q_sm - true| {me:.2f} mm",
                       "paper": "(not measurable on the rig)",
                       "verdict": _verdict(not math.isnan(me) and me <= 0.5, "within 0.5 mm",
                                           "more than 0.5 mm off")})
        held = [r["held"] for r in rs]
        claims.append({"claim": f"no grasp failure ({cond})",
                       "measured": f"{sum(held)} of {len(held)} held",
                       "paper": "100 % success rate",
                       "verdict": _verdict(bool(held) and all(held), "all held",
                                           "some dropped")})
    return {"tables": tables, "claims": claims}


# -- the registry -------------------------------------------------------------------------------
_NOISE_PROTOCOL = ("The 'noise' scenario (Sec. V-B illumination test): the box is held at 5 N "
                   "per contact, lifted; the LED on the other arm moves up, down, right and "
                   "left and the compliant arm vibrates, from the start: the 1 s sampling stage "
                   "captures them ('Mechanical vibrations and illumination uncertainties in "
                   "static condition are also captured in the sampling process'). Nothing "
                   "slips, so every slip detected after sampling is false. S_bias 10 %.")
EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("accuracy", "Slip detection accuracy (Table I)",
               "The 'load' scenario (Sec. V-A): grasp at 5 N per contact, lift 50 cm, hold, drop "
               "200 g from 4-8 cm. Thresholds sampled over the first second (before the grasp). "
               "As the paper's load test, detections are judged once the arm is stationed: "
               "from the arm's 2 % settling time after the lift (phase 'stationed', "
               "evslip.sim.scenarios.arm_settling_s) to the end, the detector's state fresh "
               "there. A trial is TP when the first episode starts within [-10 ms, +50 ms] of "
               "the true onset, FP when one starts earlier, FN when none by then. The same "
               "trials judged over the whole task are reported apart (not the paper's "
               "protocol).",
               "load", 50, (_v("baseline"), _v("feature")), aggregate_accuracy,
               params={"judge_from_phase": "stationed"}),
    Experiment("accuracy-noise", "Detection of actual slips under uncertainty (Table II)",
               "The 'load-noise' scenario: the load test under the moving LED and arm vibration "
               "(Sec. V-B), both already on during sampling (the paper: 'Mechanical vibrations "
               "and illumination uncertainties in static condition are also captured in the "
               "sampling process'). Judged and classified as in 'accuracy'.",
               "load-noise", 25, (_v("baseline"), _v("feature")), aggregate_accuracy,
               params={"judge_from_phase": "stationed"}),
    Experiment("sampling-rate", "Sampling rate: 0.5 ms vs 10 ms windows", _NOISE_PROTOCOL,
               "noise", 16, (_v("baseline"), _v("feature"), _v("baseline", window_us=10_000),
                             _v("feature", window_us=10_000)), aggregate_sampling),
    Experiment("noise-levels", "Noise levels: each feature's chance of a false slip",
               _NOISE_PROTOCOL + " Edge-only and corner-only detectors with thresholds at 1x, "
               "3x and 6x the sampled noise.", "noise", 16,
               tuple(_v(f, scale=s) for s in (1.0, 3.0, 6.0) for f in ("edge", "corner")),
               aggregate_noise_levels),
    Experiment("features", "Single vs multiple features", _NOISE_PROTOCOL, "noise", 16,
               (_v("edge"), _v("corner"), _v("feature")), aggregate_features),
    Experiment("detectors", "Corner detectors compared like for like",
               _NOISE_PROTOCOL + " e-Harris (paper preset), e-FAST (rpg) and ARC* (reference) at "
               "0.5 ms and 10 ms, (a) on corners alone (corner-only detector) and (b) with "
               "e-Harris's edges AND each detector's corners (e-FAST and ARC* label no edges, so "
               "the edge AND corner detector cannot fire with their labels alone).", "noise", 3,
               tuple(_v("corner", d, w) for w in (500, 10_000) for d in _DETECTORS)
               + tuple(_v("feature", d, w, edge_detector="harris") for w in (500, 10_000)
                       for d in _DETECTORS),
               aggregate_detectors),
    Experiment("suppression", "Slip suppression in the complete manipulation task (Table IV)",
               "The 'manipulation' scenario closed loop (Sec. VI-B): caging at 2 %, a 5 cm lift "
               "that slips under caging, lift 45 cm, a fast 0.45 m move at 1 m/s, loading with "
               "200 g, lowering to surface contact, release. The runtime pipeline samples the "
               "noise, grasps at the caging force, monitors with the feature-based detector "
               "(e-Harris, 0.5 ms) and sends the paper's fuzzy controller's force (input ranges "
               "of the built-in paper task: edges 0-100, corners 0-30) through the safety unit to "
               "the simulated gripper until the release. Q_sm: the distance between the "
               "marker's centroids from its detected corner points (clusters of corner events, "
               "weighted equally) in the last 20 ms frame showing all its corners before the "
               "lift and the last showing every corner still in view before the release, "
               "beside the simulator's true displacement between the same instants.",
               "manipulation", 5, (), aggregate_suppression,
               conditions=(("vibration", {"led": False}),
                           ("vibration+illumination", {"led": True}))),
)}

#: The order of ``all``.
ALL = ("accuracy", "accuracy-noise", "sampling-rate", "noise-levels", "features", "detectors",
       "suppression")


#: Scenario parameters that give this project's protocols before issue 14 (vibration and LED
#: started after sampling; the load test's weight fell 0.6-1.0 s after the lift; lowering went
#: 20 mm into the table): ``run_experiment(..., scenario_params=BEFORE_ISSUE_14)`` on today's
#: simulator separates what the protocols changed from what the physics changed.
BEFORE_ISSUE_14: dict[str, dict[str, Any]] = {
    "noise": {"noise_in_sampling": False},
    "load": {"noise_in_sampling": False, "settled_drop": False},
    "load-noise": {"noise_in_sampling": False, "settled_drop": False},
    "manipulation": {"noise_in_sampling": False, "lower_overtravel_m": 0.02},
}


def _scenario_params(scenario: str, quick: bool, extra: Mapping[str, Any] | None = None,
                     given: Mapping[str, Mapping[str, Any]] | None = None) -> dict:
    params = dict(extra or {})
    params.update((given or {}).get(scenario, {}))
    if quick:  # quick wins: it also switches the LED of the illuminated conditions off
        params.update(QUICK_PARAMS.get(scenario, {}))
    return params


def build_specs(exp: Experiment, *, trials: int | None = None, seed: int = 0,
                quick: bool = False, variants: Sequence[dict] | None = None,
                overrides: Mapping[int, Mapping[str, Any]] | None = None,
                scenario_params: Mapping[str, Mapping[str, Any]] | None = None,
                ) -> list[TrialSpec]:
    """The trials of ``exp``; ``overrides`` maps a trial index to parameter changes,
    ``scenario_params`` a scenario name to parameters for every trial of it (e.g.
    :data:`BEFORE_ISSUE_14`)."""
    n = exp.trials if trials is None else int(trials)
    if n < 1:
        raise ConfigError(f"--trials must be >= 1, got {n}")
    specs = []
    overrides = overrides or {}
    if exp.conditions:
        from evslip.runtime.stages import TASK_PRESETS

        task = TASK_PRESETS["paper"]
        idx = 0
        for cond, cparams in exp.conditions:
            for i in range(n):
                params = {"scenario_params": _scenario_params(exp.scenario, quick, cparams,
                                                              scenario_params),
                          "edge_range": task.edge_range, "corner_range": task.corner_range,
                          "keep_series": i == 0, "condition": cond}
                params.update(overrides.get(idx, {}))
                specs.append(TrialSpec(exp.name, idx, trial_seed(seed, i), SUPPRESSION_FUNC,
                                       params))
                idx += 1
        return specs
    for i in range(n):
        params = {"scenario": exp.scenario,
                  "scenario_params": _scenario_params(exp.scenario, quick,
                                                      given=scenario_params),
                  "variants": [dict(v) for v in (variants or exp.variants)],
                  "keep_series": i == 0, **exp.params}
        params.update(overrides.get(i, {}))
        specs.append(TrialSpec(exp.name, i, trial_seed(seed, i), DETECTION_FUNC, params))
    return specs


def _summarise(exp: Experiment, outcomes: Sequence[TrialOutcome]) -> tuple[list[dict], list[dict]]:
    ok, failed = [], []
    for o in outcomes:
        if o.ok:
            r = dict(o.result)
            r["index"], r["seed"] = o.spec.index, o.spec.seed
            if exp.conditions:
                r["condition"] = o.spec.params.get("condition")
                r["true_travel_mm"] = round(sum(e["travel_mm"] for e in r["true_slips"]), 4)
            ok.append(r)
        else:
            failed.append({"index": o.spec.index, "seed": o.spec.seed, "error": o.error,
                           "traceback": o.traceback,
                           "params": {k: v for k, v in o.spec.params.items()
                                      if k != "variants"}})
    return ok, failed


def _strip_trial(exp: Experiment, r: dict) -> dict:
    """The trial's result restricted to ``exp``'s variants (trials may serve several)."""
    if exp.conditions:
        return r
    from evslip.experiments.trials import variant_key

    keep = {variant_key(v) for v in exp.variants}
    out = dict(r)
    out["variants"] = {k: v for k, v in r["variants"].items() if k in keep}
    if "series" in out:
        out["series"] = dict(out["series"])
        out["series"]["windows"] = {k: v for k, v in out["series"]["windows"].items()
                                    if k in keep}
    return out


def aggregate(exp: Experiment, outcomes: Sequence[TrialOutcome], *, config: Mapping[str, Any],
              wall_s: float) -> dict:
    """Everything of one experiment as a JSON-able dict (what ``results.json`` holds)."""
    from evslip.experiments.environment import environment

    ok, failed = _summarise(exp, outcomes)
    ok = [_strip_trial(exp, r) for r in ok]
    agg = exp.aggregate(exp, ok, failed) if ok else {"tables": [], "claims": []}
    return {"experiment": exp.name, "title": exp.title, "protocol": exp.protocol,
            "paper_quote": PAPER_QUOTES.get(exp.name, ""), "config": dict(config),
            "environment": environment(), "wall_s": wall_s, "n_trials": len(outcomes),
            "n_failed": len(failed), "failed": failed, "trials": ok, **agg}


def run_experiment(name: str, *, trials: int | None = None, workers: int = 1,
                   scheduler: str | None = None, seed: int = 0, quick: bool = False,
                   out: str | None = None,
                   progress: Callable[[TrialOutcome, int, int], None] | None = None,
                   overrides: Mapping[int, Mapping[str, Any]] | None = None,
                   scenario_params: Mapping[str, Mapping[str, Any]] | None = None,
                   ) -> dict[str, dict]:
    """Run experiment ``name`` (or ``all``); returns ``{experiment: results}``.

    With ``out`` each experiment writes ``out/<experiment>/`` (:mod:`evslip.experiments.output`)
    and ``all`` also ``out/report.html``. ``scenario_params`` maps a scenario name to
    parameters of every trial of it (:data:`BEFORE_ISSUE_14`: the earlier protocols).
    """
    for sc, given in (scenario_params or {}).items():
        if not isinstance(given, Mapping):
            raise ConfigError(f"scenario_params[{sc!r}] must be a mapping of parameters")
    names = ALL if name == "all" else tuple(n.strip() for n in name.split(","))
    for n in names:
        if n not in EXPERIMENTS:
            raise ConfigError(f"unknown experiment {n!r}; choose one of "
                              f"{', '.join([*EXPERIMENTS, 'all'])}")
    config = {"trials": trials, "workers": workers, "scheduler": scheduler, "seed": seed,
              "quick": quick, "scenario_params_quick": QUICK_PARAMS if quick else None,
              "scenario_params": {k: dict(v) for k, v in (scenario_params or {}).items()}}
    # Open-loop experiments on the same scenario share their simulated trials.
    groups: dict[str, list[Experiment]] = {}
    for n in names:
        exp = EXPERIMENTS[n]
        groups.setdefault("suppression" if exp.conditions else exp.scenario, []).append(exp)
    results: dict[str, dict] = {}
    for exps in groups.values():
        counts = [e.trials if trials is None else int(trials) for e in exps]
        variants: list[dict] = []
        for e in exps:
            for v in e.variants:
                if v not in variants:
                    variants.append(v)
        specs = build_specs(exps[0], trials=max(counts), seed=seed, quick=quick,
                            variants=variants if not exps[0].conditions else None,
                            overrides=overrides, scenario_params=scenario_params)
        if len(exps) > 1:
            specs = [TrialSpec("+".join(e.name for e in exps), s.index, s.seed, s.func, s.params)
                     for s in specs]
        start = time.perf_counter()
        outcomes = run_trials(specs, workers=workers, scheduler=scheduler, progress=progress)
        wall = time.perf_counter() - start
        for e, count in zip(exps, counts, strict=True):
            mine = outcomes if e.conditions else outcomes[:count]
            cfg = {**config, "trials": len(mine) if not e.conditions else count,
                   "shared_with": [x.name for x in exps if x is not e]}
            results[e.name] = aggregate(e, mine, config=cfg, wall_s=wall)
    ordered = {n: results[n] for n in names}
    if out is not None:
        from evslip.experiments.output import write_all, write_experiment

        for res in ordered.values():
            write_experiment(res, out)
        if name == "all":
            write_all(ordered, out)
    return ordered
