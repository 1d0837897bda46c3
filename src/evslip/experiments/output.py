"""What an experiment leaves on disk: ``results.json``, CSV tables, PNG figures, ``report.html``.

``DIR/<experiment>/results.json`` holds every number with the configuration, the seeds and the
versions; ``*.csv`` one file per table plus ``trials.csv`` (one row per trial and variant);
``*.png`` the figures; ``report.html`` the tables beside the paper's values with a verdict.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from evslip.io.atomic import atomic_open, write_text_file
from evslip.viz import experiment_figures as figs
from evslip.viz.report import Section, Table, write_report


def _json_default(obj: Any):
    import numpy as np

    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    return str(obj)


def _clean(obj: Any) -> Any:
    """NaN / inf -> None, so results.json is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def _write_csv(path: Path, header, rows) -> None:
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow(["" if v is None or (isinstance(v, float) and math.isnan(v)) else v
                        for v in row])


def _trial_rows(res: Mapping) -> tuple[list[str], list[list]]:
    if res["experiment"] == "suppression":
        header = ["index", "seed", "condition", "n_control", "qsm_mm", "qsm_px", "true_mm",
                  "error_mm", "final_force_pct", "held", "n_events"]
        rows = [[r["index"], r["seed"], r["condition"], r["n_control"], r["qsm"].get("qsm_mm"),
                 r["qsm"].get("qsm_px"), r["qsm"].get("true_mm"), r["qsm"].get("error_mm"),
                 r["final_force_pct"], r["held"], r["n_events"]] for r in res["trials"]]
        return header, rows
    header = ["index", "seed", "variant", "label", "n_episodes", "n_false", "false_per_s",
              "latency_us", "onset_us", "th_raw", "th_edge", "th_corner", "n_events"]
    rows = []
    for r in res["trials"]:
        onset = r["truth"]["onsets_us"][0] if r["truth"]["onsets_us"] else None
        for key, v in r["variants"].items():
            th = v["thresholds"]
            rows.append([r["index"], r["seed"], key, v["label"], v["n_episodes"], v["n_false"],
                         v["false_per_s"], v["latency_us"], onset, th["raw"], th["edge"],
                         th["corner"], r["n_events"]])
    return header, rows


def _figures(res: Mapping, outdir: Path) -> list[tuple[Path, str]]:
    out = []
    name = res["experiment"]
    if "matrices" in res:
        p = outdir / "confusion.png"
        figs.confusion_figure(res["matrices"], p, title=res["title"])
        out.append((p, "Confusion matrices, measured beside the paper's (percent)."))
    if "bars" in res:
        b = res["bars"]
        p = outdir / "false_slips.png"
        figs.bar_figure(b["groups"], b["bars"], p, ylabel=b["ylabel"], title=res["title"])
        out.append((p, f"{res['title']}: {b['ylabel']}, mean over "
                       f"{res['n_trials'] - res['n_failed']} trials."))
    first = next((r for r in res["trials"] if "series" in r), None)
    if first is not None and name != "suppression":
        p = outdir / "trial.png"
        figs.trial_figure(first["series"], p, phases=first["truth"]["phases"],
                          onsets_us=first["truth"]["onsets_us"],
                          title=f"{name}: trial {first['index']} (seed {first['seed']})")
        out.append((p, f"Trial {first['index']}: F/T tangential load, raw events, edge and "
                       "corner counts per window, and the slip signal of each detector variant "
                       "(phases shaded; dashed: true onset)."))
    if name == "suppression":
        for r in res["trials"]:
            if "series" in r:
                cond = r["condition"].replace("+", "_")
                p = outdir / f"task_{cond}.png"
                figs.task_figure(r["series"], p, title=f"Manipulation task closed loop, "
                                 f"{r['condition']}, trial seed {r['seed']}")
                out.append((p, f"Complete manipulation task ({r['condition']}): F/T, events, "
                               "edge and corner counts, detected and true slip, grip force "
                               "commanded by the fuzzy controller and the actual force, over "
                               "the task phases (the paper's Fig. 11/12 rows)."))
    return out


def sections_for(res: Mapping, figures: list[tuple[Path, str]]) -> list[Section]:
    cfg = res["config"]
    ran = (f"Run: {res['n_trials']} trials ({res['n_failed']} failed), base seed {cfg['seed']}, "
           f"{'quick (shortened scenarios, no moving LED), ' if cfg.get('quick') else ''}"
           f"{cfg['workers']} worker(s){', scheduler ' + cfg['scheduler'] if cfg['scheduler'] else ''}"
           f", {res['wall_s']:.1f} s wall"
           + (f" (trials shared with {', '.join(cfg['shared_with'])})"
              if cfg.get("shared_with") else "") + ".")
    sec = Section(res["title"], paragraphs=[res["protocol"], ran])
    if res.get("paper_quote"):
        sec.notes.append(f"Paper: \u201c{res['paper_quote']}\u201d")
    claims = res.get("claims", [])
    if claims:
        sec.tables.append(Table("Claims of the paper, checked", ["claim", "measured", "paper"],
                                [[c["claim"], c["measured"], c["paper"]] for c in claims],
                                [c["verdict"] for c in claims]))
    for t in res.get("tables", []):
        sec.tables.append(Table(t["caption"], t["header"], t["rows"], t.get("verdicts")))
    sec.figures.extend(figures)
    sec.notes.extend(res.get("notes", []))
    for f in res.get("failed", []):
        sec.notes.append(f"Trial {f['index']} (seed {f['seed']}) failed: {f['error']}")
    return [sec]


def _meta(res: Mapping) -> str:
    env = res["environment"]
    return (f"evslip {env['evslip']}, numpy {env['numpy']}, numba {env['numba']}, mujoco "
            f"{env['mujoco']}, dask {env['dask']}, python {env['python']}; {env['cpu']} "
            f"({env['cpu_count']} CPUs), {env['platform']}.")


def write_experiment(res: dict, out: str | Path) -> Path:
    """Write ``out/<experiment>/`` (see the module docstring); returns the directory."""
    outdir = Path(out) / res["experiment"]
    outdir.mkdir(parents=True, exist_ok=True)
    write_text_file(outdir / "results.json",
                    json.dumps(_clean(res), indent=1, default=_json_default))
    for t in res.get("tables", []):
        _write_csv(outdir / f"{t['id']}.csv", t["header"] + (["verdict"] if t.get("verdicts")
                                                             else []),
                   [list(r) + ([t["verdicts"][i]] if t.get("verdicts") else [])
                    for i, r in enumerate(t["rows"])])
    if res.get("claims"):
        _write_csv(outdir / "claims.csv", ["claim", "measured", "paper", "verdict"],
                   [[c["claim"], c["measured"], c["paper"], c["verdict"]] for c in res["claims"]])
    header, rows = _trial_rows(res)
    _write_csv(outdir / "trials.csv", header, rows)
    figures = _figures(res, outdir)
    write_report(outdir / "report.html", f"evslip experiment: {res['experiment']}",
                 res["title"], sections_for(res, figures), _meta(res))
    return outdir


def write_all(results: Mapping[str, dict], out: str | Path) -> Path:
    """``out/report.html`` with every experiment's section (after :func:`write_experiment`)."""
    sections: list[Section] = []
    meta = ""
    for res in results.values():
        outdir = Path(out) / res["experiment"]
        sections += sections_for(res, _figures(res, outdir))
        meta = _meta(res)
    return write_report(Path(out) / "report.html", "evslip: the paper's experiments",
                        "Every experiment of Sections V-VI on the simulator, beside the paper's "
                        "published values", sections, meta)
