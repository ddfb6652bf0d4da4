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
from hilctl.campaign.sweep_spec import BandSpec

#: a torque limit this high means "no saturation" (cases.yaml's no-saturation preset): not drawn
NO_SATURATION_NM = 327.0

_DPI = 110
_YLABEL: dict[Quantity, str] = {
    "error": "e (rad)",
    "torque": "tau (Nm): commanded -, applied --",
    "nn_norm": "||W||_F",
    "velocity_error": "x2-hat - qdot (rad/s)",
    "cost": "J(t) (rad)",
}
#: the transient the torque figures show on an axis of their own (the paper's Figs. 4 and 7)
TRANSIENT_S = 0.5
Curve = tuple[str, Sequence[Series]]  # legend, one series per seed


def figure_name(case: str, spec: FigureSpec) -> str:
    if spec.number is None:
        return f"{case}_{spec.quantity}.png"
    number = "-".join(f"{int(n):02d}" for n in spec.number.split("-"))
    return f"fig{number}_{spec.quantity}.png"


def _values(s: Series, quantity: Quantity, applied: bool = False) -> Arr:
    if quantity == "error":
        return s.e_rad
    if quantity == "torque":
        return s.tau_applied_nm if applied else s.tau_cmd_nm
    if quantity == "velocity_error":
        return s.velocity_error_rad_s
    if quantity == "cost":
        cost: Arr = np.sqrt(0.5 * np.sum(s.e_rad**2, axis=1))[:, None]
        return cost
    return s.nn_norm[:, None]


def _band(runs: Sequence[Series], quantity: Quantity, applied: bool = False) -> tuple[Arr, Arr, Arr | None]:
    """(t, mean over seeds, (lo, hi) of the 95 % spread over seeds or None for one seed)."""
    rows = min(len(s.t_s) for s in runs)
    stack = np.stack([_values(s, quantity, applied)[:rows] for s in runs])
    mean = stack.mean(axis=0)
    if len(runs) < 2:
        return runs[0].t_s[:rows], mean, None
    sd = stack.std(axis=0, ddof=1)
    return runs[0].t_s[:rows], mean, np.stack([mean - 1.96 * sd, mean + 1.96 * sd])


def overlay(path: Path, title: str, quantity: Quantity, curves: Sequence[Curve], joints: Sequence[str]) -> Path:
    """One row per joint (one for ||W|| and J), every curve on each, the spread over seeds as a band.

    Torque figures have two columns, the first 0.5 s on its own axis beside the whole run, with the
    applied torque (dashed) beside the commanded and the limit (dotted) where it is finite.
    """
    panels = 1 if quantity in ("nn_norm", "cost") else len(joints)
    cols = 2 if quantity == "torque" else 1
    fig = Figure(figsize=(8.0 if cols == 1 else 11.0, 2.6 * panels + 0.6))
    axes = fig.subplots(panels, cols, squeeze=False)
    for k, (label, runs) in enumerate(curves):
        if not runs:
            continue
        colour = f"C{k % 10}"
        t, mean, band = _band(runs, quantity)
        applied = _band(runs, quantity, applied=True) if quantity == "torque" else None
        for i in range(panels):
            for c in range(cols):
                ax = axes[i, c]
                sel = t < TRANSIENT_S if cols == 2 and c == 0 else slice(None)
                ax.plot(t[sel], mean[sel, i], lw=1.0, color=colour, label=label if (i, c) == (0, cols - 1) else None)
                if band is not None:
                    ax.fill_between(t[sel], band[0][sel, i], band[1][sel, i], color=colour, alpha=0.25, lw=0)
                if applied is not None:
                    ax.plot(applied[0][sel], applied[1][sel, i], lw=0.8, ls="--", color=colour)
    for i in range(panels):
        name = "all joints" if quantity in ("nn_norm", "cost") else joints[i]
        for c in range(cols):
            ax = axes[i, c]
            ax.grid(True, alpha=0.3)
            if c == 0:
                ax.set_ylabel(f"{name}: {_YLABEL[quantity]}", fontsize=8)
            if quantity in ("error", "cost"):
                ax.set_yscale("symlog", linthresh=1e-3)
            if quantity == "torque":
                for lim in {s.torque_limit_nm[i] for _, runs in curves for s in runs[:1]}:
                    if lim < NO_SATURATION_NM:
                        ax.axhline(lim, color="k", lw=0.6, ls=":")
                        ax.axhline(-lim, color="k", lw=0.6, ls=":")
    if cols == 2:
        axes[0, 0].set_title(f"transient, 0-{TRANSIENT_S:g} s", fontsize=9)
        axes[0, 1].set_title(title, fontsize=10)
    else:
        axes[0, 0].set_title(title, fontsize=10)
    axes[0, cols - 1].legend(fontsize=7, loc="best")
    for c in range(cols):
        axes[-1, c].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    return path


def readings_figure(path: Path, quantity: Quantity, curves: Sequence[Curve], joints: Sequence[str]) -> Path:
    """One run in each reading, overlaid (sampled vs zero-order hold vs continuous)."""
    return overlay(path, "sampled vs zero-order hold vs continuous", quantity, curves, joints)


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


def interval_plot(path: Path, rows: Sequence[Mapping[str, Any]], band: BandSpec, metric: str, title: str) -> Path:
    """``metric`` against ``band.x`` per group: mean and 95 % interval (1.96 sd / sqrt n) per x bin."""
    fig = Figure(figsize=(8.0, 4.2))
    ax = fig.subplots()
    usable = [r for r in rows if r.get(metric) is not None and isinstance(r.get(band.x), (int, float))]
    xs = np.array([float(r[band.x]) for r in usable]) if usable else np.zeros(0)
    edges = np.linspace(xs.min(), xs.max(), band.bins + 1) if len(xs) else np.zeros(2)
    groups = sorted({str(r.get(band.group)) if band.group else "" for r in usable})
    for k, g in enumerate(groups):
        mine = [r for r in usable if not band.group or str(r.get(band.group)) == g]
        x = np.array([float(r[band.x]) for r in mine])
        y = np.array([float(r[metric]) for r in mine])
        which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, band.bins - 1)
        centres, means, halves = [], [], []
        for b in range(band.bins):
            vals = y[which == b]
            if len(vals):
                centres.append(0.5 * (edges[b] + edges[b + 1]))
                means.append(float(vals.mean()))
                halves.append(1.96 * float(vals.std(ddof=1)) / np.sqrt(len(vals)) if len(vals) > 1 else 0.0)
        colour = f"C{k % 10}"
        ax.scatter(x, y, s=8, color=colour, alpha=0.35)
        ax.errorbar(centres, means, yerr=halves, color=colour, capsize=3, lw=1.2, label=g or metric)
    ax.set_xlabel(band.x)
    ax.set_ylabel(f"{metric} (mean, 95 % interval per bin)")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{title}: {metric} against {band.x}", fontsize=9)
    if groups:
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    return path


def _order(v: Any) -> tuple[int, float, str]:
    """Numbers first, in value order; then anything else by its text."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (0, float(v), "")
    return (1, 0.0, str(v))
