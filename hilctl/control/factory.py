"""Build a controller from its parameters through a registry keyed by ``kind`` (no if/elif chain)."""

from __future__ import annotations

from typing import Callable

from hilctl.control.base import Controller
from hilctl.control.eso_rbf import EsoRbfController
from hilctl.control.model import ArmModel
from hilctl.control.params import ControllerParams, KalmanParams
from hilctl.control.pid import PidController
from hilctl.control.robust_adaptive import RobustAdaptiveController
from hilctl.control.trajectory import Sinusoid

Builder = Callable[..., Controller]

#: kind -> constructor(params, model, trajectory, period_s, kalman); extend to add a controller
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
    try:
        builder = REGISTRY[params.kind]
    except KeyError:
        raise ValueError(f"unknown controller kind {params.kind!r}; known: {sorted(REGISTRY)}") from None
    return builder(params, model, trajectory, period_s, kalman)
