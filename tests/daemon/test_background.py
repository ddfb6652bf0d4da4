"""Realtime deployments in the background: start / status / stop, and a daemon killed with -9.

The virtual arm runs in its own process on the kernel-socket bus (SCHED_FIFO above the loop, as
the shipped profiles ask).
Link-loss trips are turned into warnings here: these tests check the lifecycle and the safety net,
and a loaded 2-core CI machine may delay a frame by more than three periods. A machine loaded enough
to stall the daemon past the drives' 20 ms watchdog ends the run in a fault: the test then checks
that it ended safe with a readable log and is skipped with that cause (the stop or kill -9 path did
not run, so it does not pass).
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import pytest

from hilctl.recorder.reader import read_log
from hilctl_drivers.base import DriveState
from tests.daemon.conftest import hilctl, summary_of

LENIENT = ["--set", "watchdogs.link_loss.policy=warn", "--set", "watchdogs.overrun.policy=warn"]


def _status(dep_id: str, env: dict[str, str]) -> dict[str, Any]:
    proc = hilctl("status", dep_id, "--json", env=env)
    assert proc.returncode == 0, proc.stderr
    status = json.loads(proc.stdout)
    assert isinstance(status, dict)
    return status


def _wait_for_cycles(dep_id: str, env: dict[str, str], cycles: int, timeout_s: float = 60) -> dict[str, Any]:
    """The status once ``cycles`` ran, or once the deployment ended on its own (a fault)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        status = _status(dep_id, env)
        if (status["state"] == "running" and status["cycles"] >= cycles) or status["state"] == "fault":
            return status
        assert status["state"] in ("starting", "running"), status
        time.sleep(0.3)
    raise AssertionError(f"{dep_id} did not reach {cycles} cycles: {status}")


def _ended_safe_then_skip(status: dict[str, Any], env: dict[str, str], path: str) -> NoReturn:
    """A realtime run that a loaded machine stalled past a watchdog: it must have ended safe, logged;
    the path under test did not run, so the test is skipped with the measured cause, never passed."""
    assert status["exit_code"] in (3, 5), status
    s = summary_of(hilctl("analyze", status["log"], "--json", env=env))
    assert s["faults"] and max(s["max_abs_applied_torque_nm"]) <= 40.0
    log = read_log(Path(status["log"]))
    ends = [e["state"] for e in log.events if e["kind"] == "state"]
    assert ends[-1] in ("safe", "not seen safe"), ends
    pytest.skip(f"the machine stalled the run into a fault (ended safe) before the {path}: {s['faults'][0]}")


def test_start_status_stop(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl("start", "sim-nominal", "--duration", "60", "--out", str(tmp_path), *LENIENT, env=hil_env)
    assert proc.returncode == 0, proc.stderr
    dep_id = proc.stdout.strip()
    assert dep_id.startswith("sim-nominal-")
    running = _wait_for_cycles(dep_id, hil_env, 1500)
    assert {"id", "profile", "state", "pid", "log", "cycles"} <= running.keys()
    assert running["profile"] == "sim-nominal"
    if running["state"] == "fault":  # the machine stalled the run past a drive watchdog
        _ended_safe_then_skip(running, hil_env, "stop")

    listed = json.loads(hilctl("status", "--json", env=hil_env).stdout)
    assert [s["id"] for s in listed] == [dep_id]

    stop = hilctl("stop", dep_id, env=hil_env)
    assert stop.returncode == 0, stop.stderr
    final = _status(dep_id, hil_env)
    if final["state"] == "fault":  # stalled between the check above and the stop
        _ended_safe_then_skip(final, hil_env, "stop")
    assert final["state"] == "stopped" and final["exit_code"] == 0
    assert final["cycles"] >= 1500

    s = summary_of(hilctl("analyze", final["log"], "--json", env=hil_env))
    assert s["cycles"] >= 1500 and s["recovered"] is False
    assert max(s["max_abs_applied_torque_nm"]) <= 40.0  # commanded may exceed it: the clamp holds
    assert s["loop"]["lateness_p50_s"] is not None
    # the arm process's ground truth (saved beside the log) pairs with the cycles by the shared
    # monotonic clock: the observer's velocity estimate is checked against the true velocity
    assert (tmp_path / f"{dep_id}.truth.npz").exists()
    # (a short run on a loaded machine: 0.005-0.08 rad/s seen, with the start transient and skipped
    # deadlines in it; the true velocity itself has an RMS of about 0.35 rad/s)
    vel = s["velocity_error_rmse_rad_s"]
    assert vel is not None and 0.0 < max(vel) < 0.15, vel
    # the clean stop disabled the drives itself: enabled -> disabled, never the watchdog's safe-hold
    states = np.load(tmp_path / f"{dep_id}.truth.npz")["states"]
    assert not (states == DriveState.SAFE_HOLD).any()
    last_enabled = np.flatnonzero((states == DriveState.ENABLED).any(axis=1))[-1]
    assert (states[last_enabled + 1 :] == DriveState.DISABLED).all()


def test_kill_9_leaves_the_arm_to_its_drive_watchdog(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl("start", "sim-nominal", "--duration", "60", "--out", str(tmp_path), *LENIENT, env=hil_env)
    assert proc.returncode == 0, proc.stderr
    dep_id = proc.stdout.strip()
    running = _wait_for_cycles(dep_id, hil_env, 1000)
    if running["state"] == "fault":  # the machine stalled the run past a drive watchdog first
        _ended_safe_then_skip(running, hil_env, "kill -9")
    os.kill(running["pid"], signal.SIGKILL)

    # the orphaned arm process saves its ground truth once its drives have had their time
    truth_path = tmp_path / f"{dep_id}.truth.npz"
    deadline = time.monotonic() + 30
    while not truth_path.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert truth_path.exists(), "the virtual arm did not stop after its host died"
    time.sleep(0.5)
    states = np.load(truth_path)["states"]
    per_step = states.max(axis=1)  # both drives follow the same sequence
    enabled = np.flatnonzero(per_step == DriveState.ENABLED)
    hold = np.flatnonzero(states[:, 0] == DriveState.SAFE_HOLD)
    off = np.flatnonzero(states[:, 0] == DriveState.TORQUE_OFF)
    assert enabled.size and hold.size and off.size
    assert enabled[-1] < hold[0] < off[0], "expected enabled -> safe-hold -> torque-off"
    assert (states[-1] == DriveState.TORQUE_OFF).all()

    assert _status(dep_id, hil_env)["state"] == "dead"
    s = summary_of(hilctl("analyze", running["log"], "--json", env=hil_env))
    assert s["cycles"] >= 1000
    # the writer process saw its control process die and closed the file; had it died too,
    # the reader would have recovered the chunks instead
    assert s["recovered"] or "died" in (s["end_reason"] or ""), s
