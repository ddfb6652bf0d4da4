"""Computed torque (inverse dynamics): the robotics textbooks' model-based baseline beside PID.

On the Kalman filter's position q_f and velocity v_f (e = q_d - q_f, edot = qdot_d - v_f)::

    tau = M(q_f) (qddot_d + kd edot + kp e) + C(q_f, v_f) v_f + F(v_f) + G(q_f)

With the exact model the loop is decoupled and linear, e'' + kd e' + kp e = 0 per joint: the
defaults kp = 100, kd = 20 put a double pole at -10 rad/s (critically damped), well inside what a
1 kHz loop and the paper's 40 Nm reach on the nominal case. With a wrong model (the non-ideal
cases) the residual acts as a disturbance the PD part alone must reject: it has no observer and
no adaptation, which is what makes it a baseline. No compiled core: ``core`` is ``reference``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from hilctl.control.base import Controller, ControlTelemetry, Vec
from hilctl.control.kalman import KalmanFrontEnd
from hilctl.control.model import ArmModel
from hilctl.control.params import ControllerFields, KalmanParams, PerJoint
from hilctl.control.registry import ControllerKind, register
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError


class ComputedTorqueParams(ControllerFields):
    """Computed torque on the nominal model, PD on the filtered error (one gain per joint)."""

    # discriminator of the profile's controller union
    kind: Literal["computed-torque"] = "computed-torque"
    # the pure-Python law is the only implementation (a few 2x2 products per cycle)
    core: Literal["reference"] = "reference"
    # position gain per joint (1/s^2): the closed loop's natural frequency squared
    kp: PerJoint = (100.0, 100.0)
    # velocity gain per joint (1/s): twice the natural frequency for critical damping
    kd: PerJoint = (20.0, 20.0)


class ComputedTorqueController(Controller):
    """tau = M(q) (qddot_d + kd edot + kp e) + C qdot + F + G on the nominal model."""

    label = "computed-torque"

    def __init__(
        self,
        params: ComputedTorqueParams,
        model: ArmModel,
        trajectory: Sinusoid,
        period_s: float,
        kalman: KalmanParams,
    ) -> None:
        if not trajectory.n == model.n == len(params.kp) == len(params.kd):
            raise ValueError(
                f"trajectory has {trajectory.n} joints, model {model.n}, kp {len(params.kp)}, kd {len(params.kd)}"
            )
        self.params, self.model, self.trajectory = params, model, trajectory
        self._n = model.n
        self._kp, self._kd = np.array(params.kp), np.array(params.kd)
        self.kf = KalmanFrontEnd(model.n, period_s, kalman)
        self.reset(0.0, np.zeros(model.n))

    @property
    def n(self) -> int:
        return self._n

    def reset(self, t: float, q: Vec) -> None:
        self.kf.reset([float(x) for x in q])
        self._pending = False
        self._tel = ControlTelemetry.zeros(self._n)

    def compute(self, t: float, q: Vec) -> Vec:
        qf_l, vf_l = self.kf.filter(q)
        qf, vf = np.array(qf_l), np.array(vf_l)
        qd, vd, ad = self.trajectory(t)
        e, ed = qd - qf, vd - vf
        m = self.model
        tau: Vec = m.M(qf) @ (ad + self._kd * ed + self._kp * e) + m.C(qf, vf) @ vf + m.F(vf) + m.G(qf)
        z = np.zeros(self._n)
        self._tel = ControlTelemetry(
            q_d=qd,
            qdot_d=vd,
            e=-e,
            q_filt=qf,
            xhat=np.column_stack([qf, vf, z]),
            r=z,
            chi=z,
            nn_norm=0.0,
            qdot_est=vf,
        )
        self._pending = True
        return tau

    def advance(self, tau_applied: Vec, dt: float) -> None:
        if not self._pending:
            raise ControllerStateError("advance() needs a compute() of this sample first")
        self._pending = False
        self.kf.advance(dt)

    def telemetry(self) -> ControlTelemetry:
        return self._tel


register(
    ControllerKind(
        params=ComputedTorqueParams,
        reference=ComputedTorqueController,
        per_joint=frozenset({"kp", "kd"}),
    )
)
