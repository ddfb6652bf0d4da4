"""numba kernel of the continuous reading: plant, observer and adaptation as one RK4 loop.

The same equations as ``hilctl_sim.continuous``'s pure-Python path (which evaluates the reference
controllers' ``compute`` and MuJoCo's forward dynamics at every stage), for the 2-link arm, so
that a 30 s run costs a fraction of a second instead of ~8 s. The math is the controllers' own
``@jitable`` functions (``hilctl.control.jitable``) compiled through ``compiled.jit``: the plant's
M, C, F, G in closed form (``TwoLinkModel``'s coefficients, which MuJoCo's model equals to
round-off), the fal-ESO, the paper's controller (eq. 32's terms; eqs. 21 and 31 in continuous time
with the two-sided NN projection) and the robust-adaptive stand-in. ``tests/sim/test_continuous.py``
holds the two paths equal to ~1e-12.

Constants travel in two arrays: ``P`` (scalar blocks ``P_*``) and ``V`` (per joint, rows ``V_*``);
the state is [q, qdot, the controller's states in ``continuous_form``'s layout].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hilctl.control.compiled.jit import inline, kernel, to_fixed_tuple
from hilctl.control.eso import EsoConstants, eso_rates, solve2
from hilctl.control.eso_rbf import filtered_error, h_hat, projected_forcing
from hilctl.control.jitable import offsets
from hilctl.control.model import (
    Coefficients,
    two_link_coriolis,
    two_link_friction,
    two_link_gravity,
    two_link_mass,
)
from hilctl.control.robust_adaptive import Y_BETA, Y_LEN, Y_TH, Y_Z, RobustGains, robust_rates, robust_torque, sliding
from hilctl.control.trajectory import sinusoid

Arr = NDArray[np.float64]

#: controller kinds of the kernel
ESO_RBF, ROBUST = 0, 1

MODEL_LEN, ESO_LEN, GAINS_LEN = len(Coefficients._fields), len(EsoConstants._fields), len(RobustGains._fields)
# P: nominal model (the controller's), true plant (both ``Coefficients``), the fal-ESO
# (``EsoConstants``), then the controller's own: eso-rbf's a, alpha, rho, gamma, nn_clip or RobustGains
P_NOM, P_TRUE, P_ESO, P_CTRL, P_LEN = offsets(MODEL_LEN, MODEL_LEN, ESO_LEN, max(5, GAINS_LEN))
P_A, P_ALPHA, P_RHO, P_GAMMA, P_CLIP, _ = offsets(1, 1, 1, 1, 1, start=P_CTRL)

# V rows: the reference q_d,i = offset + amplitude sin(omega t + phase), gains, the actuator limit
V_AMP, V_OMEGA, V_PHASE, V_OFFSET, V_K1, V_K2, V_BOUND, V_LIM, V_LEN = offsets(1, 1, 1, 1, 1, 1, 1, 1)

# state: q, qdot, then the observer's x1, x2, x3 (2 each); eso-rbf's chi (2) and W (N x 2,
# row-major); the robust stand-in's y (robust_adaptive's Y_* layout) starts at S_X1
S_Q, S_QD, S_X1, S_X2, S_X3, S_CHI, S_W = offsets(2, 2, 2, 2, 2, 2)
S_Y = S_X1
THETA_LEN = Y_BETA - Y_TH  # the stand-in's theta-hat

# out columns of a recorded sample (2 joints each), then the NN norm
O_Q, O_QD, O_X2, O_TC, O_TA, O_CHI, O_NN, O_LEN = offsets(2, 2, 2, 2, 2, 2, 1)


@inline
def _nominal(P: Arr) -> tuple[float, ...]:
    """The controller's model block as the tuple ``Coefficients`` is (the jitable math unpacks it)."""
    return to_fixed_tuple(P[P_NOM:P_TRUE], MODEL_LEN)


@inline
def _true(P: Arr) -> tuple[float, ...]:
    """The true plant's block as ``Coefficients``."""
    return to_fixed_tuple(P[P_TRUE:P_ESO], MODEL_LEN)


@inline
def _eso(P: Arr) -> tuple[float, ...]:
    """The observer's block as ``EsoConstants``."""
    return to_fixed_tuple(P[P_ESO:P_CTRL], ESO_LEN)


@inline
def _gains(P: Arr) -> tuple[float, ...]:
    """The robust stand-in's block as ``RobustGains``."""
    return to_fixed_tuple(P[P_CTRL : P_CTRL + GAINS_LEN], GAINS_LEN)


@inline
def _reference(V: Arr, t: float, i: int) -> tuple[float, float, float]:
    """(q_d, qdot_d, qddot_d) of joint i at t (Sinusoid.sample)."""
    return sinusoid(V[V_AMP, i], V[V_OMEGA, i], V[V_PHASE, i], V[V_OFFSET, i], t)


@kernel
def _plant(P: Arr, x: Arr, ta0: float, ta1: float, w: Arr, dx: Arr) -> tuple[float, float]:
    """q' = qdot, qdot' = M^-1 (sat(tau) + w - C qdot - F - G) of the true arm; returns u of the ESO."""
    q0, q1, v0, v1 = x[S_Q], x[S_Q + 1], x[S_QD], x[S_QD + 1]
    tc = _true(P)
    C = two_link_coriolis(tc, q1, v0, v1)
    F = two_link_friction(tc, v0, v1)
    G = two_link_gravity(tc, q0, q1)
    f0 = ta0 + w[0] - (C[0][0] * v0 + C[0][1] * v1) - F[0] - G[0]
    f1 = ta1 + w[1] - (C[1][0] * v0 + C[1][1] * v1) - F[1] - G[1]
    dx[S_Q], dx[S_Q + 1] = v0, v1
    dx[S_QD], dx[S_QD + 1] = solve2(two_link_mass(tc, q1), f0, f1)
    nc = _nominal(P)
    n0, n1 = two_link_gravity(nc, q0, q1)
    return solve2(two_link_mass(nc, q1), ta0 - n0, ta1 - n1)


@inline
def _sat(V: Arr, tau: float, i: int) -> float:
    lim = V[V_LIM, i]
    return min(max(tau, -lim), lim)


@kernel
def _error(
    P: Arr, V: Arr, x: Arr, i: int, qd: float, vd: float, ad: float, x1dot: float
) -> tuple[float, float, float, float, float]:
    """Joint i's (e, Tanh e, r, vm, vc): a kernel of its own, compiled once for both joints."""
    ke, a, alpha, k2 = _eso(P), P[P_A], P[P_ALPHA], V[V_K2, i]
    return filtered_error(ke, x1dot, a, alpha, k2, x[S_Q + i], qd, vd, ad, x[S_X1 + i], x[S_X2 + i], x[S_CHI + i])


@kernel
def _eso_rbf(t: float, x: Arr, w: Arr, P: Arr, V: Arr, zmat: Arr, sig: Arr, dx: Arr, out: Arr) -> None:
    """The whole loop's rates with the paper's controller; tau, sat(tau) into out[O_TC], out[O_TA]."""
    N = zmat.shape[1]
    ke = _eso(P)
    alpha, rho = P[P_ALPHA], P[P_RHO]
    qd0, vd0, ad0 = _reference(V, t, 0)
    qd1, vd1, ad1 = _reference(V, t, 1)
    s1 = 1.0 + qd0 + qd1 + vd0 + vd1 + ad0 + ad1
    z2 = 1.0 + qd0 * qd0 + qd1 * qd1 + vd0 * vd0 + vd1 * vd1 + ad0 * ad0 + ad1 * ad1
    for i in range(2):
        xi, yi = x[S_X1 + i], x[S_X2 + i]
        s1 += xi + yi
        z2 += xi * xi + yi * yi
    ss = 0.0
    for j in range(N):
        sig[j] = math.exp(s1 * zmat[0, j] + z2 * zmat[1, j] + zmat[2, j])
        ss += sig[j] * sig[j]
    _e0, th0, r0, vm0, vc0 = _error(P, V, x, 0, qd0, vd0, ad0, 0.0)
    _e1, th1, r1, vm1, vc1 = _error(P, V, x, 1, qd1, vd1, ad1, 0.0)
    # h-hat (eq. 26) from the nominal model at the desired trajectory
    nc = _nominal(P)
    Mo, Co = two_link_mass(nc, qd1), two_link_coriolis(nc, qd1, vd0, vd1)
    Fo, Go = two_link_friction(nc, vd0, vd1), two_link_gravity(nc, qd0, qd1)
    vm, vc = (vm0, vm1), (vc0, vc1)
    for i in range(2):
        y = 0.0
        for j in range(N):
            y += sig[j] * x[S_W + 2 * j + i]
        nn = y
        if P[P_CLIP] != 0.0:
            nn = max(-V[V_BOUND, i], min(V[V_BOUND, i], nn))
        tau = V[V_K1, i] * x[S_CHI + i] - h_hat(Mo[i], Co[i], vm, vc, Fo[i], Go[i]) - nn
        out[O_TC + i] = tau
        out[O_TA + i] = _sat(V, tau, i)
        # eq. (31) with the two-sided projection: on the bound, the outward push sigma . W_i' is removed
        ri = r0 if i == 0 else r1
        if abs(y) >= V[V_BOUND, i]:
            ri = projected_forcing(ri, y, ss, rho)
        for j in range(N):
            k = S_W + 2 * j + i
            dx[k] = P[P_GAMMA] * (sig[j] * ri - rho * x[k])
    u0, u1 = _plant(P, x, out[O_TA], out[O_TA + 1], w, dx)
    for i in range(2):
        dx[S_X1 + i], dx[S_X2 + i], dx[S_X3 + i] = eso_rates(
            ke, x[S_X1 + i], x[S_X2 + i], x[S_X3 + i], x[S_Q + i], u0 if i == 0 else u1
        )
    dx[S_CHI] = alpha * th0 - V[V_K1, 0] * r0 - V[V_K2, 0] * x[S_CHI]
    dx[S_CHI + 1] = alpha * th1 - V[V_K1, 1] * r1 - V[V_K2, 1] * x[S_CHI + 1]


@kernel
def _robust(t: float, x: Arr, w: Arr, P: Arr, V: Arr, dx: Arr, out: Arr) -> None:
    """The whole loop's rates with the robust-adaptive stand-in (velocity from its ESO's x2)."""
    ke, gains = _eso(P), _gains(P)
    qd0, vd0, ad0 = _reference(V, t, 0)
    qd1, vd1, ad1 = _reference(V, t, 1)
    qf, v = (x[S_Q], x[S_Q + 1]), (x[S_X2], x[S_X2 + 1])
    qd, vd, ad = (qd0, qd1), (vd0, vd1), (ad0, ad1)
    s, Y = sliding(gains, qf, v, qd, vd, ad)
    f = two_link_friction(_nominal(P), v[0], v[1])
    theta, beta = to_fixed_tuple(x[S_Y + Y_TH : S_Y + Y_BETA], THETA_LEN), x[S_Y + Y_BETA]
    for i in range(2):
        tau = robust_torque(Y[i], theta, f[i], qf[i] - qd[i], v[i] - vd[i], s[i], x[S_Y + Y_Z + i], gains, beta)
        out[O_TC + i] = tau
        out[O_TA + i] = _sat(V, tau, i)
    u = _plant(P, x, out[O_TA], out[O_TA + 1], w, dx)
    robust_rates(ke, gains, 1.0, qf, u, v, qd, vd, ad, x[S_Y : S_Y + Y_LEN], dx[S_Y : S_Y + Y_LEN])


@kernel
def _rates(kind: int, t: float, x: Arr, w: Arr, P: Arr, V: Arr, zmat: Arr, sig: Arr, dx: Arr, out: Arr) -> None:
    if kind == ESO_RBF:
        _eso_rbf(t, x, w, P, V, zmat, sig, dx, out)
    else:
        _robust(t, x, w, P, V, dx, out)


@kernel
def integrate(
    kind: int,
    x: Arr,
    P: Arr,
    V: Arr,
    zmat: Arr,
    wdist: Arr,
    t_arr: Arr,
    steps_per_sample: int,
    sub: int,
    physics_s: float,
    period_s: float,
    diverge: float,
    rec: Arr,
) -> tuple[int, float]:
    """Record a row of ``rec`` at each sample instant, then RK4 over its physics steps.

    ``wdist`` holds the torque noise of every physics step (held over its sub-steps). Returns
    (samples recorded, the time it diverged at or -1): non-finite values or |q|, |qdot| >= diverge.
    """
    m = x.shape[0]
    h = physics_s / sub
    sig = np.empty(max(zmat.shape[1], 1))
    ka, kb, kc, kd = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    tmp = np.empty(m)
    out = np.empty(O_LEN)
    w0 = np.zeros(2)
    N = zmat.shape[1]
    for k in range(t_arr.shape[0]):
        t = t_arr[k]
        _rates(kind, t, x, w0, P, V, zmat, sig, ka, out)
        ok = True
        for i in range(2):
            qd, _, _ = _reference(V, t, i)
            rec[k, O_Q + i], rec[k, O_QD + i], rec[k, O_X2 + i] = x[S_Q + i], qd, x[S_X2 + i] - x[S_QD + i]
            rec[k, O_TC + i], rec[k, O_TA + i] = out[O_TC + i], out[O_TA + i]
            rec[k, O_CHI + i] = x[S_CHI + i] if kind == ESO_RBF else 0.0
            ok = ok and math.isfinite(out[O_TC + i])
        nn = 0.0
        if kind == ESO_RBF:
            for j in range(2 * N):
                nn += x[S_W + j] * x[S_W + j]
        rec[k, O_NN] = math.sqrt(nn)
        for i in range(m):
            ok = ok and math.isfinite(x[i])
        if not ok:
            return k + 1, t
        for j in range(steps_per_sample):
            tj = t + j * physics_s
            w = wdist[k * steps_per_sample + j]
            for s in range(sub):
                ts = tj + s * h
                _rates(kind, ts, x, w, P, V, zmat, sig, ka, out)
                for i in range(m):
                    tmp[i] = x[i] + 0.5 * h * ka[i]
                _rates(kind, ts + 0.5 * h, tmp, w, P, V, zmat, sig, kb, out)
                for i in range(m):
                    tmp[i] = x[i] + 0.5 * h * kb[i]
                _rates(kind, ts + 0.5 * h, tmp, w, P, V, zmat, sig, kc, out)
                for i in range(m):
                    tmp[i] = x[i] + h * kc[i]
                _rates(kind, ts + h, tmp, w, P, V, zmat, sig, kd, out)
                for i in range(m):
                    x[i] = x[i] + (h / 6.0) * (ka[i] + 2.0 * kb[i] + 2.0 * kc[i] + kd[i])
        for i in range(m):
            if not math.isfinite(x[i]) or (i < S_X1 and not abs(x[i]) < diverge):
                return k + 1, t + period_s
    return t_arr.shape[0], -1.0
