"""numba kernels of the control core: one ``*_compute`` and one ``*_advance`` call per cycle.

The math is not here: each kernel calls the ``@jitable`` functions its reference calls
(``eso.py``, ``eso_rbf.py``, ``robust_adaptive.py``, ``model.py``, ``trajectory.py``), compiled
from the same source, and only moves the states between them and preallocated float64 arrays the
Python wrappers own (reference and kernel stay equal to round-off: libm against numpy's exp and
BLAS summation order, about 1e-15). The arrays' slots, named below as blocks of given sizes:

* ``p`` constants (1-D): common block ``P_*`` then the controller's own;
* ``pj`` per-joint constants (rows, n): the reference sinusoid, then per-joint gains;
* ``x`` per-joint states (rows, n): the Kalman front end's rows ``K*``, then the controller's;
* ``s`` scalar states (1-D): the filter's step count, last-q flag and dt, the NN norm, ...;
* ``work`` per-cycle values (rows, n): the first ``W_TEL`` rows are what ``telemetry()`` views.

Each ``*_compute`` also takes the bound record (``base.RecordSlots``: ``rec`` words, ``at`` offsets,
the quiet region ``qz`` and the watchdogs' last torque ``prev``): it writes the record's fields
and returns whether the cycle lies inside the quiet region (``_bound_cycle``); unbound, ``at[0]``
is -1 and ``qz`` has no columns.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hilctl.control.base import RECORD_FIELDS
from hilctl.control.compiled.jit import inline, kernel, to_fixed_tuple
from hilctl.control.eso import EsoConstants, eso_rescale, solve2
from hilctl.control.eso_rbf import RK4_B, RK4_C, filtered_error, h_hat, projected_forcing, rk4_joint
from hilctl.control.jitable import offsets
from hilctl.control.model import Coefficients, two_link_friction, two_link_gravity, two_link_mass, two_link_terms
from hilctl.control.robust_adaptive import (
    Y_BETA,
    Y_LEN,
    Y_TH,
    Y_X1,
    Y_X2,
    Y_X3,
    Y_Z,
    RobustGains,
    robust_rates,
    robust_torque,
)
from hilctl.control.robust_adaptive import sliding as ra_sliding
from hilctl.control.trajectory import sinusoid

Arr = NDArray[np.float64]
Ints = NDArray[np.int64]

#: sizes of the blocks that hold another module's constants, in that module's order
MODEL_LEN = len(Coefficients._fields)
ESO_LEN = len(EsoConstants._fields)
GAINS_LEN = len(RobustGains._fields)

# p: common constants: filter on, model coefficients, observer constants, rescale flag, sub-steps
P_KF_ON, P_MODEL, P_ESO, P_RESCALE, P_NSUB, P_COMMON = offsets(1, MODEL_LEN, ESO_LEN, 1, 1)
# p: eso-rbf (P_BW: the 4 RK4 stage weights)
P_A, P_ALPHA, P_RHO, P_X1DOT, P_CLIP, P_DECAY, P_BW, P_ESO_RBF = offsets(1, 1, 1, 1, 1, 1, 4, start=P_COMMON)
# p: robust-adaptive
P_GAINS, P_VESO, P_ROBUST = offsets(GAINS_LEN, 1, start=P_COMMON)
# p: pid
P_PKP, P_PKI, P_PKD, P_GRAV, P_PID = offsets(1, 1, 1, 1, start=P_COMMON)

# pj rows: the reference q_d,i = offset + amplitude sin(omega t + phase); eso-rbf's gains
J_AMP, J_OMEGA, J_PHASE, J_OFFSET, J_TRAJ = offsets(1, 1, 1, 1)
J_K1, J_K2, J_NNB, J_ESO_RBF = offsets(1, 1, 1, start=J_TRAJ)

# x rows: Kalman prior, posterior and the last raw q (filter off); then the controller's states
K_POS, K_VEL, K_PPOS, K_PVEL, K_LAST, K_ROWS = offsets(1, 1, 1, 1, 1)
X_X1, X_X2, X_X3, X_CHI, X_ESO_RBF = offsets(1, 1, 1, 1, start=K_ROWS)
X_INT, X_PID = offsets(1, start=K_ROWS)  # pid: the integral of e

# s slots; eso-rbf's z sums of the reference (held) and of each RK4 stage (4 slots each)
S_KSTEP, S_HASLAST, S_KDT, S_NN, S_REFS, S_REFZ, S_ZSUM, S_ZSQ, S_LEN = offsets(1, 1, 1, 1, 1, 1, 4, 4)

# work rows: telemetry (q_d, qdot_d, e, q_filt, xhat's 3 columns, r, chi), then scratch
W_QD, W_VD, W_E, W_QF, W_XH, W_R, W_CHI, W_TEL = offsets(1, 1, 1, 1, 3, 1, 1)
# W_RS: eso-rbf's 4 RK4 stage r rows; W_NN: its NN term of the last compute (after the clip)
W_AD, W_TH, W_U, W_RS, W_NN, WORK_ROWS = offsets(1, 1, 1, 4, 1, start=W_TEL)
W_ERR = W_TH  # pid: e = q_d - q_filt (pid has no Tanh row)

# rbf rows: eso_rbf.rbf_matrix's zmat ([sum z, |z|^2, 1] @ zmat), then sigma of each RK4 stage
# (stage 0's row also holds compute's sigma)
B_ZSUM, B_ZSQ, B_ONE, B_SIG, B_ROWS = offsets(1, 1, 1, 4)

THETA_LEN = Y_BETA - Y_TH  # the stand-in's theta-hat

#: B_f, to scale x3 to the disturbance estimate in the telemetry's xhat
P_BF = P_ESO + EsoConstants._fields.index("b_f")

# the bound record's fields: index into ``at`` (``base.RECORD_FIELDS``' order)
R_Q, R_QF, R_XH, R_QD, R_VD, R_E, R_R, R_CHI, R_TAU, R_NN = (
    RECORD_FIELDS.index(f) for f in ("q", "q_filt", "xhat", "q_d", "qdot_d", "e", "r", "chi", "tau_cmd", "nn_norm")
)


# ---------------------------------------------------------------- shared pieces


@inline
def _eso_constants(p: Arr) -> tuple[float, ...]:
    """The observer block of p as the tuple ``EsoConstants`` is (the jitable math unpacks it)."""
    return to_fixed_tuple(p[P_ESO : P_ESO + ESO_LEN], ESO_LEN)


@inline
def _coefficients(p: Arr) -> tuple[float, ...]:
    """The model block of p as the tuple ``TwoLinkModel.coefficients`` is."""
    return to_fixed_tuple(p[P_MODEL : P_MODEL + MODEL_LEN], MODEL_LEN)


@inline
def _pair(row: Arr) -> tuple[float, float]:
    """A 2-joint row as a pair (the robust stand-in's inputs)."""
    return to_fixed_tuple(row, 2)  # type: ignore[return-value]


@inline
def _gains(p: Arr) -> tuple[float, ...]:
    """The robust stand-in's gains block of p as the tuple ``RobustGains`` is."""
    return to_fixed_tuple(p[P_GAINS : P_GAINS + GAINS_LEN], GAINS_LEN)


@inline
def _bound_cycle(q: Arr, work: Arr, tau: Arr, nn: float, rec: Arr, at: Ints, qz: Arr, prev: Arr) -> bool:
    """The record's fields from this compute (the telemetry's rows, as ``telemetry()`` views them);
    then True when q, qdot_est, e, tau (and tau - prev) are all within ``qz`` (NaN is not).

    The test is ``Watchdogs.check``'s quiet test on the same values, element for element.
    """
    n = q.shape[0]
    if at[0] >= 0:
        for i in range(n):
            rec[at[R_Q] + i] = q[i]
            rec[at[R_QF] + i] = work[W_QF, i]
            rec[at[R_XH] + 3 * i] = work[W_XH, i]
            rec[at[R_XH] + 3 * i + 1] = work[W_XH + 1, i]
            rec[at[R_XH] + 3 * i + 2] = work[W_XH + 2, i]
            rec[at[R_QD] + i] = work[W_QD, i]
            rec[at[R_VD] + i] = work[W_VD, i]
            rec[at[R_E] + i] = work[W_E, i]
            rec[at[R_R] + i] = work[W_R, i]
            rec[at[R_CHI] + i] = work[W_CHI, i]
            rec[at[R_TAU] + i] = tau[i]
        rec[at[R_NN]] = nn
    m = qz.shape[1]
    slew = m == 5 * n
    if not (slew or m == 4 * n):
        return False
    for i in range(n):
        v = q[i]
        if not (qz[0, i] <= v and v <= qz[1, i]):
            return False
        v = work[W_XH + 1, i]
        if not (qz[0, n + i] <= v and v <= qz[1, n + i]):
            return False
        v = work[W_E, i]
        if not (qz[0, 2 * n + i] <= v and v <= qz[1, 2 * n + i]):
            return False
        v = tau[i]
        if not (qz[0, 3 * n + i] <= v and v <= qz[1, 3 * n + i]):
            return False
        if slew:
            v = tau[i] - prev[i]
            if not (qz[0, 4 * n + i] <= v and v <= qz[1, 4 * n + i]):
                return False
    return True


@kernel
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


@kernel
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


@kernel
def _reference(t: float, pj: Arr, work: Arr) -> None:
    """Sinusoid.sample into the q_d, qdot_d, qddot_d rows."""
    for i in range(pj.shape[1]):
        work[W_QD, i], work[W_VD, i], work[W_AD, i] = sinusoid(
            pj[J_AMP, i], pj[J_OMEGA, i], pj[J_PHASE, i], pj[J_OFFSET, i], t
        )


@kernel
def _observer_input(p: Arr, q: Arr, tau: Arr, work: Arr) -> None:
    """eso.observer_input: u = Mo(q)^-1 (tau_a - Go(q)) into the u row."""
    coef = _coefficients(p)
    g0, g1 = two_link_gravity(coef, q[0], q[1])
    work[W_U, 0], work[W_U, 1] = solve2(two_link_mass(coef, q[1]), tau[0] - g0, tau[1] - g1)


# ---------------------------------------------------------------- eso-rbf (eso_rbf.py)


@kernel
def _sigma(rbf: Arr, row: int, zsum: float, zsq: float) -> None:
    """RBF activations of one z (its sum and |z|^2) into rbf[row]."""
    for j in range(rbf.shape[1]):
        rbf[row, j] = math.exp(zsum * rbf[B_ZSUM, j] + zsq * rbf[B_ZSQ, j] + rbf[B_ONE, j])


@kernel
def eso_rbf_compute(
    t: float,
    q: Arr,
    p: Arr,
    pj: Arr,
    kg: Arr,
    x: Arr,
    s: Arr,
    W: Arr,
    rbf: Arr,
    work: Arr,
    tau: Arr,
    rec: Arr,
    at: Ints,
    qz: Arr,
    prev: Arr,
) -> bool:
    """EsoRbfController.compute (+ the Kalman filter's posterior) into tau and the work rows."""
    n = q.shape[0]
    _kalman_filter(q, p, kg, x, s)
    _reference(t, pj, work)
    ke = _eso_constants(p)
    a, alpha, x1dot = p[P_A], p[P_ALPHA], p[P_X1DOT]
    sum_q = sum_v = sum_a = sq_q = sq_v = sq_a = sx1 = sx2 = sq_x1 = sq_x2 = 0.0
    for i in range(n):
        qf, qd, vd, ad = x[K_PPOS, i], work[W_QD, i], work[W_VD, i], work[W_AD, i]
        x1, x2, x3, chi = x[X_X1, i], x[X_X2, i], x[X_X3, i], x[X_CHI, i]
        e, th, r, vm, vc = filtered_error(ke, x1dot, a, alpha, pj[J_K2, i], qf, qd, vd, ad, x1, x2, chi)
        work[W_E, i], work[W_QF, i], work[W_TH, i], work[W_R, i] = e, qf, th, r
        # eq. (26)'s factors of Mo and Co, kept in the stage-r rows until h-hat below
        work[W_RS, i], work[W_RS + 1, i] = vm, vc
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
    _sigma(rbf, B_SIG, s[S_REFS] + sx1 + sx2, s[S_REFZ] + (sq_x1 + sq_x2))
    Mo, Co, Fo, Go = two_link_terms(_coefficients(p), work[W_QD, 0], work[W_QD, 1], work[W_VD, 0], work[W_VD, 1])
    vm, vc = work[W_RS], work[W_RS + 1]
    nn2 = 0.0
    for i in range(n):
        y = 0.0
        for j in range(rbf.shape[1]):
            y += rbf[B_SIG, j] * W[j, i]
            nn2 += W[j, i] * W[j, i]
        if p[P_CLIP] != 0.0:
            y = max(-pj[J_NNB, i], min(pj[J_NNB, i], y))
        work[W_NN, i] = y
        tau[i] = pj[J_K1, i] * x[X_CHI, i] - h_hat(Mo[i], Co[i], vm, vc, Fo[i], Go[i]) - y
    s[S_NN] = math.sqrt(nn2)
    return _bound_cycle(q, work, tau, s[S_NN], rec, at, qz, prev)


@kernel
def eso_rbf_advance(tau_a: Arr, dt: float, p: Arr, pj: Arr, x: Arr, s: Arr, W: Arr, rbf: Arr, work: Arr) -> None:
    """EsoRbfController.advance: RK4 sub-steps of (x-hat, chi), W's quadrature, then the filter."""
    n = tau_a.shape[0]
    N = rbf.shape[1]
    qf = x[K_PPOS]
    _observer_input(p, qf, tau_a, work)
    ke = _eso_constants(p)
    a, alpha, x1dot, rho = p[P_A], p[P_ALPHA], p[P_X1DOT], p[P_RHO]
    # the stage-r rows as one stage-major run (rk4_joint's R), the stages' z sums
    rs = work.reshape(work.size)[W_RS * n : (W_RS + 4) * n]
    zsum, zsq = s[S_ZSUM : S_ZSUM + 4], s[S_ZSQ : S_ZSQ + 4]
    nsub = int(p[P_NSUB])
    h = dt / nsub
    for _ in range(nsub):
        # _rk4_observer: each joint's four stages; sigma's z sums collect across joints
        zsum[:] = s[S_REFS]
        zsq[:] = s[S_REFZ]
        for i in range(n):
            x[X_X1, i], x[X_X2, i], x[X_X3, i], x[X_CHI, i] = rk4_joint(
                ke,
                x1dot,
                h,
                a,
                alpha,
                pj[J_K1, i],
                pj[J_K2, i],
                work[W_TH, i],
                work[W_VD, i],
                qf[i],
                work[W_U, i],
                (x[X_X1, i], x[X_X2, i], x[X_X3, i], x[X_CHI, i]),
                rs,
                i,
                n,
                zsum,
                zsq,
            )
        for st in range(4):
            _sigma(rbf, B_SIG + st, zsum[st], zsq[st])
        # _update_weights: the stage forcings b_s gamma h r_s (projected), then
        # W <- decay W + sum_s sigma_s (b_s gamma h r_s)^T
        for st in range(4):
            ss = -1.0
            bw = p[P_BW + st]
            for i in range(n):
                yi = 0.0
                for j in range(N):
                    yi += rbf[B_SIG + st, j] * W[j, i]
                ri = work[W_RS + st, i]
                if abs(yi) >= pj[J_NNB, i]:
                    if ss < 0.0:
                        ss = 0.0
                        for j in range(N):
                            ss += rbf[B_SIG + st, j] * rbf[B_SIG + st, j]
                    ri = projected_forcing(ri, yi, ss, rho)
                work[W_RS + st, i] = bw * ri
        decay = p[P_DECAY]
        for j in range(N):
            for i in range(n):
                acc = 0.0
                for st in range(4):
                    acc += rbf[B_SIG + st, j] * work[W_RS + st, i]
                W[j, i] = W[j, i] * decay + acc
    if p[P_RESCALE] != 0.0:
        eso_rescale(ke, x[X_X1], x[X_X2], x[X_X3])
    _kalman_advance(dt, p, x, s)


# ---------------------------------------------------------------- robust-adaptive (robust_adaptive.py)


@kernel
def robust_compute(
    t: float,
    q: Arr,
    p: Arr,
    pj: Arr,
    kg: Arr,
    x: Arr,
    s: Arr,
    y: Arr,
    work: Arr,
    tau: Arr,
    rec: Arr,
    at: Ints,
    qz: Arr,
    prev: Arr,
) -> bool:
    """RobustAdaptiveController.compute (+ the Kalman filter's posterior)."""
    _kalman_filter(q, p, kg, x, s)
    _reference(t, pj, work)
    qf = x[K_PPOS]
    gains = _gains(p)
    v = (y[Y_X2], y[Y_X2 + 1]) if p[P_VESO] != 0.0 else (x[K_PVEL, 0], x[K_PVEL, 1])
    sl, Y = ra_sliding(gains, _pair(qf), v, _pair(work[W_QD]), _pair(work[W_VD]), _pair(work[W_AD]))
    f = two_link_friction(_coefficients(p), v[0], v[1])
    theta = to_fixed_tuple(y[Y_TH:Y_BETA], THETA_LEN)
    for i in range(2):
        e, ed = qf[i] - work[W_QD, i], v[i] - work[W_VD, i]
        tau[i] = robust_torque(Y[i], theta, f[i], e, ed, sl[i], y[Y_Z + i], gains, y[Y_BETA])
        work[W_E, i] = e
        work[W_QF, i] = qf[i]
        work[W_XH, i], work[W_XH + 1, i], work[W_XH + 2, i] = y[Y_X1 + i], v[i], p[P_BF] * y[Y_X3 + i]
        work[W_R, i] = sl[i]
        work[W_CHI, i] = 0.0
    return _bound_cycle(q, work, tau, s[S_NN], rec, at, qz, prev)


@kernel
def robust_advance(tau_a: Arr, dt: float, p: Arr, x: Arr, s: Arr, y: Arr, scratch: Arr, work: Arr) -> None:
    """RobustAdaptiveController.advance: classic RK4 of y in sub-steps, then the filter."""
    _observer_input(p, x[K_PPOS], tau_a, work)
    ke, gains = _eso_constants(p), _gains(p)
    veso = p[P_VESO] != 0.0
    # the inputs held over the sample as pairs (views would be counted references in the inner loop)
    qf, u, kv = _pair(x[K_PPOS]), _pair(work[W_U]), _pair(x[K_PVEL])
    qd, vd, ad = _pair(work[W_QD]), _pair(work[W_VD]), _pair(work[W_AD])
    nsub = int(p[P_NSUB])
    h = dt / nsub
    acc, k, ys = scratch[0], scratch[1], scratch[2]
    for _ in range(nsub):
        acc[:] = y
        for st in range(4):
            c, b = RK4_C[st], RK4_B[st]
            if st == 0:
                ys[:] = y
            else:
                for m in range(Y_LEN):
                    ys[m] = y[m] + c * h * k[m]
            robust_rates(ke, gains, veso, qf, u, kv, qd, vd, ad, ys, k)
            for m in range(Y_LEN):
                acc[m] = acc[m] + b * h * k[m]
        y[:] = acc
    if p[P_RESCALE] != 0.0:
        eso_rescale(ke, y[Y_X1:Y_X2], y[Y_X2:Y_X3], y[Y_X3:Y_TH])
    _kalman_advance(dt, p, x, s)


# ---------------------------------------------------------------- pid (pid.py)


@kernel
def pid_compute(
    t: float,
    q: Arr,
    p: Arr,
    pj: Arr,
    kg: Arr,
    x: Arr,
    s: Arr,
    work: Arr,
    tau: Arr,
    rec: Arr,
    at: Ints,
    qz: Arr,
    prev: Arr,
) -> bool:
    """PidController.compute (+ the Kalman filter's posterior)."""
    _kalman_filter(q, p, kg, x, s)
    _reference(t, pj, work)
    n = q.shape[0]
    g = two_link_gravity(_coefficients(p), x[K_PPOS, 0], x[K_PPOS, 1])
    for i in range(n):
        qf, vf = x[K_PPOS, i], x[K_PVEL, i]
        e = work[W_QD, i] - qf
        u = p[P_PKP] * e + p[P_PKI] * x[X_INT, i] + p[P_PKD] * (work[W_VD, i] - vf)
        if p[P_GRAV] != 0.0:
            u = u + g[i]
        tau[i] = u
        work[W_ERR, i] = e
        work[W_E, i] = -e
        work[W_QF, i] = qf
        work[W_XH, i], work[W_XH + 1, i], work[W_XH + 2, i] = qf, vf, 0.0
        work[W_R, i] = 0.0
        work[W_CHI, i] = 0.0
    return _bound_cycle(q, work, tau, s[S_NN], rec, at, qz, prev)


@kernel
def pid_advance(tau_a: Arr, dt: float, p: Arr, x: Arr, s: Arr, work: Arr) -> None:
    """PidController.advance: the integral under zero-order hold, then the filter."""
    for i in range(x.shape[1]):
        x[X_INT, i] = x[X_INT, i] + dt * work[W_ERR, i]
    _kalman_advance(dt, p, x, s)
