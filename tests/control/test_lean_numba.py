"""The compiled core loads without scipy.linalg or cffi (filter off: filterpy needs scipy); numba's
BLAS still works when a kernel asks for it."""

from __future__ import annotations

import json
import subprocess
import sys

CODE = """
import json, sys
from hilctl.control.compiled import CompiledEsoRbfController
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams, KalmanParams
from hilctl.control.trajectory import Sinusoid
CompiledEsoRbfController(EsoRbfParams(), TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams(enabled=False))
loaded = sorted(m for m in ("scipy.linalg", "cffi", "pycparser") if m in sys.modules)
import numba, numpy as np
dot = numba.njit(lambda x: np.dot(x, x))
print(json.dumps({"loaded": loaded, "dot": dot(np.ones(3)), "after": "scipy.linalg" in sys.modules}))
"""


def test_kernels_load_without_scipy_linalg_or_cffi() -> None:
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=600, check=True)
    got = json.loads(out.stdout.splitlines()[-1])
    assert got == {"loaded": [], "dot": 3.0, "after": True}
