"""The issue's closed-loop scenarios on the MuJoCo arm (SPEC "Scenarios"), asserting what is true."""

from __future__ import annotations

import numpy as np
import pytest

from hilctl.config.plant import PAPER_TORQUE_NOISE as PAPER_NOISE
from hilctl.config.plant import GaussianTorqueNoise
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import (
    EsoRbfParams,
    KalmanParams,
    PidParams,
    RobustAdaptiveParams,
)
from hilctl.control.registry import ControllerParams
from hilctl.control.trajectory import Sinusoid
from hilctl_sim.closed_loop import ClosedLoopResult, Scenario, run_closed_loop

OFF = KalmanParams(enabled=False)
PAPER_REF = Sinusoid()
EXPERIMENT_REF = Sinusoid(phase_rad=(0.0, 0.0), offset_rad=(1.5, 0.0))
EXPERIMENT = {"rate_hz": 100.0, "q0": (1.5, 0.0), "sensor_noise_std_rad": 1e-3, "saturation_nm": 40.0}
NON_IDEAL = {"saturation_nm": 40.0, "disturbance": PAPER_NOISE}


def run(
    params: ControllerParams, scenario: Scenario, ref: Sinusoid = PAPER_REF, kalman: KalmanParams = OFF
) -> ClosedLoopResult:
    ctrl = build_controller(params, TwoLinkModel(), ref, 1.0 / scenario.rate_hz, kalman)
    return run_closed_loop(ctrl, scenario)


@pytest.fixture(scope="module")
def nominal_100s() -> ClosedLoopResult:
    return run(EsoRbfParams(), Scenario(duration_s=100.0))


def test_nominal_proposed_tracks_within_40nm(nominal_100s: ClosedLoopResult) -> None:
    r = nominal_100s
    first20 = r.t < 20.0
    assert not r.diverged
    assert np.abs(r.tau_cmd[first20]).max() <= 40.0
    assert np.abs(r.tau_cmd[first20]).max() < 30.0  # SPEC item 14: about 28 Nm
    settled = first20 & (r.t >= 2.0)
    rmse = np.sqrt((r.e[settled] ** 2).mean(axis=0))
    assert (rmse < 2e-3).all(), rmse
    assert np.abs(r.vel_est_error[settled]).max() < 0.05  # ESO velocity against MuJoCo's qdot


def test_nominal_weight_norm_bounded_and_settling(nominal_100s: ClosedLoopResult) -> None:
    w, t = nominal_100s.nn_norm, nominal_100s.t
    assert np.isfinite(w).all() and w.max() < 10.0
    late = w[t >= 80.0]
    assert late.max() - late.min() < 0.1 * max(w.max(), 1e-9)
    assert abs(w[-1] - w[t >= 90.0][0]) < 0.05


def test_paper_literal_zero_observer_start_has_the_item14_transient() -> None:
    r = run(EsoRbfParams(observer_init="zero"), Scenario(duration_s=3.0))
    assert not r.diverged
    assert np.abs(r.tau_cmd[r.t < 0.3]).max() > 80.0


def test_nominal_robust_stand_in_tracks() -> None:
    r = run(RobustAdaptiveParams(), Scenario(duration_s=20.0))
    m = r.metrics()
    assert not m.diverged
    assert max(m.rmse_after_settle_rad) < 0.05
    assert np.abs(r.e[r.t >= 15.0]).max() < 0.01


@pytest.mark.parametrize(
    "params", [EsoRbfParams(b_f=200.0), RobustAdaptiveParams(b_f=200.0)], ids=["eso-rbf", "robust-adaptive"]
)
def test_non_ideal_as_written_saturates_but_never_exceeds_40(params: ControllerParams) -> None:
    """SPEC item 13: m and l x1.5 need more than 40 Nm; nobody tracks, the actuator limit holds."""
    r = run(params, Scenario(duration_s=20.0, mass_scale=1.5, length_scale=1.5, **NON_IDEAL))
    assert len(r.t) > 0
    assert np.abs(r.tau_applied).max() <= 40.0
    assert r.diverged or (np.isfinite(r.q).all() and np.isfinite(r.tau_cmd).all())
    m = r.metrics()
    assert max(m.max_abs_tau_cmd_nm) > 40.0  # the controller asks for more than it gets
    assert max(m.rmse_after_settle_rad) > 0.1  # and cannot track, as item 13 predicts


def test_masses_only_proposed_tracks_within_40() -> None:
    r = run(EsoRbfParams(b_f=200.0), Scenario(duration_s=30.0, mass_scale=1.5, **NON_IDEAL))
    m = r.metrics()
    assert not m.diverged
    assert max(m.max_abs_tau_applied_nm) <= 40.0
    assert max(m.rmse_after_settle_rad) < 0.05
    assert np.abs(r.e[(r.t >= 2.0) & (r.t < 15.0)]).max() < 0.1  # before the disturbance
    assert np.abs(r.e[r.t >= 15.0]).max() < 0.25  # its 5 Nm mean step at 15 s: ~0.16 rad on joint 2
    assert np.abs(r.e[r.t >= 20.0]).max() < 0.1  # and recovered
    assert np.isfinite(r.nn_norm).all() and r.nn_norm.max() < 50.0


def test_pid_with_kalman_at_100hz_under_sensor_noise() -> None:
    scen = Scenario(duration_s=20.0, **EXPERIMENT)
    with_kf = run(PidParams(), scen, EXPERIMENT_REF, KalmanParams())
    raw = run(PidParams(), scen, EXPERIMENT_REF, OFF)
    m = with_kf.metrics()
    assert not m.diverged and max(m.max_abs_tau_applied_nm) <= 40.0
    assert max(m.rmse_after_settle_rad) < 0.2
    settled = with_kf.t >= 2.0
    v_kf = np.sqrt((with_kf.vel_est_error[settled] ** 2).mean())
    v_raw = np.sqrt((raw.vel_est_error[raw.t >= 2.0] ** 2).mean())
    assert v_kf < 0.5 * v_raw  # the filter's velocity beats differencing the noisy positions


def test_proposed_at_100hz_with_l200_stays_finite() -> None:
    """SPEC item 17: with RK4 sub-steps the stiff 100 Hz observer stays bounded."""
    p = EsoRbfParams(l=200.0)
    scen = Scenario(duration_s=10.0, **EXPERIMENT)
    r = run(p, scen, EXPERIMENT_REF, KalmanParams())
    m = r.metrics()
    assert not m.diverged and np.isfinite(r.vel_est_error).all()
    assert max(m.rmse_after_settle_rad) < 0.05


def test_scenario_rejects_a_rate_that_does_not_fit_the_physics_step() -> None:
    with pytest.raises(ValueError, match="rate_hz=300"):
        Scenario(rate_hz=300.0)
    with pytest.raises(ValueError, match="unknown_key|extra"):
        Scenario(unknown_key=1)  # type: ignore[call-arg]


def test_harness_is_seeded_and_saturates_after_the_controller() -> None:
    scen = Scenario(
        duration_s=2.0,
        rate_hz=100.0,
        sensor_noise_std_rad=1e-3,
        saturation_nm=5.0,
        disturbance=GaussianTorqueNoise(mean_nm=5.0, variance_nm2=5.0, start_s=1.0),
        seed=3,
    )
    a, b = run(PidParams(), scen), run(PidParams(), scen)
    np.testing.assert_array_equal(a.q, b.q)
    c = run(PidParams(), scen.model_copy(update={"seed": 4}))
    assert not np.array_equal(a.q, c.q)
    assert np.abs(a.tau_applied).max() <= 5.0 < np.abs(a.tau_cmd).max()
    np.testing.assert_array_equal(a.tau_applied, np.clip(a.tau_cmd, -5.0, 5.0))
