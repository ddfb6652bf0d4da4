"""The experiment's baseline (SPEC section 5): per-joint PID on the Kalman-filtered position.

tau = kp e + ki int(e) + kd edot (+ Go(q) when ``gravity_compensation``), e = q_d - q_filtered,
edot = qdot_d - v_filtered. The integral holds e over the sample (exact under zero-order hold).
"""

from __future__ import annotations

import numpy as np

from hilctl.control.base import Controller, ControlTelemetry, Vec
from hilctl.control.kalman import KalmanFrontEnd
from hilctl.control.model import ArmModel
from hilctl.control.params import KalmanParams, PidParams
from hilctl.control.registry import ControllerKind, register
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError


class PidController(Controller):
    """PID + Kalman filter, optionally with nominal gravity compensation."""

    label = "pid"

    def __init__(
        self,
        params: PidParams,
        model: ArmModel,
        trajectory: Sinusoid,
        period_s: float,
        kalman: KalmanParams,
    ) -> None:
        if trajectory.n != model.n:
            raise ValueError(f"trajectory has {trajectory.n} joints, model has {model.n}")
        self.params, self.model, self.trajectory = params, model, trajectory
        self._n = model.n
        self.kf = KalmanFrontEnd(model.n, period_s, kalman)
        self.label = "pid+gravity" if params.gravity_compensation else "pid"
        self.reset(0.0, np.zeros(model.n))

    @property
    def n(self) -> int:
        return self._n

    def reset(self, t: float, q: Vec) -> None:
        self.kf.reset([float(x) for x in q])
        self.integral = [0.0] * self._n
        self._e: list[float] = []
        self._tel = ControlTelemetry.zeros(self._n)

    def compute(self, t: float, q: Vec) -> Vec:
        p = self.params
        qf, vf = self.kf.filter(q)
        qd, vd, _ = self.trajectory(t)
        e = qd - np.array(qf)
        ed = vd - np.array(vf)
        tau: Vec = p.kp * e + p.ki * np.array(self.integral) + p.kd * ed
        if p.gravity_compensation:
            tau = tau + self.model.G(np.array(qf))
        self._e = e.tolist()
        self._tel = ControlTelemetry(
            q_d=qd,
            qdot_d=vd,
            e=-e,
            q_filt=np.array(qf),
            xhat=np.column_stack([qf, vf, np.zeros(self._n)]),
            r=np.zeros(self._n),
            chi=np.zeros(self._n),
            nn_norm=0.0,
            qdot_est=np.array(vf),
        )
        return tau

    def advance(self, tau_applied: Vec, dt: float) -> None:
        if not self._e:
            raise ControllerStateError("advance() needs a compute() of this sample first")
        self.integral = [i + dt * e for i, e in zip(self.integral, self._e)]
        self._e = []
        self.kf.advance(dt)

    def telemetry(self) -> ControlTelemetry:
        return self._tel


register(
    ControllerKind(
        params=PidParams,
        reference=PidController,
        compiled="hilctl.control.compiled.controllers:CompiledPidController",
    )
)
