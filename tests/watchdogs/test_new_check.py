"""A new watchdog check arrives as one module (``torque_margin.py``) and no edit elsewhere: named in
the ``hilctl.check`` entry-point group (written here as a plugin's installed metadata would be),
its section is in the profile, ``validate`` judges its fields, the watchdogs run it (flag, clamp,
message) and ``analyze`` counts it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.daemon.conftest import hilctl, summary_of

ROOT = Path(__file__).resolve().parents[2]

IN_PROCESS = """
import numpy as np
from hilctl import checks
from hilctl.config.profile import WatchdogsConfig
from hilctl.watchdogs import Watchdogs
from tests.watchdogs import scenario

kind = checks.get("torque_margin")
assert "torque_margin" in WatchdogsConfig.model_fields and kind.bit == 1 << 10
assert WatchdogsConfig().torque_margin.policy == "off"
margin = {"policy": "clamp", "fraction": 0.5}
cfg = WatchdogsConfig.model_validate({"torque_slew": {"policy": "off"}, "torque_margin": margin})
w = Watchdogs(cfg, scenario.JOINTS, scenario.PERIOD_S)
z = np.zeros(3)
v = w.check(z, np.array([30.0, -1.0, 0.0]), z, z)  # joint 0's limit 40: above 20, clamped to it
assert v.tau_nm.tolist() == [20.0, -1.0, 0.0], v
assert v.flags == kind.bit and v.messages["torque_margin"].startswith("joint 0: torque near tau_N"), v
assert w.check(z, np.array([19.0, 4.0, 12.0]), z, z).flags == 0
print("ok")
"""


@pytest.fixture
def plugin_env(tmp_path: Path) -> dict[str, str]:
    dist = tmp_path / "plugins" / "torque_margin_check-0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: torque-margin-check\nVersion: 0\n")
    (dist / "entry_points.txt").write_text("[hilctl.check]\ntorque_margin = tests.watchdogs.torque_margin\n")
    path = os.pathsep.join([str(tmp_path / "plugins"), str(ROOT), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "HILCTL_STATE_DIR": str(tmp_path / "state")}


def test_the_check_is_in_the_section_and_flags_and_clamps(plugin_env: dict[str, str]) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", IN_PROCESS], capture_output=True, text=True, env=plugin_env, timeout=120
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]


def test_validate_judges_its_fields(plugin_env: dict[str, str]) -> None:
    bad = hilctl("validate", "sim-nominal", "--set", "watchdogs.torque_margin.fraction=2", env=plugin_env)
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert "watchdogs.torque_margin.fraction: Input should be less than or equal to 1" in bad.stdout + bad.stderr
    lint = hilctl("validate", "sim-nominal", "--set", "watchdogs.torque_margin.policy=trip", env=plugin_env)
    assert lint.returncode == 0 and "watchdogs.torque_margin.policy" in lint.stdout, lint.stdout + lint.stderr
    unknown = hilctl("validate", "sim-nominal", "--set", "watchdogs.torque_margin.policy=warn")  # not installed
    assert unknown.returncode == 1 and "watchdogs.torque_margin: unknown field" in unknown.stdout + unknown.stderr


def test_a_run_counts_it(plugin_env: dict[str, str], tmp_path: Path) -> None:
    proc = hilctl(
        "run",
        "sim-nominal",
        "--lockstep",
        "--duration",
        "0.3",
        "--out",
        str(tmp_path),
        "--json",
        "--set",
        "watchdogs.torque_margin.policy=warn",
        "--set",
        "watchdogs.torque_margin.fraction=0.05",
        env=plugin_env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = summary_of(proc)
    assert 0 < summary["watchdog"]["torque_margin"] <= summary["cycles"], summary["watchdog"]
