"""What the paper lets us check before a run: gain conditions (33)-(36), torque budget (37), and the
torque the desired trajectory needs under the nominal model. Library API behind ``hilctl validate``.

Model bounds (Property 3 / Assumption 1) are sampled numerically from any ``ArmModel``:
m_min <= eig M(q) <= m_max, |C(q, qd)| <= zeta_c |qd|, |F(qd)| <= zeta_fd |qd| + zeta_fs,
|G(q)| <= zeta_g. In (34) "m" is the lower bound m_min; in (A18)-(A22) it bounds h-hat from above, so
m_max is used there (the extraction dropped the overline; SPEC 3 item 12 reads it this way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilctl.control.eso import ellipsoid
from hilctl.control.model import ArmModel
from hilctl.control.params import EsoRbfParams
from hilctl.control.trajectory import Sinusoid


@dataclass(frozen=True)
class Margin:
    """One inequality: ``value`` against ``bound``; ``ok`` when it holds, ``margin`` > 0 when ok."""

    name: str
    value: float
    relation: str  # one of ">", ">=", "<="
    bound: float
    ok: bool

    @property
    def margin(self) -> float:
        return self.value - self.bound if self.relation in (">", ">=") else self.bound - self.value

    @classmethod
    def check(cls, name: str, value: float, relation: str, bound: float) -> Margin:
        ok = {">": value > bound, ">=": value >= bound, "<=": value <= bound}[relation]
        return cls(name, float(value), relation, float(bound), bool(ok))


@dataclass(frozen=True)
class ModelBounds:
    """Sampled bounds of the nominal model over joint space (see the module doc)."""

    m_min: float
    m_max: float
    zeta_c: float
    zeta_fd: float
    zeta_fs: float
    zeta_g: float


@dataclass(frozen=True)
class GainConditions:
    """Conditions (33)-(36) of Theorem 2 and Lemma 1."""

    c33_alpha: Margin
    c34_k1: Margin
    c35_k2: Margin
    c36_k2_chi_bound: Margin
    b_ov_rad_s: float  # the velocity-estimate-error bound S + |B_v| used in (36)
    b_ov_max_rad_s: float  # the largest B_ov for which (36) still holds with these gains

    @property
    def items(self) -> tuple[Margin, ...]:
        return (self.c33_alpha, self.c34_k1, self.c35_k2, self.c36_k2_chi_bound)

    @property
    def ok(self) -> bool:
        return all(m.ok for m in self.items)


@dataclass(frozen=True)
class TorqueBudget:
    """Condition (37) per joint: iota_i <= 1 - (g1_i + g2_i)/tau_N (theorem 3's torque bound)."""

    g1_nm: list[float]
    g2_nm: list[float]
    per_joint: list[Margin]

    @property
    def ok(self) -> bool:
        return all(m.ok for m in self.per_joint)


@dataclass(frozen=True)
class TrajectoryTorque:
    """Peak |tau_i| of the nominal inverse dynamics along q_d over the duration, against tau_N."""

    peak_nm: list[float]
    at_time_s: list[float]
    per_joint: list[Margin]

    @property
    def ok(self) -> bool:
        return all(m.ok for m in self.per_joint)


def model_bounds(model: ArmModel, samples: int = 2000, seed: int = 0) -> ModelBounds:
    """Bounds of M, C, F, G over random joint positions in [-pi, pi]^n (and unit velocities).

    The model is evaluated per sample (its interface), the eigenvalues and norms in one batched
    call each: every ``hilctl run`` validates, so this is start-up time.
    """
    rng = np.random.default_rng(seed)
    n = model.n
    zfs = float(np.linalg.norm(model.F(np.zeros(n))))
    draws = [(rng.uniform(-math.pi, math.pi, n), rng.normal(size=n)) for _ in range(samples)]
    qs = np.array([q for q, _ in draws])
    vs = np.array([v for _, v in draws])
    vs /= np.linalg.norm(vs, axis=1, keepdims=True)
    eig = np.linalg.eigvalsh(np.array([model.M(q) for q in qs]))
    zc = float(np.linalg.norm(np.array([model.C(q, v) for q, v in zip(qs, vs)]), 2, axis=(1, 2)).max())
    zg = float(np.linalg.norm(np.array([model.G(q) for q in qs]), axis=1).max())
    zfd = float((np.linalg.norm(np.array([model.F(v) for v in vs]), axis=1) - zfs).max())
    return ModelBounds(float(eig[:, 0].min()), float(eig[:, -1].max()), max(zc, 0.0), max(zfd, 0.0), zfs, max(zg, 0.0))


def _s_total(params: EsoRbfParams, n: int) -> float:
    """S = sqrt(S_1^2 + ... + S_n^2) of (A24), identical observers per joint."""
    return ellipsoid(params)[1] * math.sqrt(n)


def gain_conditions(params: EsoRbfParams, trajectory: Sinusoid, bounds: ModelBounds) -> GainConditions:
    """Evaluate (33)-(36) for the paper's controller with this reference and model."""
    bp = 2.0 * params.beta
    a = params.alpha / (1.0 + bp)
    k1min, k1max, k2min = min(params.K1), max(params.K1), min(params.K2)
    bv = float(np.linalg.norm(trajectory.bounds()[0]))
    b_ov = _s_total(params, trajectory.n) + bv
    return GainConditions(
        c33_alpha=Margin.check("(33) alpha > (5 + 5 beta')/4", params.alpha, ">", (5 + 5 * bp) / 4),
        c34_k1=Margin.check("(34) lambda_min(K1) > 1/(2 alpha m)", k1min, ">", 1.0 / (2 * params.alpha * bounds.m_min)),
        c35_k2=Margin.check("(35) lambda_min(K2) > 0", k2min, ">", 0.0),
        c36_k2_chi_bound=Margin.check(
            "(36) lambda_min(K2) >= lambda_max(K1)(B_ov + alpha/(1+beta')) + (1 - lambda_min(K1)) alpha",
            k2min,
            ">=",
            k1max * (b_ov + a) + (1 - k1min) * params.alpha,
        ),
        b_ov_rad_s=b_ov,
        b_ov_max_rad_s=(k2min - (1 - k1min) * params.alpha) / k1max - a,
    )


def torque_budget(params: EsoRbfParams, trajectory: Sinusoid, bounds: ModelBounds) -> TorqueBudget:
    """Evaluate (37) with g1 (A21) and g2 (A22); m_max bounds the inertia there."""
    bp = 2.0 * params.beta
    a = params.alpha / (1.0 + bp)
    S = _s_total(params, trajectory.n)
    bv_vec, ba_vec = trajectory.bounds()
    bv, ba = float(np.linalg.norm(bv_vec)), float(np.linalg.norm(ba_vec))
    m, al = bounds.m_max, params.alpha
    k2n = max(params.K2)
    inner = a * S + al * k2n + al * al + (a + al) ** 2
    g1 = [abs(k1) + m * inner for k1 in params.K1]
    zc = bounds.zeta_c
    g2v = m * ba + (zc + zc * zc / (4 * m)) * bv**2 + (m * a + bounds.zeta_fd) * bv + bounds.zeta_fs + bounds.zeta_g
    g2 = [g2v] * trajectory.n
    per = [
        Margin.check(
            f"(37) iota_{i + 1} <= 1 - (g1 + g2)/tau_N", params.iota[i], "<=", 1.0 - (g1[i] + g2[i]) / params.tau_n_nm
        )
        for i in range(trajectory.n)
    ]
    return TorqueBudget(g1, g2, per)


def trajectory_torque(
    model: ArmModel,
    trajectory: Sinusoid,
    duration_s: float,
    tau_n_nm: float,
    dt_s: float = 1e-3,
) -> TrajectoryTorque:
    """Peak |M qdd_d + C qd_d + F + G| along q_d over [0, duration_s] against tau_N, per joint."""
    if duration_s <= 0 or dt_s <= 0:
        raise ValueError("duration_s and dt_s must be > 0")
    n = trajectory.n
    peak, when = [0.0] * n, [0.0] * n
    for t in np.arange(0.0, duration_s + 0.5 * dt_s, dt_s):
        q, qd, qdd = trajectory(float(t))
        tau = model.M(q) @ qdd + model.C(q, qd) @ qd + model.F(qd) + model.G(q)
        for i in range(n):
            if abs(tau[i]) > peak[i]:
                peak[i], when[i] = abs(float(tau[i])), float(t)
    per = [Margin.check(f"peak |tau_{i + 1}| along q_d <= tau_N", peak[i], "<=", tau_n_nm) for i in range(n)]
    return TrajectoryTorque(peak, when, per)
