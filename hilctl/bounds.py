"""Finite, bounded numbers for profile fields, and a sweep that holds every other number to them.

pydantic's ``float`` accepts ``inf``, ``nan`` and ``1e300``; each passes a one-sided bound like
``gt=0`` and then overflows or hangs the controller maths (``l: 1e300`` raised OverflowError in
``validate``). ``FiniteFloat`` refuses non-finite numbers and anything beyond ``MAX_MAGNITUDE``;
a field adds its own tighter ``Field(ge=..., le=...)`` on top.

Models this package does not own (``hilctl.control.params``, ``hilctl_sim.faults``) get the same
rule from ``out_of_bounds``, which the loader runs on every validated profile, plus the few integer
limits in ``INT_LIMITS`` where a large count means a huge allocation or a hang.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, Field
from pydantic_core import PydanticCustomError

MAX_MAGNITUDE = 1e6
"""No physical quantity of a profile exceeds this in its unit (slew rates, variances and gains included)."""
MAX_INT = 2**31 - 1
"""No count or seed of a profile exceeds this."""


def _at_most_max_magnitude(value: float) -> float:
    """pydantic's own ``le`` / ``ge`` errors for the bounds every ``FiniteFloat`` shares."""
    if value > MAX_MAGNITUDE:
        raise PydanticCustomError(
            "less_than_equal", "Input should be less than or equal to {le}", {"le": int(MAX_MAGNITUDE)}
        )
    if value < -MAX_MAGNITUDE:
        raise PydanticCustomError(
            "greater_than_equal", "Input should be greater than or equal to {ge}", {"ge": -int(MAX_MAGNITUDE)}
        )
    return value


# a validator, not Field(ge=..., le=...): pydantic keeps only the last constraint of a kind, so a
# field's own ``Field(ge=0.01)`` would be replaced by this type's ``ge=-1e6`` (and was: masses of
# 5e-324 kg and negative gravity passed)
FiniteFloat = Annotated[float, Field(allow_inf_nan=False), AfterValidator(_at_most_max_magnitude)]
"""A float that is finite and at most ``MAX_MAGNITUDE`` in magnitude (add tighter bounds per field)."""
NonNegativeFinite = Annotated[FiniteFloat, Field(ge=0)]

INT_LIMITS: dict[str, int] = {
    "controller.n_neurons": 10_000,  # RBF neurons: each costs work every cycle
    "controller.substeps": 10_000,  # RK4 sub-steps per cycle
}
"""Upper bounds on integers of models this package does not own, by dotted field path."""


def _walk(value: Any, path: str) -> Iterator[tuple[str, Any]]:
    if isinstance(value, BaseModel):
        for name in type(value).model_fields:
            yield from _walk(getattr(value, name), f"{path}.{name}" if path else name)
    elif isinstance(value, (tuple, list)):
        for i, item in enumerate(value):
            yield from _walk(item, f"{path}.{i}")
    else:
        yield path, value


def out_of_bounds(model: BaseModel) -> list[str]:
    """``field.path: reason`` for every number of a validated model beyond the rules above."""
    problems: list[str] = []
    for path, value in _walk(model, ""):
        if isinstance(value, bool):
            continue
        if isinstance(value, float):
            if not math.isfinite(value):
                problems.append(f"{path}: must be a finite number (got {value!r})")
            elif abs(value) > MAX_MAGNITUDE:
                problems.append(f"{path}: magnitude above {MAX_MAGNITUDE:g} (got {value:g})")
        elif isinstance(value, int):
            limit = INT_LIMITS.get(path, MAX_INT)
            if abs(value) > limit:
                problems.append(f"{path}: must be at most {limit} in magnitude (got {value})")
    return problems
