"""The continuous reading: the controller evaluated inside the plant's ODE at every RK4 stage.

The paper's Simulink loop has no sample: plant, observer, chi and W are one ODE, so the torque
changes within a step as the states do. Here one fixed-step RK4 integrates all of them together
(step ``step_s``; ``tests/sim/test_continuous.py`` checks that halving it changes the windowed
metrics by < 1 %). At each stage the reference (pure-Python) controller's ``compute`` gives tau
from the stage's states, MuJoCo's forward dynamics the plant's acceleration under sat(tau) + w,
and the controller's own right-hand side (``FalEso.deriv``, eq. 21, eq. 31 with its two-sided
projection; the stand-in's ``_deriv``) the states' rates. The torque noise w is held over each
physics step of the profile (1 ms), as in the other readings.

That pure-Python path (``compiled=False``) is the definition; by default the same loop runs as
one numba kernel (``hilctl_sim.continuous_kernel``: ~8 s of a 30 s run become ~0.2 s), held equal
to it by the tests.

Sampled filters (the Kalman front end, PID at 100 Hz) have no continuous form: ``NotContinuous``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import mujoco
import numpy as np

from hilctl.control.base import Controller
from hilctl.control.eso import observer_input
from hilctl.control.eso_rbf import EsoRbfController, rbf_matrix
from hilctl.control.model import TwoLinkModel, TwoLinkParams
from hilctl.control.robust_adaptive import RobustAdaptiveController
from hilctl_sim.closed_loop import Arr, ClosedLoopResult, Scenario
from hilctl_sim.plant import MujocoArm

#: RK4 step of the continuous reading: halving it to 0.25 ms moves no windowed metric by 1 %
DEFAULT_STEP_S = 0.5e-3

#: a controller's continuous form: its initial states, tau(t, q, x) (sets the states it reads) and
#: x'(q, tau_applied) (the rates at the states the last tau set)
Torque = Callable[[float, Arr, Arr], Arr]
Rates = Callable[[Arr, Arr], Arr]


class NotContinuous(ValueError):
    """The controller or its front end is sampled by nature: it has no continuous reading."""


def _eso_rbf(ctrl: EsoRbfController) -> tuple[Arr, Torque, Rates]:
    """The paper's controller: [x1, x2, x3, chi, W] and eq. (13) with (16), (21), (31) with projection."""
    n, p = ctrl.n, ctrl.params
    N = p.n_neurons
    K1, K2, alpha, rho, gamma = ctrl.K1, ctrl.K2, p.alpha, p.rho, p.gamma
    bound = ctrl.nn_bound

    def torque(t: float, q: Arr, x: Arr) -> Arr:
        ctrl.x1, ctrl.x2, ctrl.x3 = x[0:n].tolist(), x[n : 2 * n].tolist(), x[2 * n : 3 * n].tolist()
        ctrl.chi = x[3 * n : 4 * n].tolist()
        ctrl.W[:] = x[4 * n :].reshape(N, n)
        return np.array(ctrl.compute(t, q), dtype=float)

    def rates(q: Arr, tau_a: Arr) -> Arr:
        qf = q.tolist()
        d1, d2, d3 = ctrl.eso.deriv(ctrl.x1, ctrl.x2, ctrl.x3, qf, observer_input(ctrl.model, qf, tau_a))
        r, th, chi = ctrl._last["r"], ctrl._last["th"], ctrl.chi
        dchi = [alpha * th[i] - K1[i] * r[i] - K2[i] * chi[i] for i in range(n)]
        sigma, W = ctrl._sig[0], ctrl.W
        wdot = sigma[:, None] * np.array(r) - rho * W  # eq. (31) before the projection
        y = sigma @ W
        for i in range(n):
            if abs(y[i]) >= bound[i]:
                push = float(sigma @ wdot[:, i])
                if math.copysign(1.0, y[i]) * push > 0.0:
                    wdot[:, i] -= sigma * push / float(sigma @ sigma)
        wdot *= gamma
        return np.concatenate([d1 + d2 + d3 + dchi, wdot.ravel()])

    x0 = np.concatenate([ctrl.x1, ctrl.x2, ctrl.x3, ctrl.chi, ctrl.W.ravel()])
    return x0, torque, rates


def _robust(ctrl: RobustAdaptiveController) -> tuple[Arr, Torque, Rates]:
    """The stand-in: [x1, x2, x3, theta, beta, z] and its own right-hand side ``_deriv``."""

    def torque(t: float, q: Arr, x: Arr) -> Arr:
        y = x.tolist()
        ctrl.x1, ctrl.x2, ctrl.x3 = y[0:2], y[2:4], y[4:6]
        ctrl.theta, ctrl.beta_hat, ctrl.z = y[6:11], y[11], y[12:14]
        return np.array(ctrl.compute(t, q), dtype=float)

    def rates(q: Arr, tau_a: Arr) -> Arr:
        y = ctrl.x1 + ctrl.x2 + ctrl.x3 + ctrl.theta + [ctrl.beta_hat] + ctrl.z
        return np.array(ctrl._deriv(y, observer_input(ctrl.model, q.tolist(), tau_a)))

    x0 = np.array(ctrl.x1 + ctrl.x2 + ctrl.x3 + ctrl.theta + [ctrl.beta_hat] + ctrl.z)
    return x0, torque, rates


def continuous_form(ctrl: Controller) -> tuple[Arr, Torque, Rates]:
    """The controller's continuous form, or ``NotContinuous`` saying why it has none."""
    kalman = getattr(ctrl, "kf", None)
    if kalman is not None and kalman.enabled:
        raise NotContinuous("the Kalman front end is a sampled filter: no continuous reading")
    if isinstance(ctrl, EsoRbfController):
        if ctrl.params.velocity_error != "x2":
            raise NotContinuous("velocity_error=x1dot is defined on the sampled observer only")
        return _eso_rbf(ctrl)
    if isinstance(ctrl, RobustAdaptiveController):
        return _robust(ctrl)
    raise NotContinuous(f"{ctrl.label} is a sampled controller: no continuous reading")


def run_continuous(
    ctrl: Controller,
    scenario: Scenario,
    nominal: TwoLinkParams | None = None,
    step_s: float = DEFAULT_STEP_S,
    compiled: bool = True,
) -> ClosedLoopResult:
    """Integrate plant and controller as one ODE; rows at the scenario's sample instants.

    ``compiled``: the numba kernel for the 2-link controllers it knows (else, or when False, the
    pure-Python path through ``compute`` and MuJoCo).
    """
    if compiled and isinstance(getattr(ctrl, "model", None), TwoLinkModel):
        return _run_kernel(ctrl, scenario, nominal, step_s)
    plant = MujocoArm(scenario.plant_params(nominal), scenario.physics_dt_s)
    m, d = plant.model, plant.data
    n = plant.n
    q0 = np.array(scenario.q0, dtype=float)
    ctrl.reset(0.0, q0)
    x_ctrl, torque, rates = continuous_form(ctrl)
    lim = None if scenario.saturation_nm is None else np.broadcast_to(np.asarray(scenario.saturation_nm, float), n)
    dist = scenario.disturbance
    rng = np.random.default_rng(scenario.seed)
    physics = scenario.physics_dt_s
    sub = max(1, round(physics / step_s))
    h = physics / sub
    w = np.zeros(n)

    def stage(t: float, x: Arr) -> tuple[Arr, Arr, Arr]:
        """(x', tau, tau_a) of the whole loop at (t, x): plant, observer and adaptation together."""
        q, v = x[:n], x[n : 2 * n]
        tau = torque(t, q, x[2 * n :])
        tau_a = np.clip(tau, -lim, lim) if lim is not None else tau
        d.qpos[:], d.qvel[:] = q, v
        d.qfrc_applied[:] = tau_a + w
        mujoco.mj_forward(m, d)
        return np.concatenate([v, d.qacc, rates(q, tau_a)]), tau, tau_a

    period = 1.0 / scenario.rate_hz
    steps_per_sample = round(period / physics)
    n_samples = round(scenario.duration_s * scenario.rate_hz)
    out = {k: np.full((n_samples, n), np.nan) for k in ("q", "q_d", "e", "v", "tc", "ta", "chi")}
    nn = np.full(n_samples, np.nan)
    t_arr: Arr = np.arange(n_samples, dtype=np.float64) * period
    x = np.concatenate([q0, np.zeros(n), x_ctrl])
    diverged_at: float | None = None
    done = 0
    wall0 = time.perf_counter()
    with np.errstate(all="ignore"):
        for k in range(n_samples):
            t = float(t_arr[k])
            try:
                _, tau, tau_a = stage(t, x)
            except (OverflowError, FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError):
                diverged_at = t
                break
            tel = ctrl.telemetry()
            q = x[:n]
            out["q"][k], out["q_d"][k], out["e"][k] = q, tel.q_d, q - tel.q_d
            out["v"][k] = tel.xhat[:, 1] - x[n : 2 * n]
            out["tc"][k], out["ta"][k], out["chi"][k] = tau, tau_a, tel.chi
            nn[k] = tel.nn_norm
            done = k + 1
            if not (np.isfinite(tau).all() and np.isfinite(x).all()):
                diverged_at = t
                break
            for j in range(steps_per_sample):
                tj = t + j * physics
                if dist is not None and tj >= dist.start_s:
                    w = dist.factor * rng.normal(dist.mean_nm, math.sqrt(dist.variance_nm2), n)
                else:
                    w = np.zeros(n)
                for s in range(sub):
                    ts = tj + s * h
                    a = stage(ts, x)[0]
                    b = stage(ts + 0.5 * h, x + 0.5 * h * a)[0]
                    c = stage(ts + 0.5 * h, x + 0.5 * h * b)[0]
                    e = stage(ts + h, x + h * c)[0]
                    x = x + (h / 6.0) * (a + 2.0 * b + 2.0 * c + e)
            if not np.all(np.abs(x[: 2 * n]) < scenario.diverge_rad) or not np.isfinite(x).all():
                diverged_at = t + period
                break
    wall = time.perf_counter() - wall0
    return ClosedLoopResult.from_samples(ctrl.label, scenario, t_arr, out, nn, done, diverged_at, wall)


def _constants(ctrl: Controller, plant: TwoLinkParams, lim: Arr) -> tuple[int, Arr, Arr, Arr]:
    """(kind, P, V, zmat) of the kernel for ``ctrl`` (whose continuous form exists), from the
    controller's public constants."""
    from hilctl_sim import continuous_kernel as ck

    assert isinstance(ctrl, (EsoRbfController, RobustAdaptiveController))
    P, V = np.zeros(ck.P_LEN), np.zeros((ck.V_LEN, 2))
    model = ctrl.model
    assert isinstance(model, TwoLinkModel)
    P[ck.P_NA : ck.P_NVISC + 1] = model.coefficients
    P[ck.P_TA : ck.P_TVISC + 1] = TwoLinkModel(plant).coefficients
    k = ctrl.eso.k  # the observer's constants by name (EsoConstants)
    P[ck.P_L2 : ck.P_TH3 + 1] = (k.l2, k.c1, k.c2, k.c3, k.b_f, k.th1, k.th2, k.th3)
    P[ck.P_A00 : ck.P_A22 + 1] = (k.a00, k.a01, k.a02, k.a11, k.a12, k.a22)
    P[ck.P_S2 : ck.P_PROJECT + 1] = (k.S2, k.r2_inside, k.project)
    traj = ctrl.trajectory
    V[ck.V_AMP], V[ck.V_OMEGA] = traj.amplitude_rad, traj.omega_rad_s
    V[ck.V_PHASE], V[ck.V_OFFSET], V[ck.V_LIM] = traj.phase_rad, traj.offset_rad, lim
    if isinstance(ctrl, EsoRbfController):
        p = ctrl.params
        P[ck.P_A : ck.P_CLIP + 1] = (ctrl.a, p.alpha, p.rho, p.gamma, float(p.nn_clip))
        V[ck.V_K1], V[ck.V_K2], V[ck.V_BOUND] = ctrl.K1, ctrl.K2, ctrl.nn_bound
        return ck.ESO_RBF, P, V, np.ascontiguousarray(rbf_matrix(p, ctrl.n))
    P[ck.P_LAM : ck.P_GZ + 1] = ctrl.gains  # (Lambda, Kp, Kd, Kr, K_beta, Gamma_q, Gamma_z): RobustGains
    return ck.ROBUST, P, V, np.zeros((3, 0))


def _run_kernel(ctrl: Controller, scenario: Scenario, nominal: TwoLinkParams | None, step_s: float) -> ClosedLoopResult:
    """``run_continuous`` through the numba kernel: the same rows, draws and divergence rule."""
    from hilctl_sim import continuous_kernel as ck

    n = 2
    q0 = np.array(scenario.q0, dtype=float)
    if ctrl.n != n or len(q0) != n:
        raise ValueError(f"controller has {ctrl.n} joints, the continuous kernel's plant {n}, q0 {len(q0)}")
    ctrl.reset(0.0, q0)
    x_ctrl, _, _ = continuous_form(ctrl)  # NotContinuous for what has none
    lim = np.full(n, np.inf)
    if scenario.saturation_nm is not None:
        lim = np.broadcast_to(np.asarray(scenario.saturation_nm, float), n).copy()
    kind, P, V, zmat = _constants(ctrl, scenario.plant_params(nominal), lim)
    physics = scenario.physics_dt_s
    sub = max(1, round(physics / step_s))
    period = 1.0 / scenario.rate_hz
    steps = round(period / physics)
    n_samples = round(scenario.duration_s * scenario.rate_hz)
    t_arr: Arr = np.arange(n_samples, dtype=np.float64) * period
    wdist = np.zeros((n_samples * steps, n))
    dist = scenario.disturbance
    if dist is not None:
        tj = (t_arr[:, None] + np.arange(steps) * physics).ravel()
        on = tj >= dist.start_s
        draws = np.random.default_rng(scenario.seed).normal(dist.mean_nm, math.sqrt(dist.variance_nm2), (on.sum(), n))
        wdist[on] = dist.factor * draws
    x = np.concatenate([q0, np.zeros(n), x_ctrl])
    rec = np.full((n_samples, ck.O_LEN), np.nan)
    wall0 = time.perf_counter()
    with np.errstate(all="ignore"):
        done, at = ck.integrate(
            kind, x, P, V, zmat, wdist, t_arr, steps, sub, physics, period, scenario.diverge_rad, rec
        )
    wall = time.perf_counter() - wall0
    q, q_d = rec[:, ck.O_Q : ck.O_Q + n], rec[:, ck.O_QD : ck.O_QD + n]
    out = {
        "q": q,
        "q_d": q_d,
        "e": q - q_d,
        "v": rec[:, ck.O_X2 : ck.O_X2 + n],
        "tc": rec[:, ck.O_TC : ck.O_TC + n],
        "ta": rec[:, ck.O_TA : ck.O_TA + n],
        "chi": rec[:, ck.O_CHI : ck.O_CHI + n],
    }
    diverged_at = None if at < 0 else float(at)
    return ClosedLoopResult.from_samples(ctrl.label, scenario, t_arr, out, rec[:, ck.O_NN], done, diverged_at, wall)
