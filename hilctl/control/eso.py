"""The Guo-Zhao fractional-power ("fal") extended state observer with its ellipsoid projection.

Per joint i (SPEC 2 steps 6-7, eqs. 13 and 16-17), nu = l^2 (y_i - x1):

    x1' = x2 + (k1/l) g1(nu)
    x2' = B_f x3 + u_i + k2 g2(nu)          u = Mo(q)^-1 (tau_a - Go(q))
    x3' = (k3 l / B_f) g3(nu)

with g_j Han's fal(nu, theta_j, 1), theta_j = j theta - (j - 1). In the linear zone the error
polynomial is s^3 + k1 l s^2 + k2 l^2 s + k3 l^3. The projection removes the outward component of
x' on the ellipsoid x^T A x = S^2 (A = L^-1 P^-1 L^-1, L = diag(l^2, l, B_f), K^T P + P K = -I),
solved once here as a 9x9 linear system (scipy's Schur-based solver would cost the daemon's
start-up 0.3-0.8 s of imports). Scalar arithmetic: the hot path runs it 4 times per RK4 step.
The per-joint math (``fal``, ``eso_rates``, ``eso_rescale``, ``solve2``) is ``@jitable``: the
compiled core runs these same functions.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from hilctl.control.base import Vec
from hilctl.control.jitable import Floats, MutFloats, jitable
from hilctl.control.model import ArmModel, model_terms
from hilctl.control.params import _EsoFields


class EsoConstants(NamedTuple):
    """The observer's constants in the order ``eso_rates`` unpacks them (the compiled core's slots)."""

    l2: float  # l^2, the scale of nu
    c1: float  # k1 / l
    c2: float  # k2
    c3: float  # k3 l / B_f
    b_f: float  # B_f
    th1: float  # fal exponents theta_j = j theta - (j - 1)
    th2: float
    th3: float
    a00: float  # the ellipsoid's A (symmetric: upper triangle)
    a01: float
    a02: float
    a11: float
    a12: float
    a22: float
    S: float  # its level
    S2: float  # S^2
    r2_inside: float  # |x|^2 below this is inside whatever the direction (x^T A x <= lam_max |x|^2)
    project: float  # 1.0: apply eq. (16)'s projection, 0.0: not


@jitable
def fal(nu: float, theta: float) -> float:
    """Han's fal with a unit linear zone: nu inside |nu| <= 1, sign(nu)|nu|^theta outside."""
    if -1.0 <= nu <= 1.0:
        return nu
    return math.copysign(abs(nu) ** theta, nu)


def lyapunov(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """X with a X + X a^T = q for a small real a (scipy's ``solve_continuous_lyapunov``).

    Column-major vec: (I kron a + a kron I) vec(X) = vec(q), exact up to round-off for the
    observer's 3x3; unique when no two eigenvalues of a sum to zero (a Hurwitz a is fine).
    """
    n = a.shape[0]
    eye = np.eye(n)
    x = np.linalg.solve(np.kron(eye, a) + np.kron(a, eye), q.reshape(-1, order="F"))
    return x.reshape((n, n), order="F")


def ellipsoid(params: _EsoFields) -> tuple[np.ndarray, float]:
    """(A, S) of eqs. (16)-(17): the observer stays where sqrt(x^T A x) <= S."""
    k1, k2, k3 = params.eso_gains
    K = np.array([[-k1, 1.0, 0.0], [-k2, 0.0, 1.0], [-k3, 0.0, 0.0]])
    P = lyapunov(K.T, -np.eye(3))
    Linv = np.diag([1.0 / params.l**2, 1.0 / params.l, 1.0 / params.b_f])
    A = Linv @ np.linalg.inv(P) @ Linv
    A = 0.5 * (A + A.T)
    lam_norm = math.sqrt(float(np.linalg.eigvalsh(A).max()))
    S = lam_norm * math.sqrt(params.beta_q_rad**2 + params.beta**2 + 1.0)
    return A, S


def linear_poles(params: _EsoFields) -> np.ndarray:
    """Roots of s^3 + k1 l s^2 + k2 l^2 s + k3 l^3 (the observer's fastest dynamics)."""
    k1, k2, k3 = params.eso_gains
    return _poles(k1, k2, k3, params.l)


@functools.lru_cache(maxsize=64)
def _poles(k1: float, k2: float, k3: float, l: float) -> np.ndarray:
    # cached: a realtime loop that skips a deadline asks again for the longer sample (np.roots
    # costs ~100 us); read-only so the cached array cannot be changed by a caller
    poles = np.roots([1.0, k1 * l, k2 * l * l, k3 * l**3])
    poles.flags.writeable = False
    return poles


def substeps_for(params: _EsoFields, dt: float, extra_rate: float = 0.0) -> int:
    """RK4 sub-steps per sample so that |lambda| h stays within ``rk4_lambda_h_max``."""
    if params.substeps != "auto":
        return int(params.substeps)
    rate = max(float(np.abs(linear_poles(params)).max()), extra_rate)
    return max(1, math.ceil(rate * dt / params.rk4_lambda_h_max))


class FalEso:
    """Observer constants and its right-hand side for n joints (the states live in the controller)."""

    def __init__(self, params: _EsoFields, n: int) -> None:
        self.n = n
        self.params = params
        k1, k2, k3 = params.eso_gains
        theta, l, b_f = params.theta, params.l, params.b_f
        self.A, self.S = ellipsoid(params)
        a = self.A.tolist()
        S2 = self.S**2
        self.k = EsoConstants(
            l2=l**2,
            c1=k1 / l,
            c2=k2,
            c3=k3 * l / b_f,
            b_f=b_f,
            th1=theta,
            th2=2 * theta - 1,
            th3=3 * theta - 2,
            a00=a[0][0],
            a01=a[0][1],
            a02=a[0][2],
            a11=a[1][1],
            a12=a[1][2],
            a22=a[2][2],
            S=self.S,
            S2=S2,
            r2_inside=S2 / float(np.linalg.eigvalsh(self.A).max()),
            project=float(params.eso_projection),
        )
        #: one joint's (x1', x2', x3') given its measurement and known input: ``eso_rates`` on these constants
        self.deriv1: Callable[[float, float, float, float, float], tuple[float, float, float]] = functools.partial(
            eso_rates, self.k
        )

    def deriv(
        self, x1: list[float], x2: list[float], x3: list[float], y: list[float], u: list[float]
    ) -> tuple[list[float], list[float], list[float]]:
        """(x1', x2', x3') per joint, projected onto the ellipsoid's tangent when pushing outward."""
        d1, d2, d3 = [0.0] * self.n, [0.0] * self.n, [0.0] * self.n
        for i in range(self.n):
            d1[i], d2[i], d3[i] = eso_rates(self.k, x1[i], x2[i], x3[i], y[i], u[i])
        return d1, d2, d3

    def level(self, x: float, y: float, z: float) -> float:
        """sqrt(x^T A x) of one joint's observer state."""
        return eso_level(self.k, x, y, z)

    def rescale(self, x1: list[float], x2: list[float], x3: list[float]) -> None:
        """Pull each joint's state back onto the ellipsoid if a finite step left it (in place)."""
        eso_rescale(self.k, x1, x2, x3)


@jitable
def eso_injection1(k: Floats, meas: float, x: float) -> float:
    """The output injection (k1/l) g1(nu) of x1' in eq. (13), nu = l^2 (y - x1)."""
    l2, c1, _c2, _c3, _b_f, th1, _th2, _th3, _a00, _a01, _a02, _a11, _a12, _a22, _S, _S2, _r2, _pr = k
    return c1 * fal(l2 * (meas - x), th1)


@jitable
def eso_rates(k: Floats, x: float, y: float, z: float, meas: float, u: float) -> tuple[float, float, float]:
    """One joint's (x1', x2', x3') of eq. (13) given its measurement and known input u, with eq.
    (16)'s projection: on or outside the ellipsoid x^T A x >= S^2 and pushing outward, the outward
    component along n = A x is removed (SPEC 2 steps 6-7). ``k`` holds ``EsoConstants``."""
    l2, c1, c2, c3, b_f, th1, th2, th3, a00, a01, a02, a11, a12, a22, _S, S2, r2_inside, project = k
    nu = l2 * (meas - x)
    if -1.0 <= nu <= 1.0:
        g1 = g2 = g3 = nu
    else:
        m = -nu if nu < 0.0 else nu
        g1, g2, g3 = math.copysign(m**th1, nu), math.copysign(m**th2, nu), math.copysign(m**th3, nu)
    a = y + c1 * g1
    b = b_f * z + u + c2 * g2
    c = c3 * g3
    if project == 0.0 or x * x + y * y + z * z < r2_inside:
        return a, b, c
    n0 = a00 * x + a01 * y + a02 * z
    n1 = a01 * x + a11 * y + a12 * z
    n2 = a02 * x + a12 * y + a22 * z
    if x * n0 + y * n1 + z * n2 < S2:
        return a, b, c
    dn = a * n0 + b * n1 + c * n2
    if dn <= 0.0:
        return a, b, c
    kp = dn / (n0 * n0 + n1 * n1 + n2 * n2)
    return a - kp * n0, b - kp * n1, c - kp * n2


@jitable
def eso_level(k: Floats, x: float, y: float, z: float) -> float:
    """sqrt(x^T A x) of one joint's observer state (``k`` holds ``EsoConstants``)."""
    _l2, _c1, _c2, _c3, _b_f, _th1, _th2, _th3, a00, a01, a02, a11, a12, a22, _S, _S2, _r2, _pr = k
    v = a00 * x * x + a11 * y * y + a22 * z * z + 2 * (a01 * x * y + a02 * x * z + a12 * y * z)
    return math.sqrt(max(v, 0.0))


@jitable
def eso_rescale(k: Floats, x1: MutFloats, x2: MutFloats, x3: MutFloats) -> None:
    """Pull each joint's state back onto the ellipsoid if a finite step left it (in place)."""
    _l2, _c1, _c2, _c3, _b_f, _th1, _th2, _th3, _a00, _a01, _a02, _a11, _a12, _a22, S, _S2, _r2, _pr = k
    for i in range(len(x1)):
        lev = eso_level(k, x1[i], x2[i], x3[i])
        if lev > S:
            f = S / lev
            x1[i] *= f
            x2[i] *= f
            x3[i] *= f


@jitable
def solve2(M: Sequence[Floats], b0: float, b1: float) -> tuple[float, float]:
    """M^-1 b for a 2x2 M in closed form."""
    (a, c), (d, e) = M
    det = a * e - c * d
    return (e * b0 - c * b1) / det, (a * b1 - d * b0) / det


def solve_small(M: Sequence[Sequence[float]], b: list[float]) -> list[float]:
    """M^-1 b; closed form for 1 and 2 joints (the hot path), numpy beyond."""
    if len(b) == 2:
        return list(solve2(M, b[0], b[1]))
    if len(b) == 1:
        return [b[0] / M[0][0]]
    return [float(x) for x in np.linalg.solve(np.asarray(M), np.asarray(b))]


def observer_input(model: ArmModel, q: list[float], tau_applied: Vec) -> list[float]:
    """u = Mo(q)^-1 (tau_a - Go(q)), the known part of the ESO's x2' (held over the sample)."""
    ta = tau_applied.tolist() if isinstance(tau_applied, np.ndarray) else [float(x) for x in tau_applied]
    M, _, _, G = model_terms(model, q, [0.0] * len(q))
    return solve_small(M, [t - g for t, g in zip(ta, G)])
