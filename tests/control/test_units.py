"""Unit tests of the control core's parts: fal, projection, RBF bound, Kalman filter, conditions,
parameter models, factory, and the MuJoCo plant against the analytic model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from hilctl.control import registry
from hilctl.control.conditions import gain_conditions, model_bounds, torque_budget, trajectory_torque
from hilctl.control.eso import FalEso, ellipsoid, fal, linear_poles, substeps_for
from hilctl.control.factory import build_controller
from hilctl.control.kalman import KalmanFrontEnd, make_joint_filter
from hilctl.control.model import TwoLinkModel, TwoLinkParams
from hilctl.control.params import (
    EsoRbfParams,
    KalmanParams,
    PidParams,
    RobustAdaptiveParams,
)
from hilctl.control.registry import ControllerParams
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError
from hilctl_sim.plant import MujocoArm

OFF = KalmanParams(enabled=False)


def test_fal_linear_zone_power_outside_and_continuous() -> None:
    assert fal(0.5, 0.4) == 0.5
    assert fal(-1.0, 0.1) == -1.0
    assert fal(16.0, 0.5) == pytest.approx(4.0)
    assert fal(-16.0, 0.5) == pytest.approx(-4.0)
    assert fal(1.0 + 1e-12, 0.7) == pytest.approx(1.0)


def test_eso_design_matches_spec_item5() -> None:
    A, S = ellipsoid(EsoRbfParams())
    assert math.sqrt(np.linalg.eigvalsh(A).max()) == pytest.approx(0.018, rel=0.01)
    assert pytest.approx(0.065, rel=0.01) == S
    half_axes = S * np.sqrt(np.diag(np.linalg.inv(A)))
    np.testing.assert_allclose(half_axes, [1100, 8.5, 6.5], rtol=0.01)
    np.testing.assert_allclose(linear_poles(EsoRbfParams()), -130.0, rtol=1e-3)


def test_substeps_auto_resolves_item17() -> None:
    assert substeps_for(EsoRbfParams(), 1e-3) == 1
    assert substeps_for(EsoRbfParams(l=200), 1e-2) >= 4
    assert substeps_for(EsoRbfParams(l=200, substeps=3), 1e-2) == 3
    with pytest.raises(ValidationError, match="substeps"):
        EsoRbfParams(substeps=0)


def test_eso_linear_zone_is_the_third_order_polynomial() -> None:
    """Inside |nu| <= 1 the Jacobian of the observer error has the characteristic polynomial."""
    p = EsoRbfParams(eso_projection=False)
    eso = FalEso(p, 1)
    x0 = (0.3, 0.1, 0.02)
    h = 1e-9
    J = np.zeros((3, 3))
    base = np.array(eso.deriv1(*x0, 0.3, 0.0))
    for j in range(3):
        x = list(x0)
        x[j] += h
        J[:, j] = (np.array(eso.deriv1(*x, 0.3, 0.0)) - base) / h
    coeffs = np.poly(J)
    k1, k2, k3 = p.eso_gains
    np.testing.assert_allclose(coeffs, [1, k1 * p.l, k2 * p.l**2, k3 * p.l**3], rtol=1e-4)


@pytest.mark.parametrize("seed", range(5))
def test_projection_never_increases_the_level_outside(seed: int) -> None:
    """On or beyond the ellipsoid the projected derivative has no outward component."""
    p = EsoRbfParams()
    eso = FalEso(p, 1)
    rng = np.random.default_rng(seed)
    A = eso.A
    for _ in range(200):
        d = rng.normal(size=3)
        x = d / math.sqrt(d @ A @ d) * eso.S * rng.uniform(1.0, 3.0)
        y = x[0] + rng.normal() * 1e-3
        dx = np.array(eso.deriv1(*x, y, rng.normal() * 100))
        assert dx @ A @ x <= 1e-9 * (abs(dx) @ abs(A @ x))
    x = np.array([0.5, 0.2, 0.0])  # inside: unchanged
    free = FalEso(EsoRbfParams(eso_projection=False), 1).deriv1(*x, 0.51, 3.0)
    assert eso.deriv1(*x, 0.51, 3.0) == free


def test_rescale_pulls_state_onto_ellipsoid() -> None:
    eso = FalEso(EsoRbfParams(), 2)
    x1, x2, x3 = [5000.0, 1.0], [50.0, 0.1], [1.0, 0.0]
    eso.rescale(x1, x2, x3)
    assert eso.level(x1[0], x2[0], x3[0]) == pytest.approx(eso.S)
    assert (x1[1], x2[1], x3[1]) == (1.0, 0.1, 0.0)


def test_nn_output_bounded_by_iota_tau_n_when_clipping() -> None:
    p = EsoRbfParams(nn_clip=True)
    ctrl = build_controller(p, TwoLinkModel(), Sinusoid(), 1e-3, OFF)
    ctrl.reset(0.0, np.array([0.5, 0.5]))
    ctrl.W[:] = 50.0  # far beyond the bound, as after a long excursion
    ctrl.compute(0.0, np.array([0.0, 1.0]))
    assert all(abs(v) <= 0.5 * 40 + 1e-12 for v in ctrl.nn_output())
    assert max(abs(v) for v in ctrl.nn_output()) == pytest.approx(20.0)


def test_nn_projection_stops_outward_adaptation() -> None:
    """At the bound with r pushing outward, the projected law leaves |W_i^T sigma| from growing."""
    p = EsoRbfParams(nn_clip=False, rho=0.0, core="reference")  # reads the reference's internals
    ctrl = build_controller(p, TwoLinkModel(), Sinusoid(), 1e-3, OFF)
    ctrl.reset(0.0, np.array([0.0, 1.0]))
    ctrl.compute(0.0, np.array([0.0, 1.0]))
    sig = ctrl._sig[0].copy()
    ctrl.W[:, 0] = sig * (25.0 / (sig @ sig))  # y_1 = 25 > iota tau_N = 20
    y0 = float(sig @ ctrl.W[:, 0])
    ctrl.chi[0] = 1.0  # r_1 > 0: the unprojected law would raise y_1
    tau = ctrl.compute(0.0, np.array([0.0, 1.0]))
    ctrl.advance(tau, 1e-3)
    assert float(sig @ ctrl.W[:, 0]) <= y0 + 1e-9


def test_kalman_front_end_equals_filterpy_step_by_step() -> None:
    kp = KalmanParams(sigma_a_rad_s2=3.0, sigma_q_rad=2e-3)
    fe = KalmanFrontEnd(2, 1e-2, kp)
    fe.reset([0.3, -0.2])
    ref = [make_joint_filter(kp, 1e-2, q0) for q0 in (0.3, -0.2)]
    rng = np.random.default_rng(1)
    for k in range(600):
        z = np.array([0.3 + 0.01 * k, -0.2]) + rng.normal(0, 2e-3, 2)
        pos, vel = fe.filter(z)
        fe.advance(1e-2)
        for i, f in enumerate(ref):
            f.update(z[i])
            assert pos[i] == pytest.approx(float(f.x[0, 0]), abs=1e-12)
            assert vel[i] == pytest.approx(float(f.x[1, 0]), abs=1e-10)
            f.predict()


def test_kalman_reduces_noise_and_filter_does_not_advance() -> None:
    fe = KalmanFrontEnd(1, 1e-3, KalmanParams(sigma_a_rad_s2=2.0, sigma_q_rad=1e-3))
    fe.reset([0.0])
    rng = np.random.default_rng(0)
    raw, filt = [], []
    for k in range(5000):
        t = k * 1e-3
        truth = math.sin(0.5 * t)
        z = truth + rng.normal(0, 1e-3)
        assert fe.filter([z]) == fe.filter([z])  # idempotent: no state moves in filter()
        pos, _ = fe.filter([z])
        fe.advance(1e-3)
        if k > 500:
            raw.append(z - truth)
            filt.append(pos[0] - truth)
    assert np.sqrt(np.mean(np.square(filt))) < 0.5 * np.sqrt(np.mean(np.square(raw)))


def test_gain_conditions_and_budget_match_spec_item12() -> None:
    b = model_bounds(TwoLinkModel())
    assert b.m_min == pytest.approx(0.084, abs=1e-3)
    assert b.m_max == pytest.approx(2.12, abs=1e-2)
    g = gain_conditions(EsoRbfParams(), Sinusoid(), b)
    assert g.ok and g.c33_alpha.ok and g.c34_k1.ok and g.c35_k2.ok and g.c36_k2_chi_bound.ok
    assert g.b_ov_max_rad_s == pytest.approx(29.8, abs=0.05)
    budget = torque_budget(EsoRbfParams(), Sinusoid(), b)
    assert not budget.ok
    assert budget.g1_nm[0] == pytest.approx(1800, rel=0.05)
    assert all(m.margin < -40 for m in budget.per_joint)
    experiment = EsoRbfParams(K1=(2, 2), K2=(6, 6), beta=9, alpha=3, l=200)
    c33 = gain_conditions(experiment, Sinusoid(offset_rad=(1.5, 0), phase_rad=(0, 0)), b).c33_alpha
    assert not c33.ok and c33.bound == pytest.approx(23.75)


def test_trajectory_torque_matches_spec_item13() -> None:
    nominal = trajectory_torque(TwoLinkModel(), Sinusoid(), 20.0, 40.0)
    assert nominal.ok and nominal.peak_nm[0] == pytest.approx(20.9, abs=0.1)
    both = trajectory_torque(TwoLinkModel(TwoLinkParams().scaled(1.5, 1.5)), Sinusoid(), 20.0, 40.0)
    assert not both.ok and both.peak_nm[0] == pytest.approx(46.6, abs=0.1)
    masses = trajectory_torque(TwoLinkModel(TwoLinkParams().scaled(1.5, 1.0)), Sinusoid(), 20.0, 40.0)
    assert masses.ok and masses.peak_nm[0] == pytest.approx(31.2, abs=0.1)
    with pytest.raises(ValueError):
        trajectory_torque(TwoLinkModel(), Sinusoid(), 0.0, 40.0)


def test_params_discriminated_forbid_extra_and_ranges() -> None:
    ta = TypeAdapter(ControllerParams)
    assert isinstance(ta.validate_python({"kind": "pid"}), PidParams)
    assert isinstance(ta.validate_python({"kind": "robust-adaptive"}), RobustAdaptiveParams)
    p = ta.validate_python({"kind": "eso-rbf", "K1": [2, 2]})
    assert isinstance(p, EsoRbfParams) and p.K1 == (2.0, 2.0) and p.K2 == (49.8, 49.8)
    with pytest.raises(ValidationError, match="gian"):
        ta.validate_python({"kind": "eso-rbf", "gian": 1})
    with pytest.raises(ValidationError, match="theta"):
        EsoRbfParams(theta=0.5)
    with pytest.raises(ValidationError, match="kind"):
        ta.validate_python({"kind": "lqr"})
    with pytest.raises(ValidationError):
        p.alpha = 3.0  # frozen


def test_factory_registry_labels_and_errors() -> None:
    m, ref = TwoLinkModel(), Sinusoid()
    ta = TypeAdapter(ControllerParams)
    labels = {k: build_controller(ta.validate_python({"kind": k}), m, ref, 1e-3, OFF).label for k in registry.kinds()}
    assert labels["robust-adaptive"] == "robust-adaptive (stand-in for ref. 38)"
    assert labels["eso-rbf"] == "eso-rbf"
    with pytest.raises(ValueError, match="K1 needs 2"):
        build_controller(EsoRbfParams(K1=(1.0,)), m, ref, 1e-3, OFF)
    with pytest.raises(ValueError, match="period_s"):
        build_controller(PidParams(), m, ref, 0.0, OFF)
    with pytest.raises(ValueError, match="kalman"):
        build_controller(RobustAdaptiveParams(velocity_source="kalman"), m, ref, 1e-3, OFF)


@pytest.mark.parametrize("kind", sorted(registry.kinds()))
def test_compute_does_not_advance_and_order_is_enforced(kind: str) -> None:
    params = TypeAdapter(ControllerParams).validate_python({"kind": kind})
    ctrl = build_controller(params, TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams())
    ctrl.reset(0.0, np.array([0.5, 0.5]))
    with pytest.raises(ControllerStateError):
        ctrl.advance(np.zeros(2), 1e-3)
    q = np.array([0.52, 0.47])
    tau = ctrl.compute(0.0, q)
    np.testing.assert_array_equal(ctrl.compute(0.0, q), tau)
    ctrl.advance(np.clip(tau, -40, 40), 1e-3)
    assert np.isfinite(ctrl.compute(1e-3, q)).all()
    tel = ctrl.telemetry()
    assert tel.xhat.shape == (2, 3) and np.isfinite(tel.xhat).all()
    # every built-in kind's velocity estimate is its observer's (or filter's) x2
    np.testing.assert_array_equal(tel.qdot_est, tel.xhat[:, 1])


@pytest.mark.parametrize("scale", [(1.0, 1.0), (1.5, 1.5), (1.5, 1.0)])
def test_mujoco_plant_equals_two_link_model(scale: tuple[float, float]) -> None:
    params = TwoLinkParams().scaled(*scale)
    arm, model = MujocoArm(params), TwoLinkModel(params)
    rng = np.random.default_rng(7)
    for _ in range(50):
        q, qd = rng.uniform(-math.pi, math.pi, 2), rng.uniform(-3, 3, 2)
        arm.set_state(q, qd)
        np.testing.assert_allclose(arm.mass_matrix(), model.M(q), atol=1e-12)
        np.testing.assert_allclose(arm.bias_forces(), model.C(q, qd) @ qd + model.G(q), atol=1e-12)
        M, C, _F, G = model.terms(q, qd)
        np.testing.assert_allclose(M, model.M(q), atol=1e-15)
        np.testing.assert_allclose(np.array(C) @ qd + G, arm.bias_forces(), atol=1e-12)
