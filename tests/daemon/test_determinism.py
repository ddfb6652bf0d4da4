"""Lock-step is deterministic and honest: simulated time is the only clock, truth is what the drives sampled.

Each run is the real CLI in its own process (``hilctl run --lockstep``), read back from its MCAP.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hilctl.daemon.endings import RAMP_S
from hilctl.recorder.reader import RunLog, read_log

from .conftest import hilctl, summary_of

#: record fields that measure the host's wall time, not the simulation
WALL_FIELDS = {"t_ns", "wall_ns", "lateness_s", "compute_s", "sync_s", "advance_s", "collect_s", "write_s", "record_s"}
#: the noisy case: encoder noise, the torque disturbance from 0.5 s, the Kalman filter
NOISY = (
    "--set",
    "sim.sensor_noise.position_std_rad=0.0002",
    "--set",
    "sim.disturbance.start_s=0.5",
    "--set",
    "filter.enabled=true",
    "--set",
    "sim.seed=7",
)
DURATION = "2.5"


RUN = ("run", "sim-uncertain-mass", "--lockstep", "--duration", DURATION, "--json", *NOISY)


def _run(out: Path, env: dict[str, str]) -> tuple[subprocess.CompletedProcess[str], RunLog]:
    proc = hilctl(*RUN, "--out", str(out), env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc, read_log(summary_of(proc)["log"])


def _assert_same_run(a: RunLog, b: RunLog) -> None:
    ca, cb = a.cycles, b.cycles
    assert len(ca) == len(cb) == round(float(DURATION) * 1000)
    for name in ca.dtype.names or ():
        if name not in WALL_FIELDS:
            assert np.array_equal(ca[name], cb[name], equal_nan=True), f"field {name} differs"
    # the log's time axis is simulated time from each run's start epoch
    assert np.array_equal(ca["t_ns"] - ca["t_ns"][0], cb["t_ns"] - cb["t_ns"][0])
    # events too, but for the deployment's name and the wall time it took to build the controller
    wall = ("t_ns", "deployment", "build_s")
    assert [{k: v for k, v in e.items() if k not in wall} for e in a.events] == [
        {k: v for k, v in e.items() if k not in wall} for e in b.events
    ]


def test_two_lockstep_runs_give_identical_records(tmp_path: Path, hil_env: dict[str, str]) -> None:
    _, a = _run(tmp_path / "a", hil_env)
    _, b = _run(tmp_path / "b", hil_env)
    _assert_same_run(a, b)
    c = a.cycles
    # the noise and the disturbance really ran: two different seeds give different records
    assert np.std(c["q"][:, 0] - c["q_true"][:, 0]) > 1e-4


@pytest.mark.slow
def test_a_lockstep_run_stopped_for_a_second_equals_an_undisturbed_one(tmp_path: Path, hil_env: dict[str, str]) -> None:
    _, undisturbed = _run(tmp_path / "a", hil_env)
    out = tmp_path / "b"
    argv = [sys.executable, "-m", "hilctl", *RUN, "--out", str(out)]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=hil_env, stdin=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("*.mcap")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        time.sleep(0.3)  # into the loop
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(1.0)
        os.kill(proc.pid, signal.SIGCONT)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr[-2000:]
    import json

    stopped = read_log(json.loads(stdout)["log"])
    _assert_same_run(undisturbed, stopped)


def test_lockstep_truth_is_the_sampled_state_and_time_starts_at_rest(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl("run", "sim-nominal", "--lockstep", "--duration", "1", "--out", str(tmp_path), "--json", env=hil_env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    log = read_log(summary_of(proc)["log"])
    c = log.cycles
    # no physics before t = 0: the first sample is the profile's q0, at rest
    assert np.array_equal(c["q"][0], [0.5, 0.5]) and np.array_equal(c["qdot_true"][0], [0.0, 0.0])
    # truth is the state behind q[k], to the encoder's 1 urad grid
    assert np.abs(c["q"] - c["q_true"]).max() <= 0.5e-6 + 1e-12
    assert np.ptp(c["q_true"][:, 0]) > 0.05  # the arm moved
    # log time = start epoch + simulated time: exactly one period per record
    assert set(np.diff(c["t_ns"]).tolist()) == {1_000_000}
    assert np.all(np.diff(c["wall_ns"]) >= 0)
    # the driver's counters are in the result metadata and the summary
    summary = summary_of(proc)
    # one command per cycle, then the clean end's ramp down
    assert summary["driver"]["commands"] == 1000 + round(RAMP_S * 1000)
    assert summary["driver"]["rejected_frames"] == {}
    assert summary["driver"]["last_status"]["1"]["bus_voltage_v"] == pytest.approx(48.0)
    # the per-section times are recorded
    assert np.all(c["collect_s"] > 0) and np.all(c["compute_s"] > 0)
