"""A stall of one side of the realtime link ends in the safe state; a stall of both is no fault.

The default deployment (loop and arm SCHED_FIFO, both on one CPU: docs/profiles.md, "One CPU for
the loop and the arm") runs in real time while this test stops processes with SIGSTOP:

- the arm alone (drive firmware gone quiet): the host sees silent SYNCs and trips ``link_loss``;
- the daemon alone (a host that stopped commanding): the drives' 20 ms watchdog puts them in
  safe-hold, the host sees it when it runs again and trips;
- both at once (what a stalled vCPU does to two processes pinned on it): the arm's simulated time
  pauses with the host, and the run completes.

The signals are sent from a SCHED_FIFO thread above both processes, so the machine's other work
cannot stretch the gap between the two stops of the joint stall.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest

from hilctl.recorder.reader import read_log
from hilctl_drivers.realtime import set_sched_fifo
from tests.daemon.conftest import summary_of

SAFE = {"safe_hold", "torque_off", "fault"}
STALL_S = 0.1  # one of this VM's vCPU stalls (docs/profiles.md)
DURATION_S = "4"


@contextmanager
def _fifo_above_the_deployment() -> Iterator[None]:
    """This thread at SCHED_FIFO 90 while it signals (it only sleeps and sends signals)."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    refused = set_sched_fifo(90)
    if refused is not None:
        pytest.skip(f"the test cannot time its signals above the deployment: {refused}")
    try:
        yield
    finally:
        os.sched_setscheduler(0, *before)


def _arm_pid(daemon: psutil.Process, deadline: float) -> int:
    while time.monotonic() < deadline:
        for child in daemon.children():
            try:
                if "hilctl_sim.arm_process" in child.cmdline():
                    return child.pid
            except psutil.Error:  # a short-lived child of the daemon, gone or a zombie meanwhile
                continue
        time.sleep(0.02)
    raise AssertionError("the arm process did not start")


def _running_cycles(state: Path, deadline: float) -> None:
    """Until the status file says the loop ran its first second."""
    while time.monotonic() < deadline:
        for f in state.glob("*.json"):
            try:
                if json.loads(f.read_text()).get("cycles", 0) > 0:
                    return
            except (OSError, ValueError):  # being replaced
                pass
        time.sleep(0.05)
    raise AssertionError("the loop did not start")


def _run_with_stall(tmp_path: Path, hil_env: dict[str, str], who: str) -> tuple[int, dict[str, Any], str]:
    argv = [sys.executable, "-m", "hilctl", "run", "sim-nominal", "--json", "--duration", DURATION_S]
    proc = subprocess.Popen(
        [*argv, "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=hil_env,
        stdin=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        daemon = psutil.Process(proc.pid)
        arm = _arm_pid(daemon, deadline)
        _running_cycles(Path(hil_env["HILCTL_STATE_DIR"]), deadline)
        pids = {"arm": [arm], "daemon": [proc.pid], "both": [arm, proc.pid]}[who]
        with _fifo_above_the_deployment():
            for pid in pids:
                os.kill(pid, signal.SIGSTOP)
            time.sleep(STALL_S)
            for pid in reversed(pids):
                os.kill(pid, signal.SIGCONT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, summary_of(subprocess.CompletedProcess(argv, 0, stdout, stderr)), stderr


def _assert_ended_safe(summary: dict[str, Any]) -> None:
    log = read_log(Path(summary["log"]))
    assert np.abs(log.cycles["tau_applied"]).max() <= 40.0
    safe = [e for e in log.events if e.get("kind") == "state" and e.get("state") == "safe"]
    assert safe, [e for e in log.events if e.get("kind") in ("state", "fault")]
    assert set(safe[-1]["drive_states"]) <= SAFE, safe[-1]


@pytest.mark.parametrize("who", ["arm", "daemon"])
def test_a_stall_of_one_side_ends_in_the_safe_state(who: str, tmp_path: Path, hil_env: dict[str, str]) -> None:
    code, summary, stderr = _run_with_stall(tmp_path, hil_env, who)
    assert code == 3, stderr[-3000:]
    assert summary["faults"], summary
    # the arm stopped: its SYNCs went unanswered; the daemon stopped: the drives' watchdog tripped
    expected = {"arm": {"link_loss"}, "daemon": {"drive_fault", "link_loss"}}[who]
    assert summary["faults"][0]["check"] in expected, summary["faults"]
    assert summary["cycles"] < float(DURATION_S) * 1000
    _assert_ended_safe(summary)


def test_a_stall_of_both_sides_at_once_is_no_fault(tmp_path: Path, hil_env: dict[str, str]) -> None:
    code, summary, stderr = _run_with_stall(tmp_path, hil_env, "both")
    assert code == 0, (summary.get("faults"), stderr[-3000:])
    assert summary["faults"] == []
    # the stall is one late wake-up of about its length, its deadlines skipped: the run ends on time
    assert summary["loop"]["lateness_max_s"] >= 0.8 * STALL_S
    assert summary["cycles"] <= float(DURATION_S) * 1000
