"""The compiled control core (numba): kernels that run the reference controllers' ``@jitable`` math.

``build_controller`` returns these when ``params.core == "compiled"`` (the default). ``warm_up()``
compiles or loads every kernel before the first cycle and returns the seconds it took; importing
this package imports numba, so the reference path never does.
"""

from hilctl.control.compiled.controllers import (
    CompiledController,
    CompiledEsoRbfController,
    CompiledPidController,
    CompiledRobustAdaptiveController,
    warm_up,
)

__all__ = [
    "CompiledController",
    "CompiledEsoRbfController",
    "CompiledPidController",
    "CompiledRobustAdaptiveController",
    "warm_up",
]
