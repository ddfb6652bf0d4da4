"""The paper's figures regenerated as overlays across controllers (or across readings), as PNG.

A figure is named after the paper's figure number(s) it redraws (``fig02_error.png``,
``fig09-10_error.png``); a figure the paper does not have is named after its case
(``masses-only_error.png``). One panel per joint, the joint's name on its axis.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from hilctl.campaign.cases import FigureSpec, Quantity
from hilctl.campaign.series import Arr, Series

#: a torque limit this high means "no saturation" (cases.yaml's no-saturation preset): not drawn
NO_SATURATION_NM = 327.0

_DPI = 110
_YLABEL: dict[Quantity, str] = {
    "error": "e (rad)",
    "torque": "tau commanded (Nm)",
    "nn_norm": "||W||_F",
    "velocity_error": "x2-hat - qdot (rad/s)",
}


def figure_name(case: str, spec: FigureSpec) -> str:
    if spec.number is None:
        return f"{case}_{spec.quantity}.png"
    number = "-".join(f"{int(n):02d}" for n in spec.number.split("-"))
    return f"fig{number}_{spec.quantity}.png"


def _values(s: Series, quantity: Quantity) -> Arr:
    if quantity == "error":
        return s.e_rad
    if quantity == "torque":
        return s.tau_cmd_nm
    if quantity == "velocity_error":
        return s.velocity_error_rad_s
    return s.nn_norm[:, None]


def overlay(
    path: Path, title: str, quantity: Quantity, curves: Sequence[tuple[str, Series]], joints: Sequence[str]
) -> Path:
    """One panel per joint (one for ||W||), every curve on each; torque panels show the limit if finite."""
    panels = 1 if quantity == "nn_norm" else len(joints)
    fig = Figure(figsize=(8.0, 2.6 * panels + 0.6))
    axes = fig.subplots(panels, 1, sharex=True, squeeze=False)[:, 0]
    for label, s in curves:
        y = _values(s, quantity)
        for i, ax in enumerate(axes):
            ax.plot(s.t_s, y[:, i], lw=1.0, label=label)
    for i, ax in enumerate(axes):
        name = "all joints" if quantity == "nn_norm" else joints[i]
        ax.set_ylabel(f"{name}: {_YLABEL[quantity]}")
        ax.grid(True, alpha=0.3)
        if quantity == "error":
            ax.set_yscale("symlog", linthresh=1e-3)
        if quantity == "torque":
            for lim in {s.torque_limit_nm[i] for _, s in curves if s.torque_limit_nm[i] < NO_SATURATION_NM}:
                ax.axhline(lim, color="k", lw=0.6, ls=":")
                ax.axhline(-lim, color="k", lw=0.6, ls=":")
    axes[0].set_title(title, fontsize=10)
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    return path


def heatmap(path: Path, rows: Sequence[Mapping[str, Any]], x: str, y: str, metric: str, title: str) -> Path:
    """``metric`` over two parameters: the mean over rows (seeds, other parameters) of each cell."""
    xs = sorted({r.get(x) for r in rows}, key=_order)
    ys = sorted({r.get(y) for r in rows}, key=_order)
    grid = np.full((len(ys), len(xs)), np.nan)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            vals = [r[metric] for r in rows if r.get(x) == xv and r.get(y) == yv and r.get(metric) is not None]
            if vals:
                grid[j, i] = float(np.mean(vals))
    fig = Figure(figsize=(1.6 * len(xs) + 2.6, 1.0 * len(ys) + 1.8))
    ax = fig.subplots()
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label=metric)
    for j in range(len(ys)):
        for i in range(len(xs)):
            if np.isfinite(grid[j, i]):
                ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(len(xs)), [str(v) for v in xs])
    ax.set_yticks(range(len(ys)), [str(v) for v in ys])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"{title}: {metric} (mean over seeds)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    return path


def _order(v: Any) -> tuple[int, float, str]:
    """Numbers first, in value order; then anything else by its text."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (0, float(v), "")
    return (1, 0.0, str(v))
