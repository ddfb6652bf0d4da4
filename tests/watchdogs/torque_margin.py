"""A watchdog check from one module, as another package would add it: ``torque_margin`` flags (or
clamps to) a torque above a fraction of the joint's tau_N, a warning before the saturation.

It registers its key, a free bit, its options model and its evaluator; the profile's
``watchdogs.torque_margin`` section, ``validate`` and ``analyze`` follow from the registry. Named in
the ``hilctl.check`` entry-point group by ``test_new_check.py``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

from pydantic import Field

from hilctl.bounds import FiniteFloat
from hilctl.checks import FREE_BITS, ArmFacts, CheckKind, CheckOptions, Fire, JointCheck, Policy, register
from hilctl.checks.base import Bound, Finding

if TYPE_CHECKING:
    from hilctl.config.profile import Profile


class TorqueMarginCheck(CheckOptions):
    """|tau_i| above ``fraction`` of the joint's tau_N; clamp limits it there."""

    # what a torque near the limit does
    policy: Policy = "off"
    # share of tau_N that fires the check
    fraction: FiniteFloat = Field(0.9, gt=0, le=1)


class _TorqueMargin(JointCheck):
    def __init__(self, options: TorqueMarginCheck, arm: ArmFacts, fire: Fire) -> None:
        self._bound = [options.fraction * lim for lim in arm.torque_limit_nm]
        self._clamp, self._fire = options.policy == "clamp", fire

    def bounds(self) -> Sequence[Bound]:
        return (Bound("tau", tuple(-b for b in self._bound), tuple(self._bound)),)

    def joint(self, i: int, tau: float, q: list[float], qdot: list[float], e: list[float], prev: list[float]) -> float:
        b = self._bound[i]
        if abs(tau) > b:
            self._fire(i, tau, b, "torque near tau_N")
            if self._clamp:
                tau = b if tau > 0 else -b
        return tau


def _lint(options: TorqueMarginCheck, p: Profile) -> Iterator[Finding]:
    if options.policy == "trip":
        yield "warning", "watchdogs.torque_margin.policy", "trip ends a run on a torque the drives may apply"


TORQUE_MARGIN = register(
    CheckKind(
        key="torque_margin",
        bit=FREE_BITS[0],
        options=TorqueMarginCheck,
        order=95,
        build=lambda options, arm, fire: _TorqueMargin(options, arm, fire),
        lint=_lint,
    )
)
