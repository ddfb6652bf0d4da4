"""The computed-torque baseline: tracks the nominal case with its default gains, in the harness and the daemon."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from hilctl.config.loader import load_profile
from hilctl.control.computed_torque import ComputedTorqueController, ComputedTorqueParams
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import KalmanParams
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ProfileError
from hilctl_sim.closed_loop import Scenario, run_closed_loop
from tests.daemon.conftest import hilctl, summary_of

CT = "controller={kind: computed-torque}"


@pytest.mark.parametrize("kalman", [False, True], ids=["ideal-sensor", "kalman"])
def test_default_gains_track_the_nominal_case(kalman: bool) -> None:
    ctrl = build_controller(ComputedTorqueParams(), TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams(enabled=kalman))
    assert isinstance(ctrl, ComputedTorqueController)
    m = run_closed_loop(ctrl, Scenario(duration_s=6.0, q0=(0.5, 0.5))).metrics(settle_s=2.0)
    # measured: 3.8e-5 / 7.6e-5 rad with the ideal sensor, 1.2e-3 / 0.9e-3 rad behind the filter
    assert not m.diverged
    assert max(m.rmse_after_settle_rad) < (5e-3 if kalman else 2e-4), m.rmse_after_settle_rad
    assert max(m.max_abs_tau_cmd_nm) < 40.0  # the paper's tau_N is never needed


def test_exact_model_makes_the_error_the_designed_second_order_loop() -> None:
    """Started on q_d at rest while qdot_d(0) = 0.5 rad/s, the shoulder's error is e'' + 20 e' + 100 e = 0
    with e(0) = 0, e'(0) = -0.5: e(t) = -0.5 t exp(-10 t), peaking at t = 0.1 s at 0.5 * 0.1 / e."""
    traj = Sinusoid()
    q0 = tuple(float(v) for v in traj(0.0)[0])
    ctrl = build_controller(ComputedTorqueParams(), TwoLinkModel(), traj, 1e-3, KalmanParams(enabled=False))
    result = run_closed_loop(ctrl, Scenario(duration_s=1.0, q0=q0))
    e = np.abs(result.e[:, 0])
    k = int(np.argmax(e))
    # measured: 0.01813 at 0.100 s (the finite-difference velocity lags one sample)
    assert e[k] == pytest.approx(0.05 / np.e, rel=0.03)
    assert result.t[k] == pytest.approx(0.1, abs=0.01)
    assert e[-1] < 0.01 * e[k]


def test_only_the_reference_core_exists() -> None:
    with pytest.raises(ValidationError, match="core"):
        ComputedTorqueParams(core="compiled")  # type: ignore[arg-type]


def test_profile_picks_it_by_kind_and_checks_per_joint_gains() -> None:
    loaded = load_profile("sim-nominal", (CT,))
    assert isinstance(loaded.profile.controller, ComputedTorqueParams)
    with pytest.raises(ProfileError, match=r"controller\.kp: has 3 entries"):
        load_profile("sim-nominal", ("controller={kind: computed-torque, kp: [1, 2, 3]}",))


def test_daemon_runs_it_in_lockstep(tmp_path: Path) -> None:
    hil_env = {**os.environ, "HILCTL_STATE_DIR": str(tmp_path / "state")}
    args = ("run", "sim-nominal", "--lockstep", "--duration", "3", "--json", "--out", str(tmp_path), "--set", CT)
    proc = hilctl(*args, env=hil_env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary_of(proc)
    assert s["controller"] == "computed-torque" and s["faults"] == []
    assert max(s["max_abs_torque_nm"]) <= 40.0
    assert max(s["steady_rmse_rad"]) < 1e-3, s["steady_rmse_rad"]
