"""``hilctl identify``: the two-link arm's parameters from a logged run, by linear least squares.

The manipulator equation is linear in six base parameters (``TwoLinkModel.coefficients``):

    tau = Y(q, qd, qdd) theta,   theta = (a, b, c, g1, g2, viscous)

with M11 = a + 2b cos q2, M12 = c + b cos q2, M22 = c, G = (g1 cos q1 + g2 cos(q1+q2), g2 cos(q1+q2)),
F = viscous qd. Velocities and accelerations come from the logged positions through a
Savitzky-Golay filter (``scipy.signal.savgol_filter``: a cubic fitted over a centred window, so
non-causal and without phase lag); the torque goes through the same filter so both sides see the
same smoothing. The torque is what the host put on the bus (``tau_applied``: exact, where the
drive's report is quantised at 0.16 Nm): the drives latch a cycle's command at the next SYNC, so
command k acts from sample k+1 to k+2, and the torque acting at sample k is the mean of commands
k-2 and k-1.

Intervals are 95 % with a Newey-West (Bartlett, one filter window of lags) covariance: the
filtered residuals are correlated over a window, and the plain OLS covariance would be far too
narrow. The physical parameters follow: with the lengths known (the log's ``arm.model``) the masses
enter linearly, ``theta = T(l1, l2, g) (m1, m2, viscous)``, so they are a second least squares
on ``Y T``; with ``estimate_lengths`` they are the minimum-distance fit of (m1, m2, l1, l2, viscous)
to the base estimate under its covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from hilctl.analysis.profiles import stored_profile
from hilctl.control.model import TwoLinkModel, TwoLinkParams
from hilctl.recorder.reader import RunLog

BASE = ("a", "b", "c", "g1", "g2", "viscous")
BASE_UNITS = ("kg m2", "kg m2", "kg m2", "N m", "N m", "N m s")
Z95 = 1.959963984540054
#: relative interval half-width above which a parameter counts as not excited by the trajectory
EXCITATION_LIMIT = 0.10
#: the filter window, seconds, and the polynomial order it fits
DEFAULT_WINDOW_S = 0.25
#: seconds left out at the start by default: the start-up transient from q(0) to q_d, whose
#: accelerations the filter smooths most (measured: it biases m1 by +0.3 % with encoder noise)
DEFAULT_SKIP_S = 1.0
POLYORDER = 3

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class Estimate:
    name: str
    value: float
    ci95: tuple[float, float]
    unit: str

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "ci95": list(self.ci95), "unit": self.unit}

    @property
    def relative_half_width(self) -> float:
        half = (self.ci95[1] - self.ci95[0]) / 2
        return half / abs(self.value) if self.value else math.inf


def regressor(q: Arr, qd: Arr, qdd: Arr) -> Arr:
    """Y with tau[k, j] = Y[k, j, :] @ theta, theta = ``BASE`` (shape (K, 2, 6))."""
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    y = np.zeros((len(q), 2, 6))
    y[:, 0, 0] = qdd[:, 0]
    y[:, 0, 1] = c2 * (2 * qdd[:, 0] + qdd[:, 1]) - s2 * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2)
    y[:, 0, 2] = qdd[:, 1]
    y[:, 0, 3] = c1
    y[:, 0, 4] = c12
    y[:, 0, 5] = qd[:, 0]
    y[:, 1, 1] = c2 * qdd[:, 0] + s2 * qd[:, 0] ** 2
    y[:, 1, 2] = qdd[:, 0] + qdd[:, 1]
    y[:, 1, 4] = c12
    y[:, 1, 5] = qd[:, 1]
    return y


def physical_to_base(m1: float, m2: float, l1: float, l2: float, viscous: float, g: float) -> Arr:
    """theta from the physical parameters (``TwoLinkModel.coefficients``, one source of the algebra)."""
    return np.array(TwoLinkModel(TwoLinkParams(m1, m2, l1, l2, g, viscous)).coefficients)


def mass_map(l1: float, l2: float, g: float) -> Arr:
    """T with theta = T @ (m1, m2, viscous) for known lengths (I_i = m_i l_i^2 / 4 at each tip)."""
    return np.array(
        [
            [1.25 * l1**2, l1**2 + 1.25 * l2**2, 0.0],
            [0.0, l1 * l2, 0.0],
            [0.0, 1.25 * l2**2, 0.0],
            [l1 * g, l1 * g, 0.0],
            [0.0, l2 * g, 0.0],
            [0.0, 0.0, 1.0],
        ]
    )


def hac_covariance(y: Arr, resid: Arr, lags: int) -> Arr:
    """Newey-West covariance of the least-squares estimate with regressor ``y`` (K, 2, p)."""
    a = y.reshape(-1, y.shape[2])
    bread = np.linalg.inv(a.T @ a)
    score = np.einsum("kjp,kj->kp", y, resid)  # one score per sample (both joints)
    meat = score.T @ score
    for lag in range(1, min(lags, len(score) - 1) + 1):
        gamma = score[lag:].T @ score[:-lag]
        meat += (1.0 - lag / (lags + 1)) * (gamma + gamma.T)
    cov: Arr = bread @ meat @ bread
    return cov


def _estimates(names: tuple[str, ...], units: tuple[str, ...], value: Arr, cov: Arr) -> list[Estimate]:
    half = Z95 * np.sqrt(np.maximum(np.diag(cov), 0.0))
    return [Estimate(n, float(v), (float(v - h), float(v + h)), u) for n, u, v, h in zip(names, units, value, half)]


@dataclass(frozen=True)
class Samples:
    """What the fit uses: filtered states and torque, edges (half a window) cut off."""

    q: Arr
    qd: Arr
    qdd: Arr
    tau: Arr
    window: int
    period_s: float


def filtered(log: RunLog, window_s: float, span: tuple[float, float] | None = None) -> Samples:
    """Positions -> (q, qd, qdd) and the drive torque, through the Savitzky-Golay filter."""
    c = log.cycles
    if log.n_joints != 2:
        raise ValueError(f"identify fits the two-link model; the log has {log.n_joints} joints")
    if span is not None:
        t = c["t_s"] - c["t_s"][0]
        c = c[(t >= span[0]) & (t <= span[1])]
    if len(c) < 3:
        raise ValueError("the log holds too few cycles to identify anything")
    period = float(np.median(np.diff(c["t_s"])))
    window = max(2 * POLYORDER + 3, round(window_s / period) | 1)
    if len(c) < 3 * window:
        raise ValueError(f"{len(c)} cycles: identify needs at least {3 * window} (3 filter windows)")
    sent = c["tau_applied"]
    acting = np.empty_like(sent)  # the torque acting at each sample (the first two rows are cut below)
    acting[2:] = (sent[:-2] + sent[1:-1]) / 2
    acting[:2] = sent[:1]
    q = c["q"]

    def sg(x: Arr, deriv: int = 0) -> Arr:
        out: Arr = savgol_filter(x, window, POLYORDER, deriv=deriv, delta=period, axis=0)
        return out

    cut = slice(window, len(c) - window)  # the filter's edges, and the last torque without a successor
    return Samples(q[cut], sg(q, 1)[cut], sg(q, 2)[cut], sg(acting)[cut], window, period)


def _known_lengths(y: Arr, tau: Arr, l1: float, l2: float, g: float, lags: int) -> tuple[Arr, Arr]:
    yt = y @ mass_map(l1, l2, g)
    est: Arr = np.asarray(np.linalg.lstsq(yt.reshape(-1, 3), tau.reshape(-1), rcond=None)[0], dtype=np.float64)
    return est, hac_covariance(yt, tau - yt @ est, lags)


def _fitted_lengths(theta: Arr, cov: Arr, start: TwoLinkParams, g: float) -> tuple[Arr, Arr]:
    """(m1, m2, l1, l2, viscous) closest to theta in the metric of its covariance, and their covariance."""
    whiten = np.linalg.cholesky(np.linalg.inv(cov)).T
    x0 = np.array([start.m1_kg, start.m2_kg, start.l1_m, start.l2_m, start.viscous_nms])

    def resid(x: Arr) -> Arr:
        m1, m2, l1, l2, viscous = x
        out: Arr = whiten @ (physical_to_base(m1, m2, l1, l2, viscous, g) - theta)
        return out

    fit = least_squares(resid, x0, bounds=([1e-6] * 4 + [-np.inf], np.inf))
    jac = fit.jac
    return fit.x, np.linalg.pinv(jac.T @ jac)


def identify(
    log: RunLog,
    *,
    window_s: float = DEFAULT_WINDOW_S,
    estimate_lengths: bool = False,
    span: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """The identification report (JSON-ready): base and physical estimates with 95 % intervals."""
    s = filtered(log, window_s, span if span is not None else (DEFAULT_SKIP_S, math.inf))
    y = regressor(s.q, s.qd, s.qdd)
    a = y.reshape(-1, 6)
    theta: Arr = np.asarray(np.linalg.lstsq(a, s.tau.reshape(-1), rcond=None)[0], dtype=np.float64)
    resid = s.tau - y @ theta
    cov = hac_covariance(y, resid, s.window)
    base = _estimates(BASE, BASE_UNITS, theta, cov)

    profile = stored_profile(log)
    nominal = profile.arm.model if profile is not None else None
    g = nominal.g_m_s2 if nominal is not None else TwoLinkParams().g_m_s2
    start = nominal.params() if nominal is not None else TwoLinkParams()
    names: tuple[str, ...]
    units: tuple[str, ...]
    if estimate_lengths:
        x, xcov = _fitted_lengths(theta, cov, start, g)
        names, units = ("m1_kg", "m2_kg", "l1_m", "l2_m", "viscous_nms"), ("kg", "kg", "m", "m", "N m s")
    else:
        x, xcov = _known_lengths(y, s.tau, start.l1_m, start.l2_m, g, s.window)
        names, units = ("m1_kg", "m2_kg", "viscous_nms"), ("kg", "kg", "N m s")
    physical = _estimates(names, units, x, xcov)
    values = {e.name: e.value for e in physical}
    model = {
        "kind": "two-link",
        "m1_kg": values["m1_kg"],
        "m2_kg": values["m2_kg"],
        "l1_m": values.get("l1_m", start.l1_m),
        "l2_m": values.get("l2_m", start.l2_m),
        "viscous_nms": max(0.0, values["viscous_nms"]),
        "g_m_s2": g,
    }
    scaled = a / np.linalg.norm(a, axis=0).clip(1e-300)
    warnings = [
        f"{e.name} is not excited by this trajectory: its interval is +-{100 * e.relative_half_width:.0f} % "
        f"of the estimate (limit {100 * EXCITATION_LIMIT:.0f} %)"
        for e in (*base, *physical)
        if e.relative_half_width > EXCITATION_LIMIT
    ]
    report: dict[str, Any] = {
        "log": str(log.path),
        "samples": len(s.q),
        "span_s": [span[0], span[1] if math.isfinite(span[1]) else None] if span else [DEFAULT_SKIP_S, None],
        "filter": {
            "kind": "savgol",
            "window_samples": s.window,
            "window_s": s.window * s.period_s,
            "polyorder": POLYORDER,
            "causal": False,
        },
        "lengths": "estimated" if estimate_lengths else "known (the log's arm.model)",
        "condition_number": float(np.linalg.cond(a)),
        "condition_number_scaled": float(np.linalg.cond(scaled)),
        "residual_rms_nm": np.sqrt(np.mean(resid**2, axis=0)).tolist(),
        "base": {e.name: e.to_dict() for e in base},
        "physical": {e.name: e.to_dict() for e in physical},
        "model": model,
        "warnings": warnings,
    }
    truth = _truth(profile)
    if truth is not None:
        report["truth"] = truth
        report["error_pct"] = {
            k: 100 * (v["value"] - truth[k]) / truth[k]
            for k, v in (*report["base"].items(), *report["physical"].items())
            if truth.get(k)
        }
    return report


def _truth(profile: Any) -> dict[str, float] | None:
    """The simulated plant's parameters when the log's profile is a simulation."""
    if profile is None or profile.sim is None:
        return None
    p = profile.sim.plant_params(profile.arm.model)
    base = dict(zip(BASE, TwoLinkModel(p).coefficients))
    return {**base, "m1_kg": p.m1_kg, "m2_kg": p.m2_kg, "l1_m": p.l1_m, "l2_m": p.l2_m, "viscous_nms": p.viscous_nms}


def model_yaml(report: dict[str, Any]) -> str:
    """The ``arm.model`` section of a profile, as YAML, with where it came from."""
    body = yaml.safe_dump({"arm": {"model": report["model"]}}, sort_keys=False)
    return f"# identified by hilctl identify from {report['log']} ({report['lengths']} lengths)\n{body}"


def format_report(report: dict[str, Any]) -> list[str]:
    """The human-readable table."""
    f = report["filter"]
    lines = [
        f"log        {report['log']}",
        f"samples    {report['samples']}  (Savitzky-Golay, order {f['polyorder']}, window {f['window_s']:.3g} s, "
        "non-causal)",
        f"regressor  condition number {report['condition_number']:.3g} "
        f"(columns scaled: {report['condition_number_scaled']:.3g})",
        "residual   " + " / ".join(f"{r:.3g}" for r in report["residual_rms_nm"]) + " N m RMS",
        "",
        f"{'parameter':<12} {'estimate':>11}  {'95 % interval':<25} unit",
    ]
    truth = report.get("truth", {})
    for group in ("base", "physical"):
        for name, e in report[group].items():
            lo, hi = e["ci95"]
            line = f"{name:<12} {e['value']:>11.5g}  [{lo:.5g}, {hi:.5g}]".ljust(52) + e["unit"]
            if name in truth:
                line += f"   (plant {truth[name]:.5g}, {report['error_pct'][name]:+.2f} %)"
            lines.append(line)
        lines.append("")
    lines += [f"warning: {w}" for w in report["warnings"]]
    return lines
