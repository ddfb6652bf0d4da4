"""Build a controller from its parameters through the kind registry (``hilctl.control.registry``).

``params.core`` picks the implementation: "compiled" (default) the kind's numba core, imported
only then; "reference" the pure-Python controller the compiled one is tested equal to.
"""

from __future__ import annotations

from hilctl.control import registry
from hilctl.control.base import Controller
from hilctl.control.model import ArmModel
from hilctl.control.params import ControllerFields, KalmanParams
from hilctl.control.trajectory import Sinusoid


def build_controller(
    params: ControllerFields,
    model: ArmModel,
    trajectory: Sinusoid,
    period_s: float,
    kalman: KalmanParams,
) -> Controller:
    """The controller ``params.kind`` names, for this nominal model, reference and sample period."""
    if not period_s > 0:
        raise ValueError(f"period_s must be > 0, got {period_s}")
    builder = registry.get(params.kind).builder(params.core)
    return builder(params, model, trajectory, period_s, kalman)
