"""``non_finite``: NaN or inf in the state or the torque, or not one value per joint; always a trip
with zero torque (nothing sane can be sent after a NaN). The core finds such a cycle with one sum;
this check says what is wrong."""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from hilctl.checks import ArmFacts, Check, CheckKind, CheckOptions, Fire, GuardCheck, register


class NonFiniteCheck(CheckOptions):
    """NaN or inf in the state or the torque: always zero torque and trip."""

    # fixed: nothing sane can be sent after a NaN
    policy: Literal["trip"] = "trip"


class _NonFinite(GuardCheck):
    def __init__(self, arm: ArmFacts, fire: Fire) -> None:
        self._n, self._fire = arm.n, fire

    def explain(self, q: Any, qdot: Any, e: Any, tau: Any) -> None:
        n = self._n
        for name, arr in (("q", q), ("velocity estimate", qdot), ("tracking error", e), ("torque", tau)):
            a = np.asarray(arr, dtype=float)
            if a.shape != (n,):
                self._fire(None, float(a.size), n, f"{name} has {a.size} values for {n} joints")
                return
            bad = ~np.isfinite(a)
            if bad.any():
                i = int(np.argmax(bad))
                self._fire(i, a[i], math.inf, f"{name} is not finite")
                return
        # every value finite but their sum overflowed: values near the float range are not sane
        self._fire(None, math.inf, math.inf, "values overflow")


NON_FINITE = register(
    CheckKind(
        key="non_finite",
        bit=Check.NON_FINITE,
        options=NonFiniteCheck,
        order=10,
        build=lambda options, arm, fire: _NonFinite(arm, fire),
    )
)
