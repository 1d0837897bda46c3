"""The control-surface figure of a two-input fuzzy controller: the surface ``force(edge,
corner)`` beside the membership functions of its inputs and output.

For the paper's controller the output panel also shades the force range the centroid can
reach (Gaussian sets cut off at 0 and 100 % keep it away from both ends).
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from evslip.control.engine import FuzzyController, Variable  # noqa: E402
from evslip.errors import ControlError  # noqa: E402
from evslip.io.atomic import atomic_path  # noqa: E402


def _memberships(ax, var: Variable, title: str) -> None:
    x = var.universe
    for fs in var.sets:
        y = fs.mf.sample(x)
        ax.plot(x, y, lw=1.6, label=fs.name)
        peak = x[int(np.argmax(y))]
        ax.annotate(fs.name, (peak, 1.0), xytext=(0, 3), textcoords="offset points",
                    ha="center", va="bottom", fontsize=8)
    ax.set_xlim(var.low, var.high)
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("membership")
    unit = f" ({var.unit})" if var.unit else ""
    ax.set_xlabel(f"{var.name}{unit}")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)


def plot_control_surface(controller: FuzzyController,
                         path: str | os.PathLike[str] | None = None, *, n: int = 61,
                         title: str | None = None):
    """Draw the control surface and the membership functions; save to ``path`` if given.

    Parameters
    ----------
    controller:
        A two-input controller (e.g. :func:`evslip.control.make_paper_controller`).
    path:
        Output image file (format from the extension, e.g. ``.png``, ``.pdf``, ``.svg``).
    n:
        Grid points per input axis of the surface.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if len(controller.input_names) != 2:
        raise ControlError("a control surface needs a controller with exactly 2 inputs")
    X, Y, Z = controller.surface(n)
    a, b = controller.spec.inputs
    out = controller.spec.output

    fig = plt.figure(figsize=(13, 6.5))
    grid = fig.add_gridspec(3, 2, width_ratios=(1.45, 1.0), hspace=0.75, wspace=0.18)
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    Zm = np.ma.masked_invalid(Z)
    surf = ax3.plot_surface(X, Y, Zm, cmap="viridis", vmin=out.low, vmax=out.high,
                            rstride=1, cstride=1, linewidth=0, antialiased=True)
    ax3.set_xlabel(f"{a.name} count is_e" if a.name == "edge" else a.name)
    ax3.set_ylabel(f"{b.name} count is_c" if b.name == "corner" else b.name)
    ax3.set_zlabel(f"{out.name} ({out.unit})" if out.unit else out.name)
    ax3.set_zlim(out.low, out.high)
    ax3.view_init(elev=28, azim=-130)
    fig.colorbar(surf, ax=ax3, shrink=0.6, pad=0.1, label=f"{out.name} ({out.unit})")
    name = controller.spec.name or "fuzzy"
    ax3.set_title(title or f"{name} controller: control surface "
                  f"({controller.spec.defuzzification})", fontsize=11)
    if np.isnan(Z).any():
        ax3.text2D(0.02, 0.02, "gaps: no rule fires (no command)", transform=ax3.transAxes,
                   fontsize=8)

    _memberships(fig.add_subplot(grid[0, 1]), a, f"input {a.name}")
    _memberships(fig.add_subplot(grid[1, 1]), b, f"input {b.name}")
    ax_out = fig.add_subplot(grid[2, 1])
    _memberships(ax_out, out, f"output {out.name}")
    finite = Z[np.isfinite(Z)]
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        ax_out.axvspan(lo, hi, color="0.85", zorder=0)
        ax_out.text(0.5 * (lo + hi), 0.5, f"reached: {lo:.2f} - {hi:.2f} {out.unit}",
                    ha="center", va="center", fontsize=8,
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8})
    if path is not None:
        try:
            with atomic_path(path) as part:  # checked, written aside, renamed when complete
                fig.savefig(part, dpi=110, bbox_inches="tight")
        finally:
            plt.close(fig)
    return fig
