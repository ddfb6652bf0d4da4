"""Helpers for tests that run ``hilctl`` as a real process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

#: the keys `run --json` and `analyze --json` promise (README "CLI", a contract)
SUMMARY_KEYS = {
    "log",
    "cycles",
    "duration_s",
    "rate_hz",
    "joints",
    "rmse_rad",
    "steady_rmse_rad",
    "max_abs_error_rad",
    "max_abs_torque_nm",
    "torque_limit_nm",
    "watchdog",
    "faults",
    "loop",
    "records_dropped",
    "recovered",
}


@pytest.fixture
def hil_env(tmp_path: Path) -> dict[str, str]:
    """A private state folder per test, so deployments of parallel runs never meet."""
    env = dict(os.environ)
    env["HILCTL_STATE_DIR"] = str(tmp_path / "state")
    return env


def hilctl(*args: str, env: dict[str, str] | None = None, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hilctl", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def summary_of(proc: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    """``--json`` prints exactly one JSON object on stdout."""
    assert proc.stdout.strip(), f"no stdout; stderr: {proc.stderr[-2000:]}"
    obj = json.loads(proc.stdout)
    assert isinstance(obj, dict)
    return obj
