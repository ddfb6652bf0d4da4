"""Each host watchdog trips on a fault injected in the virtual arm and ends in the safe state.

Lockstep runs (deterministic, seeded): exit status 3, the first fault names the check, the torque on
the bus never exceeded tau_N, and the drives were last seen in safe-hold / torque-off (or fault).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hilctl.config.loader import load_profile
from hilctl.recorder.reader import read_log
from tests.daemon.conftest import hilctl, summary_of

SAFE = {"safe_hold", "torque_off", "fault"}
# a feedback burst longer than the default profile's comm-loss threshold (5 cycles more)
BURST_S = (load_profile("sim-nominal").profile.driver.feedback_timeout_cycles + 5) * 1e-3

CASES: dict[str, tuple[list[str], set[str]]] = {
    "silent drive": (['sim.faults.silent=[{"node": 2, "start_s": 1.0}]'], {"link_loss"}),
    "feedback burst lost": (
        [
            'sim.faults.frames=[{"action": "drop", "direction": "tx", "frame": "feedback", "node": 1, '
            f'"start_s": 1.0, "duration_s": {BURST_S}}}]'
        ],
        {"link_loss"},
    ),
    "drive fault (EMCY overcurrent)": (['sim.faults.drive_faults=[{"node": 1, "at_s": 1.0}]'], {"drive_fault"}),
    "sensor outlier": (
        ['sim.faults.outliers=[{"node": 1, "start_s": 1.0, "rate": 1.0, "magnitude_rad": 1.5}]'],
        {"tracking_error", "joint_limit"},
    ),
    "stuck encoder": (['sim.faults.stuck_encoder=[{"node": 2, "start_s": 1.0}]'], {"tracking_error"}),
    "torque slew": (
        ["watchdogs.torque_slew.policy=trip", "watchdogs.torque_slew.torque_slew_nm_per_s=100"],
        {"torque_slew"},
    ),
    "velocity limit": (
        ["watchdogs.velocity_limit.policy=trip", "arm.joints.0.velocity_limit_rad_s=0.6"],
        {"velocity_limit"},
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_trip_ends_in_the_safe_state(case: str, tmp_path: Path, hil_env: dict[str, str]) -> None:
    overrides, expected = CASES[case]
    args = ["run", "sim-nominal", "--lockstep", "--json", "--duration", "8", "--out", str(tmp_path)]
    for o in overrides:
        args += ["--set", o]
    proc = hilctl(*args, env=hil_env)
    # a drive that went silent cannot be seen reach its safe state: the exit status says so
    assert proc.returncode == (5 if case == "silent drive" else 3), proc.stderr[-3000:]
    s = summary_of(proc)
    assert s["faults"], s
    assert s["faults"][0]["check"] in expected, s["faults"]
    assert s["cycles"] < 8000
    assert max(s["max_abs_applied_torque_nm"]) <= 40.0

    log = read_log(Path(s["log"]))
    assert np.abs(log.cycles["tau_applied"]).max() <= 40.0
    final = "not seen safe" if case == "silent drive" else "safe"
    safe = [e for e in log.events if e.get("kind") == "state" and e.get("state") == final]
    assert safe, list(log.events)[:10]
    # what the host saw (a silent drive is "unknown") and what the in-process drives really are
    assert set(safe[-1]["drive_states"]) <= SAFE | {"unknown"}, safe[-1]
    assert set(safe[-1]["drive_states"]) & SAFE, safe[-1]
    assert set(safe[-1]["true_drive_states"]) <= SAFE, safe[-1]
    assert json.dumps(s)  # the summary stays valid JSON (no NaN)
