"""``velocity_limit``: |qdot_est_i| above the joint's velocity_limit_rad_s; clamp drops the torque
along the motion."""

from __future__ import annotations

from collections.abc import Sequence

from hilctl.checks import ArmFacts, Check, CheckKind, CheckOptions, Fire, JointCheck, Policy, register
from hilctl.checks.base import Bound


class VelocityLimitCheck(CheckOptions):
    """|qdot_est_i| > the joint's velocity_limit_rad_s; clamp drops torque along the motion."""

    # what an over-speed joint does
    policy: Policy = "warn"


class _VelocityLimit(JointCheck):
    def __init__(self, options: VelocityLimitCheck, arm: ArmFacts, fire: Fire) -> None:
        self._vmax = list(arm.velocity_limit_rad_s)
        self._clamp, self._fire = options.policy == "clamp", fire

    def bounds(self) -> Sequence[Bound]:
        return (Bound("qdot", tuple(-v for v in self._vmax), tuple(self._vmax)),)

    def joint(self, i: int, tau: float, q: list[float], qdot: list[float], e: list[float], prev: list[float]) -> float:
        v = qdot[i]
        if abs(v) > self._vmax[i]:
            self._fire(i, v, self._vmax[i], "velocity estimate beyond limit")
            if self._clamp and tau * v > 0:
                tau = 0.0
        return tau


def _build(options: VelocityLimitCheck, arm: ArmFacts, fire: Fire) -> _VelocityLimit:
    return _VelocityLimit(options, arm, fire)


VELOCITY_LIMIT = register(
    CheckKind(key="velocity_limit", bit=Check.VELOCITY_LIMIT, options=VelocityLimitCheck, order=90, build=_build)
)
