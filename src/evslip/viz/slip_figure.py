"""The slip-detection figure, laid out like the paper's Fig. "Baseline vs Feature based approach".

Stacked panels sharing the time axis (seconds from the first event): the F/T tangential load with
its noise band and onsets (when the input had an F/T series), then the raw, edge and corner counts
per window with their noise threshold ``Th`` (slip turns off below it) and biased threshold
``Th (1 + S_bias)`` (slip turns on at it), then the slip signal. The sampling interval is shaded
grey and the slip episodes yellow in every panel (the paper's "yellow region").
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from evslip.detection.pipeline import DetectionResult  # noqa: E402
from evslip.io.atomic import atomic_path  # noqa: E402

_COLORS = {"raw": "#444444", "edge": "#1f77b4", "corner": "#d62728", "ft": "#2ca02c",
           "slip": "#9467bd"}
_EPISODE = "#ffd92f"
_SAMPLING = "#bbbbbb"


def _shade(ax, result: DetectionResult, t0: int) -> None:
    s0, s1 = result.sampling_us
    ax.axvspan((s0 - t0) * 1e-6, (s1 - t0) * 1e-6, color=_SAMPLING, alpha=0.35, lw=0)
    for ep in result.episodes:
        ax.axvspan((ep.start_us - t0) * 1e-6, (ep.end_us - t0) * 1e-6, color=_EPISODE,
                   alpha=0.45, lw=0)


def _steps(values: np.ndarray, result: DetectionResult, t0: int):
    """Step-plot coordinates: each window's value held over ``[start, start + step)``."""
    w = result.windows
    x = (np.append(w.start_us, w.start_us[-1] + w.step_us) - t0) * 1e-6
    return x, np.append(values, values[-1])


def plot_detection(result: DetectionResult, path: str | os.PathLike[str] | None = None, *,
                   title: str | None = None, dpi: int = 150):
    """Draw ``result``; save to ``path`` (PNG/PDF/SVG by extension) when given.

    Returns the matplotlib Figure (closed after saving when ``path`` is given).
    """
    t0 = result.origin_us
    channels = ["raw"]
    if result.detector is not None:  # edge and corner counts exist (labels need not be kept)
        channels += ["edge", "corner"]
    has_ft = result.force is not None and result.force.t_us.size > 0
    n_panels = len(channels) + 1 + int(has_ft)
    heights = ([1.2] if has_ft else []) + [1.0] * len(channels) + [0.6]
    fig, axes = plt.subplots(n_panels, 1, sharex=True, figsize=(10.0, 1.55 * n_panels + 0.9),
                             gridspec_kw={"height_ratios": heights})
    axes = np.atleast_1d(axes)
    ax_iter = iter(axes)
    th = result.thresholds

    if has_ft:
        ax = next(ax_iter)
        f = result.force
        ax.plot((f.t_us - t0) * 1e-6, f.tangential_n, color=_COLORS["ft"], lw=0.9,
                label="tangential load")
        ax.axhspan(f.reference_n - f.band_n, f.reference_n + f.band_n, color=_COLORS["ft"],
                   alpha=0.15, lw=0, label=f"noise band \u00b1{f.band_n:.3g} N")
        for i, onset in enumerate(f.onsets_us):
            ax.axvline((onset - t0) * 1e-6, color="k", ls="--", lw=0.9,
                       label="F/T onset" if i == 0 else None)
        ax.set_ylabel("F/T tangential\nload (N)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)
        _shade(ax, result, t0)

    for name in channels:
        ax = next(ax_iter)
        values = getattr(result.windows, name)
        if len(values):
            ax.plot(*_steps(values, result, t0), drawstyle="steps-post", color=_COLORS[name],
                    lw=0.8)
        ax.axhline(th.off(name), color="k", ls=":", lw=0.9, label=f"Th = {th.off(name):g}")
        ax.axhline(th.on(name), color="k", ls="--", lw=0.9,
                   label=f"Th(1+S) = {th.on(name):.4g}")
        ax.set_ylabel(f"{name}\nevents/window")
        ax.set_ylim(bottom=0)
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)
        _shade(ax, result, t0)

    ax = next(ax_iter)
    slip = result.decisions.slip.astype(float)
    if slip.size:
        ax.plot(*_steps(slip, result, t0), drawstyle="steps-post", color=_COLORS["slip"], lw=1.0)
    for ep in result.episodes:
        ax.plot((ep.start_us - t0) * 1e-6, 1.0, marker="v", color="k", ms=4)
    ax.set_ylim(-0.15, 1.35)
    ax.set_yticks([0, 1], ["no slip", "slip"])
    ax.set_ylabel(f"{result.approach}\nslip signal")
    ax.set_xlabel("time from first event (s)")
    _shade(ax, result, t0)

    where = result.metadata.get("path")
    if where and os.path.isfile(str(where)):  # "sequence/events.txt" says more than "events.txt"
        where = os.path.join(os.path.basename(os.path.dirname(os.path.abspath(str(where)))),
                             os.path.basename(str(where)))
    head = title or (f"{where}: " if where else "") + \
        f"{result.approach} approach" + (f" ({result.detector})" if result.detector else "")
    fig.suptitle(f"{head}  -  window {result.window_us} us, S_bias {th.sbias:g}, "
                 f"{len(result.episodes)} episode(s); grey: sampling, yellow: slip",
                 fontsize=9)
    end_s = (result.windows.start_us[-1] + result.window_us - t0) * 1e-6 if len(result.windows) \
        else 1e-6
    axes[-1].set_xlim(0.0, end_s)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.align_ylabels(axes)
    if path is not None:
        try:
            with atomic_path(path) as part:  # checked, written aside, renamed when complete
                fig.savefig(part, dpi=dpi)
        finally:
            plt.close(fig)
    return fig
