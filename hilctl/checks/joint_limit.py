"""``joint_limit``: measured q outside [position_min_rad - margin, position_max_rad + margin];
clamp drops the torque that pushes further out."""

from __future__ import annotations

from collections.abc import Sequence

from pydantic import Field

from hilctl.bounds import FiniteFloat
from hilctl.checks import ArmFacts, Check, CheckKind, CheckOptions, Fire, JointCheck, Policy, register
from hilctl.checks.base import Bound


class JointLimitCheck(CheckOptions):
    """Measured q outside [position_min_rad - margin, position_max_rad + margin]; clamp drops outward torque."""

    # what a joint beyond its position limits does
    policy: Policy = "trip"
    # tolerance beyond the joint's limits before the check fires
    margin_rad: FiniteFloat = Field(0.0, ge=0, le=10)


class _JointLimit(JointCheck):
    def __init__(self, options: JointLimitCheck, arm: ArmFacts, fire: Fire) -> None:
        margin = options.margin_rad
        self._qmin = [lo - margin for lo in arm.position_min_rad]
        self._qmax = [hi + margin for hi in arm.position_max_rad]
        self._clamp, self._fire = options.policy == "clamp", fire

    def bounds(self) -> Sequence[Bound]:
        return (Bound("q", tuple(self._qmin), tuple(self._qmax)),)

    def joint(self, i: int, tau: float, q: list[float], qdot: list[float], e: list[float], prev: list[float]) -> float:
        qi, hi, lo = q[i], self._qmax[i], self._qmin[i]
        if qi > hi or qi < lo:
            high = qi > hi
            self._fire(i, qi, hi if high else lo, "joint beyond position limit")
            if self._clamp and (tau > 0 if high else tau < 0):
                tau = 0.0
        return tau


def _build(options: JointLimitCheck, arm: ArmFacts, fire: Fire) -> _JointLimit:
    return _JointLimit(options, arm, fire)


JOINT_LIMIT = register(
    CheckKind(key="joint_limit", bit=Check.JOINT_LIMIT, options=JointLimitCheck, order=80, build=_build)
)
