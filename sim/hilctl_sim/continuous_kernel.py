"""numba kernel of the continuous reading: plant, observer and adaptation as one RK4 loop.

The same equations as ``hilctl_sim.continuous``'s pure-Python path (which evaluates the reference
controllers' ``compute`` and MuJoCo's forward dynamics at every stage), written out for the 2-link
arm so that a 30 s run costs a fraction of a second instead of ~8 s: the plant's M, C, F, G in
closed form (``TwoLinkModel``'s coefficients, which MuJoCo's model equals to round-off), the
paper's controller (eq. 13 with projection 16, eqs. 20-21, 26, 29-32 with the two-sided NN
projection) and the robust-adaptive stand-in. ``tests/sim/test_continuous.py`` holds the two
paths equal to ~1e-12.

Constants travel in two arrays: ``P`` (scalars, slots ``P_*``) and ``V`` (per joint, rows ``V_*``);
the state is [q, qdot, the controller's states in ``continuous_form``'s layout].
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

import hilctl.control.compiled  # noqa: F401  # imports numba lean (without its scipy/cffi probes)

Arr = NDArray[np.float64]
F = TypeVar("F", bound=Callable[..., Any])

#: controller kinds of the kernel
ESO_RBF, ROBUST = 0, 1

# P: nominal model (the controller's), true plant, fal-ESO, then the controller's own
P_NA, P_NB, P_NC, P_NG1, P_NG2, P_NVISC = 0, 1, 2, 3, 4, 5
P_TA, P_TB, P_TC, P_TG1, P_TG2, P_TVISC = 6, 7, 8, 9, 10, 11
P_L2, P_C1, P_C2, P_C3, P_BF, P_TH1, P_TH2, P_TH3 = 12, 13, 14, 15, 16, 17, 18, 19
P_A00, P_A01, P_A02, P_A11, P_A12, P_A22, P_S2, P_R2IN, P_PROJECT = 20, 21, 22, 23, 24, 25, 26, 27, 28
P_A, P_ALPHA, P_RHO, P_GAMMA, P_CLIP = 29, 30, 31, 32, 33  # eso-rbf
P_LAM, P_KP, P_KD, P_KR, P_KBETA, P_GQ, P_GZ = 29, 30, 31, 32, 33, 34, 35  # robust-adaptive
P_LEN = 36

# V rows: the reference q_d,i = offset + amplitude sin(omega t + phase), gains, the actuator limit
V_AMP, V_OMEGA, V_PHASE, V_OFFSET, V_K1, V_K2, V_BOUND, V_LIM = 0, 1, 2, 3, 4, 5, 6, 7
V_LEN = 8

# controller states after [q, qdot]: x1, x2, x3 (2 each), then chi (2) and W (N x 2, row-major)
# for eso-rbf, theta (5), beta-hat and z (2) for robust-adaptive
S_X1, S_X2, S_X3, S_CHI, S_W = 4, 6, 8, 10, 12
S_TH, S_BETA, S_Z = 10, 15, 16

# out columns of a recorded sample (2 joints each), then the NN norm
O_Q, O_QD, O_X2, O_TC, O_TA, O_CHI, O_NN = 0, 2, 4, 6, 8, 10, 12
O_LEN = 13


def _jit(fn: F) -> F:
    """``njit(cache=True)``, or per-process compiling where no cache folder is writable."""
    import numba

    try:
        return cast(F, numba.njit(cache=True)(fn))
    except RuntimeError as exc:
        warnings.warn(f"numba cache unavailable ({exc}); the continuous kernel compiles per process", stacklevel=2)
        return cast(F, numba.njit(fn))


@_jit
def _eso1(P: Arr, x: float, y: float, z: float, meas: float, u: float) -> tuple[float, float, float]:
    """One joint's fal-ESO rates (FalEso.deriv1), projected on the ellipsoid when pushing out."""
    nu = P[P_L2] * (meas - x)
    if -1.0 <= nu <= 1.0:
        g1 = g2 = g3 = nu
    else:
        m = -nu if nu < 0.0 else nu
        g1 = math.copysign(m ** P[P_TH1], nu)
        g2 = math.copysign(m ** P[P_TH2], nu)
        g3 = math.copysign(m ** P[P_TH3], nu)
    a = y + P[P_C1] * g1
    b = P[P_BF] * z + u + P[P_C2] * g2
    c = P[P_C3] * g3
    if P[P_PROJECT] == 0.0 or x * x + y * y + z * z < P[P_R2IN]:
        return a, b, c
    n0 = P[P_A00] * x + P[P_A01] * y + P[P_A02] * z
    n1 = P[P_A01] * x + P[P_A11] * y + P[P_A12] * z
    n2 = P[P_A02] * x + P[P_A12] * y + P[P_A22] * z
    if x * n0 + y * n1 + z * n2 < P[P_S2]:
        return a, b, c
    dn = a * n0 + b * n1 + c * n2
    if dn <= 0.0:
        return a, b, c
    k = dn / (n0 * n0 + n1 * n1 + n2 * n2)
    return a - k * n0, b - k * n1, c - k * n2


@_jit
def _solve_m(P: Arr, o: int, q1: float, b0: float, b1: float) -> tuple[float, float]:
    """M(q)^-1 b of the 2-link model whose coefficients start at slot ``o``."""
    c2 = math.cos(q1)
    m11 = P[o] + 2.0 * P[o + 1] * c2
    m12 = P[o + 2] + P[o + 1] * c2
    m22 = P[o + 2]
    det = m11 * m22 - m12 * m12
    return (m22 * b0 - m12 * b1) / det, (m11 * b1 - m12 * b0) / det


@_jit
def _gravity(P: Arr, o: int, q0: float, q1: float) -> tuple[float, float]:
    c12 = math.cos(q0 + q1)
    return P[o + 3] * math.cos(q0) + P[o + 4] * c12, P[o + 4] * c12


@_jit
def _reference(V: Arr, t: float, i: int) -> tuple[float, float, float]:
    """(q_d, qdot_d, qddot_d) of joint i at t (Sinusoid.sample)."""
    amp, w = V[V_AMP, i], V[V_OMEGA, i]
    arg = w * t + V[V_PHASE, i]
    sn, cs = math.sin(arg), math.cos(arg)
    return V[V_OFFSET, i] + amp * sn, amp * w * cs, -amp * w * w * sn


@_jit
def _plant(P: Arr, x: Arr, ta0: float, ta1: float, w: Arr, dx: Arr) -> tuple[float, float]:
    """q' = qdot, qdot' = M^-1 (sat(tau) + w - C qdot - F - G) of the true arm; returns u of the ESO."""
    q0, q1, v0, v1 = x[0], x[1], x[2], x[3]
    b = P[P_TB] * math.sin(q1)
    g0, g1 = _gravity(P, P_TA, q0, q1)
    f0 = ta0 + w[0] - (-b * v1 * v0 - b * (v0 + v1) * v1) - P[P_TVISC] * v0 - g0
    f1 = ta1 + w[1] - b * v0 * v0 - P[P_TVISC] * v1 - g1
    dx[0], dx[1] = v0, v1
    dx[2], dx[3] = _solve_m(P, P_TA, q1, f0, f1)
    n0, n1 = _gravity(P, P_NA, q0, q1)
    return _solve_m(P, P_NA, q1, ta0 - n0, ta1 - n1)


@_jit
def _sat(V: Arr, tau: float, i: int) -> float:
    lim = V[V_LIM, i]
    return min(max(tau, -lim), lim)


@_jit
def _eso_rbf(t: float, x: Arr, w: Arr, P: Arr, V: Arr, zmat: Arr, sig: Arr, dx: Arr, out: Arr) -> None:
    """The whole loop's rates with the paper's controller; tau, sat(tau) into out[O_TC], out[O_TA]."""
    N = zmat.shape[1]
    a, alpha = P[P_A], P[P_ALPHA]
    qd = np.empty(2)
    vd = np.empty(2)
    ad = np.empty(2)
    s1, z2 = 1.0, 1.0
    for i in range(2):
        qd[i], vd[i], ad[i] = _reference(V, t, i)
    s1 += qd[0] + qd[1] + vd[0] + vd[1] + ad[0] + ad[1]
    z2 += qd[0] * qd[0] + qd[1] * qd[1] + vd[0] * vd[0] + vd[1] * vd[1] + ad[0] * ad[0] + ad[1] * ad[1]
    for i in range(2):
        xi, yi = x[S_X1 + i], x[S_X2 + i]
        s1 += xi + yi
        z2 += xi * xi + yi * yi
    ss = 0.0
    for j in range(N):
        sig[j] = math.exp(s1 * zmat[0, j] + z2 * zmat[1, j] + zmat[2, j])
        ss += sig[j] * sig[j]
    # h-hat (eq. 26) from the nominal model at the desired trajectory
    c2, bs = math.cos(qd[1]), P[P_NB] * math.sin(qd[1])
    m11, m12, m22 = P[P_NA] + 2.0 * P[P_NB] * c2, P[P_NC] + P[P_NB] * c2, P[P_NC]
    go0, go1 = _gravity(P, P_NA, qd[0], qd[1])
    th = np.empty(2)
    r = np.empty(2)
    vm = np.empty(2)
    vc = np.empty(2)
    for i in range(2):
        th[i] = math.tanh(x[i] - qd[i])
        ed = x[S_X2 + i] - vd[i]
        chi = x[S_CHI + i]
        r[i] = ed + a * th[i] + alpha * chi
        vm[i] = a * (1.0 - th[i] * th[i]) * ed - alpha * V[V_K2, i] * chi + alpha * alpha * th[i] - ad[i]
        vc[i] = -vd[i] + a * th[i] + alpha * chi
    h0 = m11 * vm[0] + m12 * vm[1] + (-bs * vd[1]) * vc[0] + (-bs * (vd[0] + vd[1])) * vc[1]
    h0 -= P[P_NVISC] * vd[0] + go0
    h1 = m12 * vm[0] + m22 * vm[1] + bs * vd[0] * vc[0] - P[P_NVISC] * vd[1] - go1
    for i in range(2):
        y = 0.0
        for j in range(N):
            y += sig[j] * x[S_W + 2 * j + i]
        nn = y
        if P[P_CLIP] != 0.0:
            nn = max(-V[V_BOUND, i], min(V[V_BOUND, i], nn))
        tau = V[V_K1, i] * x[S_CHI + i] - (h0 if i == 0 else h1) - nn
        out[O_TC + i] = tau
        out[O_TA + i] = _sat(V, tau, i)
        # eq. (31) with the two-sided projection: the outward push sigma . W_i' is removed
        wi = r[i]
        push = ss * wi - P[P_RHO] * y
        cut = abs(y) >= V[V_BOUND, i] and math.copysign(1.0, y) * push > 0.0
        for j in range(N):
            k = S_W + 2 * j + i
            wd = sig[j] * wi - P[P_RHO] * x[k]
            if cut:
                wd -= sig[j] * push / ss
            dx[k] = P[P_GAMMA] * wd
    u0, u1 = _plant(P, x, out[O_TA], out[O_TA + 1], w, dx)
    for i in range(2):
        d1, d2, d3 = _eso1(P, x[S_X1 + i], x[S_X2 + i], x[S_X3 + i], x[i], u0 if i == 0 else u1)
        dx[S_X1 + i], dx[S_X2 + i], dx[S_X3 + i] = d1, d2, d3
        dx[S_CHI + i] = alpha * th[i] - V[V_K1, i] * r[i] - V[V_K2, i] * x[S_CHI + i]


@_jit
def _robust(t: float, x: Arr, w: Arr, P: Arr, V: Arr, dx: Arr, out: Arr) -> None:
    """The whole loop's rates with the robust-adaptive stand-in (velocity from its ESO's x2)."""
    lam, kr = P[P_LAM], P[P_KR]
    q0, q1 = x[0], x[1]
    s = np.empty(2)
    vr = np.empty(2)
    ar = np.empty(2)
    e = np.empty(2)
    ed = np.empty(2)
    for i in range(2):
        qdi, vdi, adi = _reference(V, t, i)
        e[i] = x[i] - qdi
        ed[i] = x[S_X2 + i] - vdi
        s[i] = ed[i] + lam * e[i]
        vr[i] = vdi - lam * e[i]
        ar[i] = adi - lam * ed[i]
    v0, v1 = x[S_X2], x[S_X2 + 1]
    c2, s2, c12 = math.cos(q1), math.sin(q1), math.cos(q0 + q1)
    y = np.empty((2, 5))
    y[0, 0], y[0, 1] = ar[0], ar[1]
    y[0, 2] = (2 * ar[0] + ar[1]) * c2 - s2 * (v1 * vr[0] + (v0 + v1) * vr[1])
    y[0, 3], y[0, 4] = math.cos(q0), c12
    y[1, 0], y[1, 1], y[1, 2] = 0.0, ar[0] + ar[1], ar[0] * c2 + s2 * v0 * vr[0]
    y[1, 3], y[1, 4] = 0.0, c12
    beta = x[S_BETA]
    for i in range(2):
        yth = 0.0
        for j in range(5):
            yth += y[i, j] * x[S_TH + j]
        tau = yth + P[P_NVISC] * x[S_X2 + i] - P[P_KP] * e[i] - P[P_KD] * ed[i]
        tau -= beta * math.tanh(s[i] / kr) + x[S_Z + i]
        out[O_TC + i] = tau
        out[O_TA + i] = _sat(V, tau, i)
    u0, u1 = _plant(P, x, out[O_TA], out[O_TA + 1], w, dx)
    db = 0.0
    for i in range(2):
        d1, d2, d3 = _eso1(P, x[S_X1 + i], x[S_X2 + i], x[S_X3 + i], x[i], u0 if i == 0 else u1)
        dx[S_X1 + i], dx[S_X2 + i], dx[S_X3 + i] = d1, d2, d3
        db += s[i] * math.tanh(s[i] / kr)
        dx[S_Z + i] = P[P_GZ] * s[i]
    for j in range(5):
        dx[S_TH + j] = -P[P_GQ] * (y[0, j] * s[0] + y[1, j] * s[1])
    dx[S_BETA] = P[P_KBETA] * db


@_jit
def _rates(kind: int, t: float, x: Arr, w: Arr, P: Arr, V: Arr, zmat: Arr, sig: Arr, dx: Arr, out: Arr) -> None:
    if kind == ESO_RBF:
        _eso_rbf(t, x, w, P, V, zmat, sig, dx, out)
    else:
        _robust(t, x, w, P, V, dx, out)


@_jit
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
            rec[k, O_Q + i], rec[k, O_QD + i], rec[k, O_X2 + i] = x[i], qd, x[S_X2 + i] - x[2 + i]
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
            if not math.isfinite(x[i]) or (i < 4 and not abs(x[i]) < diverge):
                return k + 1, t + period_s
    return t_arr.shape[0], -1.0
