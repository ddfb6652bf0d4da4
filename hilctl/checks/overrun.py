"""``overrun``: k loop overruns (the deadline had already passed) in a row."""

from __future__ import annotations

from pydantic import Field

from hilctl.checks import ArmCheck, ArmFacts, Check, CheckKind, CheckOptions, Fire, FlagPolicy, register
from hilctl_drivers.base import JointSample


class OverrunCheck(CheckOptions):
    """k loop overruns (deadline already passed) in a row."""

    # what k overruns in a row do
    policy: FlagPolicy = "warn"
    # how many consecutive overruns fire the check
    overrun_k_in_a_row: int = Field(5, ge=1, le=100_000)


class _Overrun(ArmCheck):
    def __init__(self, options: OverrunCheck, fire: Fire) -> None:
        self._k, self._fire = options.overrun_k_in_a_row, fire

    def __call__(self, sample: JointSample | None, overruns_in_a_row: int) -> bool:
        if overruns_in_a_row >= self._k:
            self._fire(None, overruns_in_a_row, self._k, "loop overruns in a row")
        return False


def _build(options: OverrunCheck, arm: ArmFacts, fire: Fire) -> _Overrun:
    return _Overrun(options, fire)


OVERRUN = register(CheckKind(key="overrun", bit=Check.OVERRUN, options=OverrunCheck, order=50, build=_build))
