"""numba kernels of the control core: one ``*_compute`` and one ``*_advance`` call per cycle.

Each kernel repeats, operation for operation, the pure-Python reference it replaces (``eso_rbf.py``,
``robust_adaptive.py``, ``pid.py``, ``kalman.py``, ``eso.py``), so the two stay equal to round-off
(libm against numpy's exp/sin and BLAS summation order: about 1e-15). Everything lives in
preallocated float64 arrays the Python wrappers own; the row and slot names below are their layout:

* ``p`` constants (1-D): common block ``P_*`` then the controller's own;
* ``pj`` per-joint constants (rows, n): the reference sinusoid, then per-joint gains;
* ``x`` per-joint states (rows, n): the Kalman front end's rows ``K*``, then the controller's;
* ``s`` scalar states (1-D): the filter's step count, last-q flag and dt, the NN norm, ...;
* ``work`` per-cycle values (rows, n): rows 0..8 are what ``telemetry()`` views, the rest scratch.

All kernels and their helpers sit in this one file: numba's cache of a kernel is invalidated by its
own file's timestamp only, so a helper elsewhere could change without recompiling its callers.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from hilctl.control.compiled.lean_numba import import_numba

Arr = NDArray[np.float64]
F = TypeVar("F", bound=Callable[..., Any])

# p: common constants
P_KF_ON, P_MA, P_MB, P_MC, P_G1, P_G2, P_VISC = 0, 1, 2, 3, 4, 5, 6
# p: fal-ESO constants (eso.FalEso) and the RK4 sub-step count
P_L2, P_C1, P_C2, P_C3, P_BF, P_TH1, P_TH2, P_TH3 = 7, 8, 9, 10, 11, 12, 13, 14
P_A00, P_A01, P_A02, P_A11, P_A12, P_A22 = 15, 16, 17, 18, 19, 20
P_S, P_S2, P_R2IN, P_PROJECT, P_RESCALE, P_NSUB = 21, 22, 23, 24, 25, 26
P_COMMON = 27
# p: eso-rbf
P_A, P_ALPHA, P_RHO, P_X1DOT, P_CLIP, P_DECAY, P_BW = 27, 28, 29, 30, 31, 32, 33  # P_BW: 4 slots
P_ESO_RBF = 37
# p: robust-adaptive
P_LAM, P_KP, P_KD, P_KR, P_KBETA, P_GQ, P_GZ, P_VESO = 27, 28, 29, 30, 31, 32, 33, 34
P_ROBUST = 35
# p: pid
P_PKP, P_PKI, P_PKD, P_GRAV = 27, 28, 29, 30
P_PID = 31

# pj rows: the reference q_d,i = offset + amplitude sin(omega t + phase); eso-rbf's gains
J_AMP, J_OMEGA, J_PHASE, J_OFFSET, J_K1, J_K2, J_NNB = 0, 1, 2, 3, 4, 5, 6

# x rows: Kalman prior, posterior and the last raw q (filter off); then the controller's states
K_POS, K_VEL, K_PPOS, K_PVEL, K_LAST = 0, 1, 2, 3, 4
X_X1, X_X2, X_X3, X_CHI = 5, 6, 7, 8  # eso-rbf
X_INT = 5  # pid: the integral of e

# s slots; eso-rbf's z sums of the reference (held) and of each RK4 stage (4 slots each)
S_KSTEP, S_HASLAST, S_KDT, S_NN, S_REFS, S_REFZ, S_ZSUM, S_ZSQ = 0, 1, 2, 3, 4, 5, 6, 10
S_LEN = 14

# work rows: 0..8 = telemetry (q_d, qdot_d, e, q_filt, xhat columns, r, chi), then scratch
W_QD, W_VD, W_E, W_QF, W_XH, W_R, W_CHI = 0, 1, 2, 3, 4, 7, 8
W_AD, W_TH, W_U, W_RS = 9, 10, 11, 12  # W_RS: eso-rbf's 4 RK4 stage r rows
W_NN = 16  # eso-rbf: the NN term of the last compute (after the clip)
W_ERR = 9  # pid: e = q_d - q_filt
WORK_ROWS = 17

# robust-adaptive's RK4 vector y = [x1 (2), x2 (2), x3 (2), theta (5), beta-hat, z (2)]
Y_TH, Y_BETA, Y_Z, Y_LEN = 6, 11, 12, 14


_njit = import_numba().njit


def _jit(fn: F) -> F:
    """``njit(cache=True)``; without any writable cache location (NUMBA_CACHE_DIR, the package's
    ``__pycache__``, the user's cache) numba refuses caching, so compile per process instead."""
    try:
        return cast(F, _njit(cache=True)(fn))
    except RuntimeError as exc:
        warnings.warn(f"numba cache unavailable ({exc}); kernels compile in every process", stacklevel=2)
        return cast(F, _njit(fn))


# ---------------------------------------------------------------- shared pieces


@_jit
def _kalman_filter(q: Arr, p: Arr, kg: Arr, x: Arr, s: Arr) -> None:
    """KalmanFrontEnd.filter: posterior rows from this measurement (the prior does not move)."""
    n = q.shape[0]
    if p[P_KF_ON] == 0.0:
        for i in range(n):
            x[K_PPOS, i] = q[i]
            x[K_PVEL, i] = 0.0 if s[S_HASLAST] == 0.0 else (q[i] - x[K_LAST, i]) / s[S_KDT]
        return
    k = int(s[S_KSTEP])
    if k >= kg.shape[0]:
        k = kg.shape[0] - 1
    k0, k1 = kg[k, 0], kg[k, 1]
    for i in range(n):
        y = q[i] - x[K_POS, i]
        x[K_PPOS, i] = x[K_POS, i] + k0 * y
        x[K_PVEL, i] = x[K_VEL, i] + k1 * y


@_jit
def _kalman_advance(dt: float, p: Arr, x: Arr, s: Arr) -> None:
    """KalmanFrontEnd.advance: commit the posterior, predict over dt."""
    n = x.shape[1]
    if p[P_KF_ON] == 0.0:
        for i in range(n):
            x[K_LAST, i] = x[K_PPOS, i]
        s[S_HASLAST] = 1.0
        s[S_KDT] = dt
        return
    s[S_KSTEP] += 1.0
    for i in range(n):
        x[K_VEL, i] = x[K_PVEL, i]
        x[K_POS, i] = x[K_PPOS, i] + dt * x[K_PVEL, i]


@_jit
def _reference(t: float, pj: Arr, work: Arr) -> None:
    """Sinusoid.sample into the q_d, qdot_d, qddot_d rows."""
    for i in range(pj.shape[1]):
        amp, w = pj[J_AMP, i], pj[J_OMEGA, i]
        arg = w * t + pj[J_PHASE, i]
        sn, cs = math.sin(arg), math.cos(arg)
        work[W_QD, i] = pj[J_OFFSET, i] + amp * sn
        work[W_VD, i] = amp * w * cs
        work[W_AD, i] = -amp * w * w * sn


@_jit
def _gravity(p: Arr, q0: float, q1: float) -> tuple[float, float]:
    """Go(q) of the 2-link model."""
    c12 = math.cos(q0 + q1)
    return p[P_G1] * math.cos(q0) + p[P_G2] * c12, p[P_G2] * c12


@_jit
def _observer_input(p: Arr, q: Arr, tau: Arr, work: Arr) -> None:
    """eso.observer_input: u = Mo(q)^-1 (tau_a - Go(q)) into the u row (2x2 closed form)."""
    c2 = math.cos(q[1])
    m11 = p[P_MA] + 2 * p[P_MB] * c2
    m12 = p[P_MC] + p[P_MB] * c2
    m22 = p[P_MC]
    g0, g1 = _gravity(p, q[0], q[1])
    b0, b1 = tau[0] - g0, tau[1] - g1
    det = m11 * m22 - m12 * m12
    work[W_U, 0] = (m22 * b0 - m12 * b1) / det
    work[W_U, 1] = (m11 * b1 - m12 * b0) / det


@_jit
def _fal(nu: float, theta: float) -> float:
    """eso.fal."""
    if -1.0 <= nu <= 1.0:
        return nu
    return math.copysign(abs(nu) ** theta, nu)


@_jit
def _eso_deriv(p: Arr, x: float, y: float, z: float, meas: float, u: float) -> tuple[float, float, float]:
    """FalEso.deriv1: one joint's (x1', x2', x3'), projected on the ellipsoid when pushing out."""
    nu = p[P_L2] * (meas - x)
    if -1.0 <= nu <= 1.0:
        g1 = g2 = g3 = nu
    else:
        m = -nu if nu < 0.0 else nu
        g1 = math.copysign(m ** p[P_TH1], nu)
        g2 = math.copysign(m ** p[P_TH2], nu)
        g3 = math.copysign(m ** p[P_TH3], nu)
    a = y + p[P_C1] * g1
    b = p[P_BF] * z + u + p[P_C2] * g2
    c = p[P_C3] * g3
    if p[P_PROJECT] == 0.0 or x * x + y * y + z * z < p[P_R2IN]:
        return a, b, c
    n0 = p[P_A00] * x + p[P_A01] * y + p[P_A02] * z
    n1 = p[P_A01] * x + p[P_A11] * y + p[P_A12] * z
    n2 = p[P_A02] * x + p[P_A12] * y + p[P_A22] * z
    if x * n0 + y * n1 + z * n2 < p[P_S2]:
        return a, b, c
    dn = a * n0 + b * n1 + c * n2
    if dn <= 0.0:
        return a, b, c
    k = dn / (n0 * n0 + n1 * n1 + n2 * n2)
    return a - k * n0, b - k * n1, c - k * n2


@_jit
def _eso_rescale(p: Arr, x1: Arr, x2: Arr, x3: Arr) -> None:
    """FalEso.rescale: pull each joint's observer back onto the ellipsoid (in place)."""
    for i in range(x1.shape[0]):
        x, y, z = x1[i], x2[i], x3[i]
        v = (
            p[P_A00] * x * x
            + p[P_A11] * y * y
            + p[P_A22] * z * z
            + 2 * (p[P_A01] * x * y + p[P_A02] * x * z + p[P_A12] * y * z)
        )
        lev = math.sqrt(max(v, 0.0))
        if lev > p[P_S]:
            f = p[P_S] / lev
            x1[i] *= f
            x2[i] *= f
            x3[i] *= f


# ---------------------------------------------------------------- eso-rbf (eso_rbf.py)


@_jit
def _sigma(rbf: Arr, row: int, zsum: float, zsq: float) -> None:
    """RBF activations of one z into rbf[row] (rows 0-2 hold the zmat of eso_rbf.rbf_matrix)."""
    for j in range(rbf.shape[1]):
        rbf[row, j] = math.exp(zsum * rbf[0, j] + zsq * rbf[1, j] + rbf[2, j])


@_jit
def eso_rbf_compute(
    t: float, q: Arr, p: Arr, pj: Arr, kg: Arr, x: Arr, s: Arr, W: Arr, rbf: Arr, work: Arr, tau: Arr
) -> None:
    """EsoRbfController.compute (+ the Kalman filter's posterior) into tau and the work rows."""
    n = q.shape[0]
    _kalman_filter(q, p, kg, x, s)
    _reference(t, pj, work)
    a, alpha = p[P_A], p[P_ALPHA]
    sum_q = sum_v = sum_a = sq_q = sq_v = sq_a = sx1 = sx2 = sq_x1 = sq_x2 = 0.0
    for i in range(n):
        qf, qd, vd, ad = x[K_PPOS, i], work[W_QD, i], work[W_VD, i], work[W_AD, i]
        x1, x2, x3, chi = x[X_X1, i], x[X_X2, i], x[X_X3, i], x[X_CHI, i]
        e = qf - qd
        th = math.tanh(e)
        if p[P_X1DOT] == 0.0:
            ed = x2 - vd
        else:
            ed = x2 + p[P_C1] * _fal(p[P_L2] * (qf - x1), p[P_TH1]) - vd
        work[W_E, i], work[W_QF, i], work[W_TH, i] = e, qf, th
        work[W_R, i] = ed + a * th + alpha * chi
        # the two model-term factors of eq. (26), kept in the stage-r rows until h-hat below
        work[W_RS, i] = a * (1.0 - th * th) * ed - alpha * pj[J_K2, i] * chi + alpha * alpha * th - ad
        work[W_RS + 1, i] = -vd + a * th + alpha * chi
        work[W_XH, i], work[W_XH + 1, i], work[W_XH + 2, i] = x1, x2, p[P_BF] * x3
        work[W_CHI, i] = chi
        sum_q += qd
        sum_v += vd
        sum_a += ad
        sq_q += qd * qd
        sq_v += vd * vd
        sq_a += ad * ad
        sx1 += x1
        sx2 += x2
        sq_x1 += x1 * x1
        sq_x2 += x2 * x2
    s[S_REFS] = 1.0 + sum_q + sum_v + sum_a
    s[S_REFZ] = 1.0 + (sq_q + sq_v + sq_a)
    _sigma(rbf, 3, s[S_REFS] + sx1 + sx2, s[S_REFZ] + (sq_x1 + sq_x2))
    # h-hat: Mo, Co, Fo, Go at the desired trajectory (TwoLinkModel.terms)
    qd0, qd1, vd0, vd1 = work[W_QD, 0], work[W_QD, 1], work[W_VD, 0], work[W_VD, 1]
    c2, b = math.cos(qd1), p[P_MB] * math.sin(qd1)
    m12 = p[P_MC] + p[P_MB] * c2
    g0, g1 = _gravity(p, qd0, qd1)
    vm0, vm1, vc0, vc1 = work[W_RS, 0], work[W_RS, 1], work[W_RS + 1, 0], work[W_RS + 1, 1]
    h0 = ((p[P_MA] + 2 * p[P_MB] * c2) * vm0 + -b * vd1 * vc0) + (m12 * vm1 + -b * (vd0 + vd1) * vc1)
    h1 = (m12 * vm0 + b * vd0 * vc0) + (p[P_MC] * vm1 + 0.0 * vc1)
    h0 = h0 - p[P_VISC] * vd0 - g0
    h1 = h1 - p[P_VISC] * vd1 - g1
    nn2 = 0.0
    for i in range(n):
        y = 0.0
        for j in range(rbf.shape[1]):
            y += rbf[3, j] * W[j, i]
            nn2 += W[j, i] * W[j, i]
        if p[P_CLIP] != 0.0:
            y = max(-pj[J_NNB, i], min(pj[J_NNB, i], y))
        work[W_NN, i] = y
        tau[i] = pj[J_K1, i] * x[X_CHI, i] - (h0 if i == 0 else h1) - y
    s[S_NN] = math.sqrt(nn2)


@_jit
def eso_rbf_advance(tau_a: Arr, dt: float, p: Arr, pj: Arr, x: Arr, s: Arr, W: Arr, rbf: Arr, work: Arr) -> None:
    """EsoRbfController.advance: RK4 sub-steps of (x-hat, chi), W's quadrature, then the filter."""
    n = tau_a.shape[0]
    N = rbf.shape[1]
    qf = x[K_PPOS]
    _observer_input(p, qf, tau_a, work)
    a, alpha, c1, l2, th1 = p[P_A], p[P_ALPHA], p[P_C1], p[P_L2], p[P_TH1]
    x1e = p[P_X1DOT] != 0.0
    nsub = int(p[P_NSUB])
    h = dt / nsub
    for _ in range(nsub):
        # _rk4_observer: each joint's four stages in scalars; sigma's z sums collect across joints
        for st in range(4):
            s[S_ZSUM + st], s[S_ZSQ + st] = s[S_REFS], s[S_REFZ]
        for i in range(n):
            x0, y0, z0, c0 = x[X_X1, i], x[X_X2, i], x[X_X3, i], x[X_CHI, i]
            mi, ui = qf[i], work[W_U, i]
            off = a * work[W_TH, i] - work[W_VD, i]
            k1i, k2i, cti = pj[J_K1, i], pj[J_K2, i], alpha * work[W_TH, i]
            kx = ky = kz = kc = 0.0
            ax = ay = az = ac = 0.0
            for st in range(4):
                hc = 0.0 if st == 0 else (h if st == 3 else 0.5 * h)
                w = 1 / 6 if st == 0 or st == 3 else 1 / 3
                xs, ys, zs, cs = x0 + hc * kx, y0 + hc * ky, z0 + hc * kz, c0 + hc * kc
                s[S_ZSUM + st] += xs + ys
                s[S_ZSQ + st] += xs * xs + ys * ys
                kx, ky, kz = _eso_deriv(p, xs, ys, zs, mi, ui)
                r = (ys + c1 * _fal(l2 * (mi - xs), th1) if x1e else ys) + off + alpha * cs
                kc = cti - k1i * r - k2i * cs
                work[W_RS + st, i] = r
                ax += w * kx
                ay += w * ky
                az += w * kz
                ac += w * kc
            x[X_X1, i], x[X_X2, i] = x0 + h * ax, y0 + h * ay
            x[X_X3, i], x[X_CHI, i] = z0 + h * az, c0 + h * ac
        for st in range(4):
            _sigma(rbf, 3 + st, s[S_ZSUM + st], s[S_ZSQ + st])
        # _update_weights: r_i -> rho y_i / |sigma|^2 where the projection is active, then
        # W <- decay W + sum_s sigma_s (b_s gamma h r_s)^T
        rho = p[P_RHO]
        for st in range(4):
            ss = -1.0
            bw = p[P_BW + st]
            for i in range(n):
                yi = 0.0
                for j in range(N):
                    yi += rbf[3 + st, j] * W[j, i]
                ri = work[W_RS + st, i]
                if abs(yi) >= pj[J_NNB, i]:
                    if ss < 0.0:
                        ss = 0.0
                        for j in range(N):
                            ss += rbf[3 + st, j] * rbf[3 + st, j]
                    if math.copysign(1.0, yi) * (ss * ri - rho * yi) > 0.0:
                        ri = rho * yi / ss
                work[W_RS + st, i] = bw * ri
        decay = p[P_DECAY]
        for j in range(N):
            for i in range(n):
                acc = 0.0
                for st in range(4):
                    acc += rbf[3 + st, j] * work[W_RS + st, i]
                W[j, i] = W[j, i] * decay + acc
    if p[P_RESCALE] != 0.0:
        _eso_rescale(p, x[X_X1], x[X_X2], x[X_X3])
    _kalman_advance(dt, p, x, s)


# ---------------------------------------------------------------- robust-adaptive (robust_adaptive.py)


@_jit
def _ra_signals(
    p: Arr, work: Arr, qf: Arr, v0: float, v1: float
) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """s (2) and the regressor Y's non-zero entries (Y00..Y04, Y11, Y12, Y14), reference held."""
    lam = p[P_LAM]
    e0, e1 = qf[0] - work[W_QD, 0], qf[1] - work[W_QD, 1]
    ed0, ed1 = v0 - work[W_VD, 0], v1 - work[W_VD, 1]
    s0, s1 = ed0 + lam * e0, ed1 + lam * e1
    vr0, vr1 = work[W_VD, 0] - lam * e0, work[W_VD, 1] - lam * e1
    ar0, ar1 = work[W_AD, 0] - lam * ed0, work[W_AD, 1] - lam * ed1
    c2, s2 = math.cos(qf[1]), math.sin(qf[1])
    c12 = math.cos(qf[0] + qf[1])
    return (
        s0,
        s1,
        ar0,
        ar1,
        (2 * ar0 + ar1) * c2 - s2 * (v1 * vr0 + (v0 + v1) * vr1),
        math.cos(qf[0]),
        c12,
        ar0 + ar1,
        ar0 * c2 + s2 * v0 * vr0,
        c12,
    )


@_jit
def robust_compute(t: float, q: Arr, p: Arr, pj: Arr, kg: Arr, x: Arr, s: Arr, y: Arr, work: Arr, tau: Arr) -> None:
    """RobustAdaptiveController.compute (+ the Kalman filter's posterior)."""
    _kalman_filter(q, p, kg, x, s)
    _reference(t, pj, work)
    qf = x[K_PPOS]
    veso = p[P_VESO] != 0.0
    v0 = y[2] if veso else x[K_PVEL, 0]
    v1 = y[3] if veso else x[K_PVEL, 1]
    s0, s1, y00, y01, y02, y03, y04, y11, y12, y14 = _ra_signals(p, work, qf, v0, v1)
    th = y[Y_TH : Y_TH + 5]
    sum0 = (((y00 * th[0] + y01 * th[1]) + y02 * th[2]) + y03 * th[3]) + y04 * th[4]
    sum1 = (((0.0 * th[0] + y11 * th[1]) + y12 * th[2]) + 0.0 * th[3]) + y14 * th[4]
    kp, kd, kr, beta = p[P_KP], p[P_KD], p[P_KR], y[Y_BETA]
    tau[0] = (
        sum0
        + p[P_VISC] * v0
        - kp * (qf[0] - work[W_QD, 0])
        - kd * (v0 - work[W_VD, 0])
        - beta * math.tanh(s0 / kr)
        - y[Y_Z]
    )
    tau[1] = (
        sum1
        + p[P_VISC] * v1
        - kp * (qf[1] - work[W_QD, 1])
        - kd * (v1 - work[W_VD, 1])
        - beta * math.tanh(s1 / kr)
        - y[Y_Z + 1]
    )
    for i in range(2):
        work[W_E, i] = qf[i] - work[W_QD, i]
        work[W_QF, i] = qf[i]
        work[W_XH, i] = y[i]
        work[W_XH + 2, i] = p[P_BF] * y[4 + i]
        work[W_CHI, i] = 0.0
    work[W_XH + 1, 0], work[W_XH + 1, 1] = v0, v1
    work[W_R, 0], work[W_R, 1] = s0, s1


@_jit
def _ra_deriv(p: Arr, x: Arr, work: Arr, ys: Arr, out: Arr) -> None:
    """RobustAdaptiveController._deriv of ys into out."""
    qf = x[K_PPOS]
    for i in range(2):
        out[i], out[2 + i], out[4 + i] = _eso_deriv(p, ys[i], ys[2 + i], ys[4 + i], qf[i], work[W_U, i])
    veso = p[P_VESO] != 0.0
    v0 = ys[2] if veso else x[K_PVEL, 0]
    v1 = ys[3] if veso else x[K_PVEL, 1]
    s0, s1, y00, y01, y02, y03, y04, y11, y12, y14 = _ra_signals(p, work, qf, v0, v1)
    gq = p[P_GQ]
    out[Y_TH] = -gq * (y00 * s0 + 0.0 * s1)
    out[Y_TH + 1] = -gq * (y01 * s0 + y11 * s1)
    out[Y_TH + 2] = -gq * (y02 * s0 + y12 * s1)
    out[Y_TH + 3] = -gq * (y03 * s0 + 0.0 * s1)
    out[Y_TH + 4] = -gq * (y04 * s0 + y14 * s1)
    kr = p[P_KR]
    out[Y_BETA] = p[P_KBETA] * (s0 * math.tanh(s0 / kr) + s1 * math.tanh(s1 / kr))
    out[Y_Z], out[Y_Z + 1] = p[P_GZ] * s0, p[P_GZ] * s1


@_jit
def robust_advance(tau_a: Arr, dt: float, p: Arr, x: Arr, s: Arr, y: Arr, scratch: Arr, work: Arr) -> None:
    """RobustAdaptiveController.advance: classic RK4 of y in sub-steps, then the filter."""
    _observer_input(p, x[K_PPOS], tau_a, work)
    nsub = int(p[P_NSUB])
    h = dt / nsub
    acc, k, ys = scratch[0], scratch[1], scratch[2]
    for _ in range(nsub):
        acc[:] = y
        for st in range(4):
            c = 0.0 if st == 0 else (1.0 if st == 3 else 0.5)
            b = 1 / 6 if st == 0 or st == 3 else 1 / 3
            if st == 0:
                ys[:] = y
            else:
                for m in range(Y_LEN):
                    ys[m] = y[m] + c * h * k[m]
            _ra_deriv(p, x, work, ys, k)
            for m in range(Y_LEN):
                acc[m] = acc[m] + b * h * k[m]
        y[:] = acc
    if p[P_RESCALE] != 0.0:
        _eso_rescale(p, y[0:2], y[2:4], y[4:6])
    _kalman_advance(dt, p, x, s)


# ---------------------------------------------------------------- pid (pid.py)


@_jit
def pid_compute(t: float, q: Arr, p: Arr, pj: Arr, kg: Arr, x: Arr, s: Arr, work: Arr, tau: Arr) -> None:
    """PidController.compute (+ the Kalman filter's posterior)."""
    _kalman_filter(q, p, kg, x, s)
    _reference(t, pj, work)
    n = q.shape[0]
    g0, g1 = _gravity(p, x[K_PPOS, 0], x[K_PPOS, 1])
    for i in range(n):
        qf, vf = x[K_PPOS, i], x[K_PVEL, i]
        e = work[W_QD, i] - qf
        u = p[P_PKP] * e + p[P_PKI] * x[X_INT, i] + p[P_PKD] * (work[W_VD, i] - vf)
        if p[P_GRAV] != 0.0:
            u = u + (g0 if i == 0 else g1)
        tau[i] = u
        work[W_ERR, i] = e
        work[W_E, i] = -e
        work[W_QF, i] = qf
        work[W_XH, i], work[W_XH + 1, i], work[W_XH + 2, i] = qf, vf, 0.0
        work[W_R, i] = 0.0
        work[W_CHI, i] = 0.0


@_jit
def pid_advance(tau_a: Arr, dt: float, p: Arr, x: Arr, s: Arr, work: Arr) -> None:
    """PidController.advance: the integral under zero-order hold, then the filter."""
    for i in range(x.shape[1]):
        x[X_INT, i] = x[X_INT, i] + dt * work[W_ERR, i]
    _kalman_advance(dt, p, x, s)
