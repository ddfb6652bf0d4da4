"""Stand-in for the paper's reference 38 (not found): a standard robust adaptive law (SPEC section 4).

Slotine-Li adaptation of the 2-link dynamic parameters plus PD, an adaptive robust term
beta-hat * tanh(s/Kr) (effectively sign(s): the bang-bang torque of the paper's Fig. 7) and an
integral z-hat. Velocity comes from the same fal-ESO as the paper's controller (fair comparison,
flagged) or from the Kalman filter. With e = q - q_d, Lambda = Kp/Kd, s = edot + Lambda e:

    tau = Y(q, qdot, qdot_r, qddot_r) theta-hat + F(qdot) - Kp e - Kd edot - beta-hat tanh(s/Kr) - z-hat
    theta-hat' = -Gamma_q Y^T s,   beta-hat' = K_beta s^T tanh(s/Kr),   z-hat' = Gamma_z s
"""

from __future__ import annotations

import math

import numpy as np

from hilctl.control.base import Controller, ControlTelemetry, Vec
from hilctl.control.eso import FalEso, observer_input
from hilctl.control.eso_rbf import cycle_substeps
from hilctl.control.kalman import KalmanFrontEnd
from hilctl.control.model import ArmModel, TwoLinkModel
from hilctl.control.params import KalmanParams, RobustAdaptiveParams
from hilctl.control.registry import ControllerKind, register
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError

_C = (0.0, 0.5, 0.5, 1.0)
_B = (1 / 6, 1 / 3, 1 / 3, 1 / 6)


def regressor(q: list[float], qd: list[float], vr: list[float], ar: list[float]) -> list[list[float]]:
    """Y with M(q) ar + C(q, qd) vr + G(q) = Y theta, theta = [p1..p5] of SPEC 4."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    c12 = math.cos(q[0] + q[1])
    return [
        [ar[0], ar[1], (2 * ar[0] + ar[1]) * c2 - s2 * (qd[1] * vr[0] + (qd[0] + qd[1]) * vr[1]), math.cos(q[0]), c12],
        [0.0, ar[0] + ar[1], ar[0] * c2 + s2 * qd[0] * vr[0], 0.0, c12],
    ]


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
        self.lam = params.kp / params.kd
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

    def _signals(self, qf: list[float], v: list[float]) -> tuple[list[float], list[list[float]]]:
        """s and the regressor Y at this velocity estimate (reference held)."""
        qd, vd, ad = self._ref
        lam = self.lam
        e = [qf[i] - qd[i] for i in range(2)]
        ed = [v[i] - vd[i] for i in range(2)]
        s = [ed[i] + lam * e[i] for i in range(2)]
        vr = [vd[i] - lam * e[i] for i in range(2)]
        ar = [ad[i] - lam * ed[i] for i in range(2)]
        return s, regressor(qf, v, vr, ar)

    def _velocity(self, x2: list[float]) -> list[float]:
        return x2 if self.params.velocity_source == "eso" else self._vf

    def compute(self, t: float, q: Vec) -> Vec:
        p = self.params
        qf, vf = self.kf.filter(q)
        qd_a, vd_a, ad_a = self.trajectory(t)
        self._ref = (qd_a.tolist(), vd_a.tolist(), ad_a.tolist())
        self._qf, self._vf = qf, vf
        v = self._velocity(self.x2)
        s, Y = self._signals(qf, v)
        qd, vd, _ = self._ref
        Fv = self.model.F(np.array(v)).tolist()
        tau = [
            sum(y * th for y, th in zip(Y[i], self.theta))
            + Fv[i]
            - p.kp * (qf[i] - qd[i])
            - p.kd * (v[i] - vd[i])
            - self.beta_hat * math.tanh(s[i] / p.kr)
            - self.z[i]
            for i in range(2)
        ]
        self._tel = ControlTelemetry(
            q_d=qd_a,
            qdot_d=vd_a,
            e=np.array(qf) - qd_a,
            q_filt=np.array(qf),
            xhat=np.column_stack([self.x1, v, [self.eso.b_f * x for x in self.x3]]),
            r=np.array(s),
            chi=np.zeros(2),
            nn_norm=0.0,
            qdot_est=np.array(v),
        )
        return np.array(tau)

    def _deriv(self, y: list[float], u: list[float]) -> list[float]:
        """Derivative of [x1(2), x2(2), x3(2), theta(5), beta(1), z(2)]."""
        p = self.params
        x1, x2, x3 = y[0:2], y[2:4], y[4:6]
        d1, d2, d3 = self.eso.deriv(x1, x2, x3, self._qf, u)
        s, Y = self._signals(self._qf, self._velocity(x2))
        dth = [-p.gamma_q * (Y[0][j] * s[0] + Y[1][j] * s[1]) for j in range(5)]
        db = p.k_beta * sum(si * math.tanh(si / p.kr) for si in s)
        return d1 + d2 + d3 + dth + [db] + [p.gamma_z * si for si in s]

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
            for c, b in zip(_C, _B):
                ys = y if c == 0.0 else [yi + c * h * ki for yi, ki in zip(y, k)]
                k = self._deriv(ys, u)
                acc = [a + b * h * ki for a, ki in zip(acc, k)]
            y = acc
        self.x1, self.x2, self.x3 = y[0:2], y[2:4], y[4:6]
        self.theta, self.beta_hat, self.z = y[6:11], y[11], y[12:14]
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
