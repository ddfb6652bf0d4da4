"""``torque_bound``: |tau_i| above tau_N once the checks before it are done. It only flags: the
final saturation to each joint's ``torque_limit_nm`` is the core's and happens whatever the policy
(``validate`` warns that ``off`` only hides the flag)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

from hilctl.checks import ArmFacts, Check, CheckKind, CheckOptions, Fire, JointCheck, Policy, register
from hilctl.checks.base import Bound, Finding

if TYPE_CHECKING:
    from hilctl.config.profile import Profile


class TorqueBoundCheck(CheckOptions):
    """|tau_i| > tau_N (the final saturation to tau_N happens whatever the policy)."""

    # what a commanded torque above the joint's limit does
    policy: Policy = "clamp"


class _TorqueBound(JointCheck):
    def __init__(self, arm: ArmFacts, fire: Fire) -> None:
        self._limit, self._fire = list(arm.torque_limit_nm), fire

    def bounds(self) -> Sequence[Bound]:
        return (Bound("tau", tuple(-lim for lim in self._limit), tuple(self._limit)),)

    def joint(self, i: int, tau: float, q: list[float], qdot: list[float], e: list[float], prev: list[float]) -> float:
        if abs(tau) > self._limit[i]:
            self._fire(i, tau, self._limit[i], "commanded torque beyond tau_N")
        return tau


def _build(options: TorqueBoundCheck, arm: ArmFacts, fire: Fire) -> _TorqueBound:
    return _TorqueBound(arm, fire)


def _lint(options: TorqueBoundCheck, p: Profile) -> Iterator[Finding]:
    if options.policy == "off":
        yield "warning", "watchdogs.torque_bound.policy", "off only hides the flag: torque is still saturated to tau_N"


TORQUE_BOUND = register(
    CheckKind(key="torque_bound", bit=Check.TORQUE_BOUND, options=TorqueBoundCheck, order=100, build=_build, lint=_lint)
)
