"""``tracking_error``: |e_i| = |q_i - q_d,i| above a bound: the controller has lost the reference.

``validate`` also refuses a sim profile whose initial tracking error would trip in cycle 0.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from hilctl.bounds import FiniteFloat
from hilctl.checks import ArmFacts, Check, CheckKind, CheckOptions, Fire, FlagPolicy, JointCheck, register
from hilctl.checks.base import Bound, Finding

if TYPE_CHECKING:
    from hilctl.config.profile import Profile


class TrackingErrorCheck(CheckOptions):
    """|e_i| = |q_i - q_d,i| above a bound: the controller has lost the reference."""

    # what a large tracking error does
    policy: FlagPolicy = "trip"
    # largest tolerated tracking error per joint
    tracking_error_rad: FiniteFloat = Field(1.0, gt=0, le=100)


class _TrackingError(JointCheck):
    def __init__(self, options: TrackingErrorCheck, arm: ArmFacts, fire: Fire) -> None:
        self._bound, self._n, self._fire = options.tracking_error_rad, arm.n, fire

    def bounds(self) -> Sequence[Bound]:
        b = self._bound
        return (Bound("e", (-b,) * self._n, (b,) * self._n),)

    def joint(self, i: int, tau: float, q: list[float], qdot: list[float], e: list[float], prev: list[float]) -> float:
        if abs(e[i]) > self._bound:
            self._fire(i, e[i], self._bound, "tracking error beyond bound")
        return tau


def _build(options: TrackingErrorCheck, arm: ArmFacts, fire: Fire) -> _TrackingError:
    return _TrackingError(options, arm, fire)


def _lint(options: TrackingErrorCheck, p: Profile) -> Iterator[Finding]:
    if p.sim is None or options.policy != "trip":
        return
    traj = p.trajectory.sinusoid()
    q0 = p.sim.q0_rad if p.sim.q0_rad is not None else tuple(traj(0.0)[0])
    e0 = np.asarray(q0) - traj(0.0)[0]
    for i in range(p.n_joints):
        if abs(e0[i]) > options.tracking_error_rad:
            yield (
                "error",
                f"sim.q0_rad.{i}",
                f"the initial tracking error {e0[i]:g} rad exceeds "
                f"watchdogs.tracking_error.tracking_error_rad ({options.tracking_error_rad:g}): trips in cycle 0",
            )


TRACKING_ERROR = register(
    CheckKind(
        key="tracking_error",
        bit=Check.TRACKING_ERROR,
        options=TrackingErrorCheck,
        order=60,
        build=_build,
        lint=_lint,
    )
)
