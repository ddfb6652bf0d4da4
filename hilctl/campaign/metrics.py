"""Windowed metrics of a run (issue 10): the numbers the claims are checked against.

Windows follow the paper's phases: the transient (0-0.5 s), convergence (0.5-2 s), steady tracking
(2-10 s, 10-15 s) and, in the non-ideal case, the disturbance from 15 s on (15-30 s); "all" is the
whole run. A window the run does not reach is left out. Per-joint values are lists.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hilctl.campaign.series import Arr, Series

WINDOWS_S: tuple[tuple[float, float], ...] = ((0.0, 0.5), (0.5, 2.0), (2.0, 10.0), (10.0, 15.0), (15.0, 30.0))
AT_LIMIT_FRACTION = 1.0 - 1e-3  # |tau_applied| within 0.1 % of the limit counts as "at the limit"
#: "reaches a small error": |e| inside this band (rad) from the settling time on
SETTLE_BAND_RAD = 0.05
#: a "switch between +limit and -limit": the applied torque goes from above this share of the
#: limit to below minus it (or back)
SWITCH_FRACTION = 0.9
#: "settles": drift over this last share of the run
DRIFT_TAIL = 0.2


def window_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}"


def _rows_max(x: Arr) -> list[float | None]:
    return [float(v) for v in np.nanmax(np.abs(x), axis=0)] if len(x) else [None] * x.shape[1]


def _rows_rms(x: Arr) -> list[float | None]:
    if not len(x) or not np.isfinite(x).any():
        return [None] * x.shape[1]
    return [float(v) for v in np.sqrt(np.nanmean(x**2, axis=0))]


def _window(s: Series, sel: NDArray[np.bool_], period_s: float) -> dict[str, Any]:
    e = s.e_rad[sel]
    tau_a = s.tau_applied_nm[sel]
    tau_c = s.tau_cmd_nm[sel]
    nn = s.nn_norm[sel]
    cost = np.sqrt(0.5 * np.sum(e**2, axis=1))  # the paper's J(t)
    at_limit = np.abs(tau_a) >= np.asarray(s.torque_limit_nm) * AT_LIMIT_FRACTION
    slew = np.diff(tau_c, axis=0) / period_s if len(tau_c) > 1 else np.zeros((0, s.n_joints))
    return {
        "max_abs_error_rad": _rows_max(e),
        "mean_cost_J_rad": float(cost.mean()) if len(cost) else None,
        "max_abs_torque_cmd_nm": _rows_max(tau_c),
        "max_abs_torque_applied_nm": _rows_max(tau_a),
        "time_at_limit_s": [float(v) * period_s for v in at_limit.sum(axis=0)],
        "fraction_at_limit": [float(v) for v in at_limit.mean(axis=0)] if len(tau_a) else [None] * s.n_joints,
        "velocity_error_rms_rad_s": _rows_rms(s.velocity_error_rad_s[sel]),
        "torque_slew_rms_nm_s": _rows_rms(slew),
        "nn_norm_max": float(np.nanmax(nn)) if len(nn) else None,
        "nn_norm_end": float(nn[-1]) if len(nn) else None,
        "chi_norm_max": float(np.nanmax(np.linalg.norm(s.chi[sel], axis=1))) if len(e) else None,
        "settle_time_s": _settle_times(s.t_s[sel], e),
        "limit_switches_per_s": _switch_rates(s.t_s[sel], tau_a, s.torque_limit_nm),
        "overshoot_rad": _overshoots(e),
    }


def _settle_times(t: Arr, e: Arr) -> list[float | None]:
    """Per joint: the first time from which |e| stays inside SETTLE_BAND_RAD (the window's last
    sample when it is still outside there: "not by then")."""
    out: list[float | None] = []
    for j in range(e.shape[1]):
        outside = np.flatnonzero(~(np.abs(e[:, j]) <= SETTLE_BAND_RAD))
        if not len(outside):
            out.append(float(t[0]) if len(t) else None)
        else:
            out.append(float(t[min(outside[-1] + 1, len(t) - 1)]))
    return out


def _switch_rates(t: Arr, tau: Arr, limits: tuple[float, ...]) -> list[float | None]:
    """Per joint: switches per second between +-SWITCH_FRACTION * its limit (the bang-bang of Fig. 7)."""
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    out: list[float | None] = []
    for j in range(tau.shape[1]):
        limit = limits[j]
        if not np.isfinite(limit) or span <= 0.0:
            out.append(None)
            continue
        side = np.where(tau[:, j] >= SWITCH_FRACTION * limit, 1, np.where(tau[:, j] <= -SWITCH_FRACTION * limit, -1, 0))
        extremes = side[side != 0]
        out.append(float(np.count_nonzero(np.diff(extremes))) / span)
    return out


def _overshoots(e: Arr) -> list[float | None]:
    """Per joint: the largest |e| after the error first crosses zero (0 when it never does)."""
    out: list[float | None] = []
    for j in range(e.shape[1]):
        x = e[:, j]
        x = x[np.isfinite(x)]
        if not len(x):
            out.append(None)
            continue
        crossed = np.flatnonzero(np.sign(x) != np.sign(x[0]))
        out.append(float(np.abs(x[crossed[0] :]).max()) if len(crossed) else 0.0)
    return out


def windowed(s: Series) -> dict[str, dict[str, Any]]:
    """``{window: {metric: value}}`` for every window the run reaches, plus ``all``."""
    if len(s.t_s) < 2:
        return {}
    period = float(np.median(np.diff(s.t_s)))
    end = float(s.t_s[-1]) + period
    out: dict[str, dict[str, Any]] = {}
    for lo, hi in WINDOWS_S:
        if lo >= end - 1e-9:
            continue
        out[window_label(lo, hi)] = _window(s, (s.t_s >= lo - 1e-9) & (s.t_s < hi - 1e-9), period)
    whole = _window(s, np.ones(len(s.t_s), dtype=bool), period)
    whole["nn_norm_drift"] = _nn_drift(s.nn_norm, s.t_s)
    out["all"] = whole
    return out


def _nn_drift(nn: Arr, t: Arr) -> float | None:
    """How far ||W|| still moves over the run's last DRIFT_TAIL, relative to its end value: ~0 when settled."""
    if not len(nn):
        return None
    end = float(abs(nn[-1]))
    if end <= 0.0:
        return 0.0
    tail = nn[t >= t[-1] * (1.0 - DRIFT_TAIL)]
    peak = end
    return float((np.nanmax(tail) - np.nanmin(tail)) / peak)
