"""Figures of the experiments, in the style of the paper's.

* :func:`task_figure`: the multi-row task figure of Figs. 11-12 (F/T, events, edge and corner
  counts, slip signal, grip force), over the task phases, from a closed-loop trial's series;
* :func:`trial_figure`: the detection figure of one open-loop trial (F/T, raw / edge / corner
  counts, the slip signal of every variant);
* :func:`confusion_figure`: confusion matrices side by side, measured and published;
* :func:`bar_figure`: grouped bars (false slips per second, chance of a false slip, ...).

Inputs are the plain dicts the trials return (``series``), so figures can be redrawn from a
``results.json`` without rerunning anything.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from evslip.io.atomic import atomic_path  # noqa: E402

_C = {"raw": "#444444", "edge": "#1f77b4", "corner": "#d62728", "ft": "#2ca02c",
      "slip": "#9467bd", "force": "#ff7f0e", "actual": "#8c564b", "true": "#e377c2"}
_PHASE_COLORS = ("#f2f2f2", "#e4ecf7")


def _save(fig, path: str | os.PathLike) -> str:
    try:
        with atomic_path(path) as part:  # checked, written aside, renamed when complete
            fig.savefig(part, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return str(path)


def _phases(axes, phases: Sequence[Mapping], top) -> None:
    for i, ph in enumerate(phases):
        a, b = ph["start_us"] * 1e-6, ph["end_us"] * 1e-6
        for ax in axes:
            ax.axvspan(a, b, color=_PHASE_COLORS[i % 2], lw=0, zorder=0)
        top.text((a + b) / 2, 1.02, ph["name"], transform=top.get_xaxis_transform(),
                 ha="center", va="bottom", fontsize=7, rotation=0)


def _episodes(ax, t, slip, color="#ffd92f") -> None:
    """Shade the runs of ``slip`` (the paper's yellow region)."""
    slip = np.asarray(slip, dtype=bool)
    if slip.size == 0:
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], slip.astype(int), [0]])))
    step = (t[1] - t[0]) if len(t) > 1 else 0.0005
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[b - 1] + step, color=color, alpha=0.5, lw=0, zorder=1)


def task_figure(series: Mapping, path: str | os.PathLike, *, title: str = "") -> str:
    """The paper's Fig. 11/12 rows for one closed-loop trial (``suppression.task_series``)."""
    w = series["windows"]
    t = np.asarray(w["t_s"])
    fig, axes = plt.subplots(5, 1, figsize=(11, 9), sharex=True,
                             gridspec_kw={"height_ratios": [1.1, 1, 1.2, 0.7, 1.1]})
    ft = series["ft"]
    ax = axes[0]
    ax.plot(ft["t_s"], ft["fn_n"], color=_C["actual"], lw=0.8, label="F/T normal (grip) N")
    ax.plot(ft["t_s"], ft["ft_n"], color=_C["ft"], lw=0.8, label="F/T tangential N")
    ax.set_ylabel("F/T (N)")
    # headroom above the traces (a saturated sensor sits flat at its range: keep it visible)
    values = np.concatenate([np.asarray(ft["fn_n"], float), np.asarray(ft["ft_n"], float)])
    values = values[np.isfinite(values)]
    if values.size:
        ax.set_ylim(min(0.0, float(values.min())) - 0.5, 1.25 * max(0.0, float(values.max())) + 0.5)
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    ax = axes[1]
    ax.plot(t, w["raw"], color=_C["raw"], lw=0.6, drawstyle="steps-post")
    ax.set_ylabel(f"events /\n{w['window_us'] * w['merge'] / 1000:g} ms")
    ax = axes[2]
    ax.plot(t, w["edge"], color=_C["edge"], lw=0.6, drawstyle="steps-post", label="edge")
    ax.plot(t, w["corner"], color=_C["corner"], lw=0.6, drawstyle="steps-post", label="corner")
    ax.set_ylabel("features")
    ax.legend(loc="upper left", fontsize=7)
    ax = axes[3]
    ax.fill_between(t, 0, w["slip"], step="post", color=_C["slip"], alpha=0.8, label="detected")
    tr = series.get("truth", {})
    if tr:
        ax.plot(tr["t_s"], np.asarray(tr["slipping"]) * 0.5, color=_C["true"], lw=1.0,
                drawstyle="steps-post", label="true slip (sim)")
    ax.set_ylim(-0.05, 1.15)
    ax.set_yticks([0, 1])
    ax.set_ylabel("slip")
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    ax = axes[4]
    force = np.array([np.nan if v is None else v for v in w["force_pct"]], dtype=float)
    ax.plot(t, force, color=_C["force"], lw=1.4, drawstyle="steps-post",
            label="commanded (controller)")
    if tr:
        actual_pct = np.asarray(tr["grip_actual_n"]) / 40.0 * 100.0
        ax.plot(tr["t_s"], actual_pct, color=_C["actual"], lw=0.8, alpha=0.8,
                label="actual (sim, % of 40 N)")
    for c in series.get("commands", []):
        if c["reason"] != "grasp":
            ax.annotate(f"{c['force_pct']:.0f} %", (c["t_us"] * 1e-6, c["force_pct"]),
                        textcoords="offset points", xytext=(2, 4), fontsize=7)
    ax.set_ylabel("grip force (%)")
    ax.set_ylim(0, 105)
    ax.set_xlabel("time (s)")
    ax.legend(loc="lower right", fontsize=7)
    _phases(axes, series.get("phases", []), axes[0])
    for ax in axes[1:4]:
        _episodes(ax, t, w["slip"])
    if title:
        fig.suptitle(title, y=0.94, fontsize=10)
    fig.align_ylabels(axes)
    return _save(fig, path)


def trial_figure(series: Mapping, path: str | os.PathLike, *, variants: Sequence[str] | None = None,
                 phases: Sequence[Mapping] = (), onsets_us: Sequence[int] = (),
                 title: str = "") -> str:
    """One open-loop trial: F/T, raw / edge / corner counts, slip signal of each variant."""
    wins = series["windows"]
    keys = list(variants or wins)
    first = wins[keys[0]]
    t = np.asarray(first["t_s"])
    n = 3 + len(keys)
    fig, axes = plt.subplots(n, 1, figsize=(11, 1.4 * n + 1), sharex=True)
    ft = series["ft"]
    axes[0].plot(ft["t_s"], ft["ft_n"], color=_C["ft"], lw=0.8)
    axes[0].set_ylabel("F/T tang.\n(N)")
    axes[1].plot(t, first["raw"], color=_C["raw"], lw=0.6, drawstyle="steps-post")
    axes[1].set_ylabel(f"raw /\n{first['window_us'] * first['merge'] / 1000:g} ms")
    # Edge / corner counts from a variant that labelled the events (the baseline does not).
    feat = next((wins[k] for k in keys if not k.startswith("baseline")), first)
    tf = np.asarray(feat["t_s"])
    axes[2].plot(tf, feat["edge"], color=_C["edge"], lw=0.6, drawstyle="steps-post", label="edge")
    axes[2].plot(tf, feat["corner"], color=_C["corner"], lw=0.6, drawstyle="steps-post",
                 label="corner")
    axes[2].legend(loc="upper left", fontsize=7)
    axes[2].set_ylabel("features")
    for ax, key in zip(axes[3:], keys, strict=True):
        s = wins[key]
        ts = np.asarray(s["t_s"])
        ax.fill_between(ts, 0, s["slip"], step="post", color=_C["slip"], alpha=0.8)
        ax.set_ylim(-0.05, 1.15)
        ax.set_yticks([0, 1])
        ax.set_ylabel(key.replace("-", "\n", 1), fontsize=7)
    for ax in axes:
        for o in onsets_us:
            ax.axvline(o * 1e-6, color=_C["true"], lw=1.0, ls="--")
    if phases:
        _phases(axes, phases, axes[0])
    axes[-1].set_xlabel("time (s); dashed: true slip onset (simulator)")
    if title:
        fig.suptitle(title, y=0.94, fontsize=10)
    fig.align_ylabels(axes)
    return _save(fig, path)


def confusion_figure(matrices: Mapping[str, Sequence[Sequence[float]]],
                     path: str | os.PathLike, *, title: str = "") -> str:
    """Confusion matrices (percent, rows truth Slip / No-Slip, columns detected), side by side."""
    names = list(matrices)
    fig, axes = plt.subplots(1, len(names), figsize=(2.8 * len(names), 2.9), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        m = np.array([[np.nan if v is None else v for v in row] for row in matrices[name]],
                     dtype=float)
        ax.imshow(np.nan_to_num(m), vmin=0, vmax=100, cmap="Blues")
        for i in range(2):
            for j in range(2):
                v = m[i, j]
                ax.text(j, i, "-" if np.isnan(v) else f"{v:.0f} %", ha="center", va="center",
                        color="white" if (not np.isnan(v) and v > 55) else "black", fontsize=11)
        ax.set_xticks([0, 1], ["Slip", "No-Slip"])
        ax.set_yticks([0, 1], ["Slip", "No-Slip"])
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("detected")
    axes[0][0].set_ylabel("truth")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def bar_figure(groups: Sequence[str], bars: Mapping[str, Sequence[float]],
               path: str | os.PathLike, *, ylabel: str, title: str = "",
               errors: Mapping[str, Sequence[float]] | None = None) -> str:
    """Grouped bars: one group per entry of ``groups``, one bar per key of ``bars``."""
    fig, ax = plt.subplots(figsize=(max(4.5, 1.6 * len(groups) * max(1, len(bars)) / 2), 3.2))
    n = len(bars)
    width = 0.8 / max(n, 1)
    x = np.arange(len(groups))
    for k, (name, values) in enumerate(bars.items()):
        vals = np.array([np.nan if v is None else v for v in values], dtype=float)
        err = None if errors is None or name not in errors else np.asarray(errors[name], float)
        pos = x - 0.4 + width * (k + 0.5)
        ax.bar(pos, np.nan_to_num(vals), width, yerr=err, capsize=3, label=name)
        for p, v in zip(pos, vals, strict=True):
            if not np.isnan(v):
                ax.text(p, v, f"{v:.3g}", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, groups)
    ax.set_ylabel(ylabel)
    if n > 1:
        ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
