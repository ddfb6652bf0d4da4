"""The core holds a registered check to its contract: a joint check that hands back NaN (or inf)
still sends zero and trips ``non_finite`` (the final saturation's test is NaN-proof), and a joint
check with no bounds, which the core would never call, is refused at start naming it. Run in a
subprocess so the checks registered here stay out of this process's table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import math
import numpy as np
from hilctl import checks
from hilctl.checks import FREE_BITS, CheckKind, CheckOptions, JointCheck, Policy, register
from hilctl.checks.base import Bound
from hilctl.watchdogs import Watchdogs
from tests.watchdogs import scenario

n = len(scenario.JOINTS)

class Options(CheckOptions):
    policy: Policy = "warn"

class Broken(JointCheck):
    def __init__(self, value):
        self.value = value
    def bounds(self):
        return (Bound("tau", (-1.0,) * n, (1.0,) * n),)
    def joint(self, i, tau, q, qdot, e, prev):
        return self.value

class Unbounded(JointCheck):
    def bounds(self):
        return ()
    def joint(self, i, tau, q, qdot, e, prev):
        return tau

register(CheckKind("nan_out", FREE_BITS[0], Options, 95, lambda o, a, f: Broken(math.nan)))
register(CheckKind("inf_out", FREE_BITS[1], Options, 96, lambda o, a, f: Broken(-math.inf)))
register(CheckKind("never", FREE_BITS[2], Options, 97, lambda o, a, f: Unbounded()))
model = checks.section_model()
z = np.zeros(n)
for bad, off in (("nan_out", "inf_out"), ("inf_out", "nan_out")):
    cfg = model.model_validate({"torque_slew": {"policy": "off"}, "never": {"policy": "off"}, off: {"policy": "off"}})
    w = Watchdogs(cfg, scenario.JOINTS, scenario.PERIOD_S)
    assert w.check(z, np.full(n, 0.5), z, z).flags == 0
    v = w.check(z, np.array([5.0] + [0.0] * (n - 1)), z, z)
    assert v.tau_nm.tolist() == [0.0] * n, (bad, v)
    assert v.trip is not None and v.trip.check == "non_finite" and v.trip.joint == 0, (bad, v)
    assert v.flags & checks.get("non_finite").bit and w.counts["non_finite"] == 1, (bad, v, w.counts)
    assert "not finite after the joint checks" in v.messages["non_finite"], v.messages
try:
    Watchdogs(model.model_validate({}), scenario.JOINTS, scenario.PERIOD_S)
except ValueError as exc:
    assert "'never'" in str(exc) and "bounds() is empty" in str(exc), exc
else:
    raise AssertionError("a joint check without bounds was accepted")
print("ok")
"""


def test_nan_from_a_check_trips_and_unbounded_check_is_refused() -> None:
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]
