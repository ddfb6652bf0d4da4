"""``torque_slew``: |tau_i(k) - tau_i(k-1)| / T above a slew rate; clamp rate-limits the command."""

from __future__ import annotations

from collections.abc import Sequence

from pydantic import Field

from hilctl.bounds import FiniteFloat
from hilctl.checks import ArmFacts, Check, CheckKind, CheckOptions, Fire, JointCheck, Policy, register
from hilctl.checks.base import Bound


class TorqueSlewCheck(CheckOptions):
    """|tau_i(k) - tau_i(k-1)| / T above a slew rate; clamp rate-limits the command."""

    # what a too-fast torque change does
    policy: Policy = "warn"
    # largest torque change per second
    torque_slew_nm_per_s: FiniteFloat = Field(20_000.0, gt=0)


class _TorqueSlew(JointCheck):
    def __init__(self, options: TorqueSlewCheck, arm: ArmFacts, fire: Fire) -> None:
        self._rate, self._period_s = options.torque_slew_nm_per_s, arm.period_s
        self._step = options.torque_slew_nm_per_s * arm.period_s
        self._n = arm.n
        self._clamp, self._fire = options.policy == "clamp", fire

    def bounds(self) -> Sequence[Bound]:
        step = self._step
        return (Bound("slew", (-step,) * self._n, (step,) * self._n),)

    def joint(self, i: int, tau: float, q: list[float], qdot: list[float], e: list[float], prev: list[float]) -> float:
        step, p = self._step, prev[i]
        if abs(tau - p) > step:
            self._fire(i, (tau - p) / self._period_s, self._rate, "torque slew beyond rate")
            if self._clamp:
                tau = min(max(tau, p - step), p + step)
        return tau


def _build(options: TorqueSlewCheck, arm: ArmFacts, fire: Fire) -> _TorqueSlew:
    return _TorqueSlew(options, arm, fire)


TORQUE_SLEW = register(
    CheckKind(key="torque_slew", bit=Check.TORQUE_SLEW, options=TorqueSlewCheck, order=70, build=_build)
)
