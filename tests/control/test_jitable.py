"""One source for the controller math: the reference runs the ``@jitable`` functions as plain
Python (numba never imported), the kernels compile those same functions, and a kernel's cache key
follows their sources, so an edit to the math cannot load a stale kernel."""

from __future__ import annotations

import json
import subprocess
import sys

from hilctl.control.eso import FalEso, eso_rates
from hilctl.control.jitable import JITABLE, offsets
from hilctl.control.params import EsoRbfParams

REFERENCE_ONLY = """
import json, sys
import numpy as np
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams, KalmanParams, PidParams, RobustAdaptiveParams
from hilctl.control.trajectory import Sinusoid
taus = []
for p in (EsoRbfParams(core="reference"), RobustAdaptiveParams(core="reference"), PidParams(core="reference")):
    c = build_controller(p, TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams(enabled=False))
    c.reset(0.0, np.array([0.5, 0.5]))
    tau = c.compute(0.0, np.array([0.5, 0.5]))
    c.advance(tau, 1e-3)
    taus.append(np.isfinite(c.compute(1e-3, np.array([0.5, 0.5]))).all())
print(json.dumps({"numba": "numba" in sys.modules, "finite": bool(all(taus))}))
"""


def test_the_reference_runs_the_math_without_numba() -> None:
    out = subprocess.run(
        [sys.executable, "-c", REFERENCE_ONLY], capture_output=True, text=True, timeout=300, check=True
    )
    assert json.loads(out.stdout.splitlines()[-1]) == {"numba": False, "finite": True}


def test_the_observer_is_the_jitable_function_itself() -> None:
    eso = FalEso(EsoRbfParams(), 2)
    assert eso.deriv1.func is eso_rates and eso.deriv1.args == (eso.k,)  # type: ignore[attr-defined]
    assert eso_rates in JITABLE


def test_every_kernel_is_keyed_on_the_math_sources() -> None:
    from hilctl.control.compiled import kernels
    from hilctl.control.compiled.jit import register_jitables

    math_hash = register_jitables()
    dispatchers = [v for v in vars(kernels).values() if hasattr(v, "py_func")]
    assert len(dispatchers) >= 10
    for d in dispatchers:
        assert d._cache.math_hash == math_hash, d.py_func.__name__
    # the hash covers each module that defines kernel math, and this decides it all
    modules = {fn.__module__ for fn in JITABLE}
    assert {"hilctl.control.eso", "hilctl.control.eso_rbf", "hilctl.control.robust_adaptive"} <= modules


def test_offsets_name_consecutive_blocks() -> None:
    assert offsets(1, 6, 4) == (0, 1, 7, 11)
    assert offsets(2, 3, start=5) == (5, 7, 10)
