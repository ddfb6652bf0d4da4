"""Build a controller from its parameters through a registry keyed by ``kind`` (no if/elif chain).

``params.core`` picks the table: "compiled" (default) the numba kernels of ``hilctl.control.compiled``,
imported only then; "reference" the pure-Python controllers below, which the compiled ones are
tested equal to.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from hilctl.control.base import Controller
from hilctl.control.eso_rbf import EsoRbfController
from hilctl.control.model import ArmModel
from hilctl.control.params import ControllerParams, KalmanParams
from hilctl.control.pid import PidController
from hilctl.control.robust_adaptive import RobustAdaptiveController
from hilctl.control.trajectory import Sinusoid

Builder = Callable[..., Controller]

#: kind -> reference constructor(params, model, trajectory, period_s, kalman); extend to add a controller
REGISTRY: dict[str, Builder] = {
    "eso-rbf": EsoRbfController,
    "pid": PidController,
    "robust-adaptive": RobustAdaptiveController,
}


def build_controller(
    params: ControllerParams,
    model: ArmModel,
    trajectory: Sinusoid,
    period_s: float,
    kalman: KalmanParams,
) -> Controller:
    """The controller ``params.kind`` names, for this nominal model, reference and sample period."""
    if not period_s > 0:
        raise ValueError(f"period_s must be > 0, got {period_s}")
    table: Mapping[str, Builder] = REGISTRY
    if params.core == "compiled":
        from hilctl.control.compiled import COMPILED

        table = COMPILED
    try:
        builder = table[params.kind]
    except KeyError:
        raise ValueError(f"unknown controller kind {params.kind!r}; known: {sorted(table)}") from None
    return builder(params, model, trajectory, period_s, kalman)
