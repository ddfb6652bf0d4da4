"""Stand-in for the paper's reference 38 (not found): a standard robust adaptive law (SPEC section 4).

Slotine-Li adaptation of the 2-link dynamic parameters plus PD, an adaptive robust term
beta-hat * tanh(s/Kr) (effectively sign(s): the bang-bang torque of the paper's Fig. 7) and an
integral z-hat. Velocity comes from the same fal-ESO as the paper's controller (fair comparison,
flagged) or from the Kalman filter. With e = q - q_d, Lambda = Kp/Kd, s = edot + Lambda e:

    tau = Y(q, qdot, qdot_r, qddot_r) theta-hat + F(qdot) - Kp e - Kd edot - beta-hat tanh(s/Kr) - z-hat
    theta-hat' = -Gamma_q Y^T s,   beta-hat' = K_beta s^T tanh(s/Kr),   z-hat' = Gamma_z s

The law's math (``sliding``, ``robust_torque``, ``robust_rates``) is ``@jitable``: the compiled
core runs these same functions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hilctl.control.base import Controller, ControlTelemetry, Vec
from hilctl.control.eso import FalEso, eso_rates, observer_input
from hilctl.control.eso_rbf import RK4_B, RK4_C, cycle_substeps
from hilctl.control.jitable import Floats, MutFloats, jitable, offsets
from hilctl.control.kalman import KalmanFrontEnd
from hilctl.control.model import ArmModel, TwoLinkModel
from hilctl.control.params import KalmanParams, RobustAdaptiveParams
from hilctl.control.registry import ControllerKind, register
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError

#: the RK4 state y = [x1 (2), x2 (2), x3 (2), theta-hat (5), beta-hat, z-hat (2)]: each block's first slot
Y_X1, Y_X2, Y_X3, Y_TH, Y_BETA, Y_Z, Y_LEN = offsets(2, 2, 2, 5, 1, 2)

Row5 = tuple[float, float, float, float, float]


class RobustGains(NamedTuple):
    """The law's gains in the order its ``@jitable`` functions unpack them."""

    lam: float  # Lambda = Kp / Kd
    kp: float
    kd: float
    kr: float
    k_beta: float
    gamma_q: float
    gamma_z: float


@jitable
def regressor(q: Floats, qd: Floats, vr: Floats, ar: Floats) -> tuple[Row5, Row5]:
    """Y with M(q) ar + C(q, qd) vr + G(q) = Y theta, theta = [p1..p5] of SPEC 4."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    c12 = math.cos(q[0] + q[1])
    return (
        (ar[0], ar[1], (2 * ar[0] + ar[1]) * c2 - s2 * (qd[1] * vr[0] + (qd[0] + qd[1]) * vr[1]), math.cos(q[0]), c12),
        (0.0, ar[0] + ar[1], ar[0] * c2 + s2 * qd[0] * vr[0], 0.0, c12),
    )


@jitable
def sliding(
    gains: Floats, qf: Floats, v: Floats, qd: Floats, vd: Floats, ad: Floats
) -> tuple[tuple[float, float], tuple[Row5, Row5]]:
    """s = edot + Lambda e and the regressor Y at q_r' = qdot_d - Lambda e (reference held)."""
    lam, _kp, _kd, _kr, _kb, _gq, _gz = gains
    e0, e1 = qf[0] - qd[0], qf[1] - qd[1]
    ed0, ed1 = v[0] - vd[0], v[1] - vd[1]
    vr = (vd[0] - lam * e0, vd[1] - lam * e1)
    ar = (ad[0] - lam * ed0, ad[1] - lam * ed1)
    return (ed0 + lam * e0, ed1 + lam * e1), regressor(qf, v, vr, ar)


@jitable
def robust_torque(
    Yi: Floats, theta: Floats, f: float, e: float, ed: float, s: float, z: float, gains: Floats, beta: float
) -> float:
    """Joint i's tau = (Y theta-hat)_i + F_i - Kp e_i - Kd edot_i - beta-hat tanh(s_i/Kr) - z-hat_i."""
    _lam, kp, kd, kr, _kb, _gq, _gz = gains
    y0, y1, y2, y3, y4 = Yi
    t0, t1, t2, t3, t4 = theta
    return ((((y0 * t0 + y1 * t1) + y2 * t2) + y3 * t3) + y4 * t4) + f - kp * e - kd * ed - beta * math.tanh(s / kr) - z


@jitable
def robust_rates(
    k: Floats,
    gains: Floats,
    veso: float,
    qf: Floats,
    u: Floats,
    kv: Floats,
    qd: Floats,
    vd: Floats,
    ad: Floats,
    y: Floats,
    out: MutFloats,
) -> None:
    """y' into ``out``: the fal-ESO (eq. 13, 16) per joint, then the adaptation laws above.

    The velocity is the observer's x2 (``veso``) or the Kalman filter's ``kv``; ``k`` holds the
    observer's constants, ``gains`` (Lambda, Kp, Kd, Kr, K_beta, Gamma_q, Gamma_z).
    """
    for i in range(2):
        out[Y_X1 + i], out[Y_X2 + i], out[Y_X3 + i] = eso_rates(k, y[Y_X1 + i], y[Y_X2 + i], y[Y_X3 + i], qf[i], u[i])
    v = (y[Y_X2], y[Y_X2 + 1]) if veso else (kv[0], kv[1])
    _lam, _kp, _kd, kr, k_beta, gamma_q, gamma_z = gains
    (s0, s1), ((y00, y01, y02, y03, y04), (y10, y11, y12, y13, y14)) = sliding(gains, qf, v, qd, vd, ad)
    out[Y_TH], out[Y_TH + 1] = -gamma_q * (y00 * s0 + y10 * s1), -gamma_q * (y01 * s0 + y11 * s1)
    out[Y_TH + 2], out[Y_TH + 3] = -gamma_q * (y02 * s0 + y12 * s1), -gamma_q * (y03 * s0 + y13 * s1)
    out[Y_TH + 4] = -gamma_q * (y04 * s0 + y14 * s1)
    out[Y_BETA] = k_beta * (s0 * math.tanh(s0 / kr) + s1 * math.tanh(s1 / kr))
    out[Y_Z], out[Y_Z + 1] = gamma_z * s0, gamma_z * s1


def nominal_theta(model: TwoLinkModel) -> list[float]:
    """theta of the nominal model, the adaptation's starting point."""
    p = model.params
    return [
        p.m1_kg * p.l1_m**2 + p.m2_kg * (p.l1_m**2 + p.l2_m**2) + p.i1 + p.i2,
        p.m2_kg * p.l2_m**2 + p.i2,
        p.m2_kg * p.l1_m * p.l2_m,
        (p.m1_kg + p.m2_kg) * p.l1_m * p.g_m_s2,
        p.m2_kg * p.l2_m * p.g_m_s2,
    ]


def robust_gains(p: RobustAdaptiveParams) -> RobustGains:
    """The law's gains, Lambda = Kp / Kd with them."""
    return RobustGains(p.kp / p.kd, p.kp, p.kd, p.kr, p.k_beta, p.gamma_q, p.gamma_z)


def check_inputs(
    params: RobustAdaptiveParams, model: ArmModel, trajectory: Sinusoid, kalman: KalmanParams
) -> TwoLinkModel:
    """The model as a 2-link one, after checking the reference and the filter the law needs."""
    if not isinstance(model, TwoLinkModel):
        raise TypeError("the robust-adaptive stand-in needs the 2-link regressor (a TwoLinkModel)")
    if trajectory.n != 2:
        raise ValueError(f"trajectory has {trajectory.n} joints, the 2-link model 2")
    if params.velocity_source == "kalman" and not kalman.enabled:
        raise ValueError("velocity_source='kalman' needs the Kalman filter enabled")
    return model


class RobustAdaptiveController(Controller):
    """Robust adaptive baseline on the 2-link regressor; a stand-in, labelled as such."""

    label = "robust-adaptive (stand-in for ref. 38)"

    def __init__(
        self,
        params: RobustAdaptiveParams,
        model: ArmModel,
        trajectory: Sinusoid,
        period_s: float,
        kalman: KalmanParams,
    ) -> None:
        model = check_inputs(params, model, trajectory, kalman)
        self.params, self.model, self.trajectory = params, model, trajectory
        self.kf = KalmanFrontEnd(2, period_s, kalman)
        self.eso = FalEso(params, 2)
        self.gains = robust_gains(params)
        self.theta0 = nominal_theta(model)
        self._dt = -1.0
        self.reset(0.0, np.zeros(2))

    @property
    def n(self) -> int:
        return 2

    def reset(self, t: float, q: Vec) -> None:
        qf = [float(x) for x in q]
        self.kf.reset(qf)
        self.x1 = list(qf) if self.params.observer_init == "first-measurement" else [0.0, 0.0]
        self.x2, self.x3 = [0.0, 0.0], [0.0, 0.0]
        self.theta = list(self.theta0)
        self.beta_hat = 0.0
        self.z = [0.0, 0.0]
        self._ref: tuple[list[float], ...] = ()
        self._tel = ControlTelemetry.zeros(2)

    def _velocity(self, x2: list[float]) -> list[float]:
        return x2 if self.params.velocity_source == "eso" else self._vf

    def compute(self, t: float, q: Vec) -> Vec:
        qf, vf = self.kf.filter(q)
        qd_a, vd_a, ad_a = self.trajectory(t)
        self._ref = qd, vd, _ = (qd_a.tolist(), vd_a.tolist(), ad_a.tolist())
        self._qf, self._vf = qf, vf
        v = self._velocity(self.x2)
        s, Y = sliding(self.gains, qf, v, *self._ref)
        Fv = self.model.F(np.array(v)).tolist()
        tau = [
            robust_torque(
                Y[i], self.theta, Fv[i], qf[i] - qd[i], v[i] - vd[i], s[i], self.z[i], self.gains, self.beta_hat
            )
            for i in range(2)
        ]
        self._tel = ControlTelemetry(
            q_d=qd_a,
            qdot_d=vd_a,
            e=np.array(qf) - qd_a,
            q_filt=np.array(qf),
            xhat=np.column_stack([self.x1, v, [self.eso.k.b_f * x for x in self.x3]]),
            r=np.array(s),
            chi=np.zeros(2),
            nn_norm=0.0,
            qdot_est=np.array(v),
        )
        return np.array(tau)

    def _deriv(self, y: list[float], u: list[float]) -> list[float]:
        """Derivative of y = [x1(2), x2(2), x3(2), theta(5), beta(1), z(2)]."""
        out = [0.0] * Y_LEN
        veso = self.params.velocity_source == "eso"
        qd, vd, ad = self._ref
        robust_rates(self.eso.k, self.gains, veso, self._qf, u, self._vf, qd, vd, ad, y, out)
        return out

    def advance(self, tau_applied: Vec, dt: float) -> None:
        if not self._ref:
            raise ControllerStateError("advance() needs a compute() of this sample first")
        if dt != self._dt:
            self._nsub, self._dt = cycle_substeps(self.params, dt), dt
        u = observer_input(self.model, self._qf, tau_applied)
        y = self.x1 + self.x2 + self.x3 + self.theta + [self.beta_hat] + self.z
        h = dt / self._nsub
        for _ in range(self._nsub):
            acc = list(y)
            k: list[float] = []
            for c, b in zip(RK4_C, RK4_B):
                ys = y if c == 0.0 else [yi + c * h * ki for yi, ki in zip(y, k)]
                k = self._deriv(ys, u)
                acc = [a + b * h * ki for a, ki in zip(acc, k)]
            y = acc
        self.x1, self.x2, self.x3 = y[Y_X1:Y_X2], y[Y_X2:Y_X3], y[Y_X3:Y_TH]
        self.theta, self.beta_hat, self.z = y[Y_TH:Y_BETA], y[Y_BETA], y[Y_Z:Y_LEN]
        if self.params.eso_rescale:
            self.eso.rescale(self.x1, self.x2, self.x3)
        self._ref = ()
        self.kf.advance(dt)

    def telemetry(self) -> ControlTelemetry:
        return self._tel


register(
    ControllerKind(
        params=RobustAdaptiveParams,
        reference=RobustAdaptiveController,
        compiled="hilctl.control.compiled.controllers:CompiledRobustAdaptiveController",
    )
)
