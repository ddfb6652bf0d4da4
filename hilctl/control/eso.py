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
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from hilctl.control.base import Vec
from hilctl.control.model import ArmModel, model_terms
from hilctl.control.params import _EsoFields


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
        self.l2 = params.l**2
        self.c1 = k1 / params.l
        self.c2 = k2
        self.c3 = k3 * params.l / params.b_f
        self.b_f = params.b_f
        self.th = tuple(j * params.theta - (j - 1) for j in (1, 2, 3))
        self.A, self.S = ellipsoid(params)
        a = self.A
        self._a = (a[0, 0], a[0, 1], a[0, 2], a[1, 1], a[1, 2], a[2, 2])
        self.S2 = self.S**2
        # |x|^2 below this is inside the ellipsoid whatever the direction (x^T A x <= lam_max |x|^2)
        self.r2_inside = self.S2 / float(np.linalg.eigvalsh(self.A).max())
        self.project = params.eso_projection
        self.deriv1 = self._make_deriv1()

    def deriv(
        self, x1: list[float], x2: list[float], x3: list[float], y: list[float], u: list[float]
    ) -> tuple[list[float], list[float], list[float]]:
        """(x1', x2', x3') per joint, projected onto the ellipsoid's tangent when pushing outward."""
        d1, d2, d3 = [0.0] * self.n, [0.0] * self.n, [0.0] * self.n
        for i in range(self.n):
            d1[i], d2[i], d3[i] = self.deriv1(x1[i], x2[i], x3[i], y[i], u[i])
        return d1, d2, d3

    def _make_deriv1(self) -> Callable[[float, float, float, float, float], tuple[float, float, float]]:
        """One joint's (x1', x2', x3') given its measurement y and known input u.

        A closure over the constants (the hot path calls it 4 n times per RK4 step).
        """
        l2, c1, c2, c3, b_f = self.l2, self.c1, self.c2, self.c3, self.b_f
        th1, th2, th3 = self.th
        a00, a01, a02, a11, a12, a22 = self._a
        S2, project, r2_inside = self.S2, self.project, self.r2_inside
        copysign = math.copysign

        def deriv1(x: float, y: float, z: float, meas: float, u: float) -> tuple[float, float, float]:
            nu = l2 * (meas - x)
            if -1.0 <= nu <= 1.0:
                g1 = g2 = g3 = nu
            else:
                m = -nu if nu < 0.0 else nu
                g1, g2, g3 = copysign(m**th1, nu), copysign(m**th2, nu), copysign(m**th3, nu)
            a = y + c1 * g1
            b = b_f * z + u + c2 * g2
            c = c3 * g3
            if not project or x * x + y * y + z * z < r2_inside:
                return a, b, c
            n0 = a00 * x + a01 * y + a02 * z
            n1 = a01 * x + a11 * y + a12 * z
            n2 = a02 * x + a12 * y + a22 * z
            if x * n0 + y * n1 + z * n2 < S2:
                return a, b, c
            dn = a * n0 + b * n1 + c * n2
            if dn <= 0.0:
                return a, b, c
            k = dn / (n0 * n0 + n1 * n1 + n2 * n2)
            return a - k * n0, b - k * n1, c - k * n2

        return deriv1

    def level(self, x: float, y: float, z: float) -> float:
        """sqrt(x^T A x) of one joint's observer state."""
        a00, a01, a02, a11, a12, a22 = self._a
        v = a00 * x * x + a11 * y * y + a22 * z * z + 2 * (a01 * x * y + a02 * x * z + a12 * y * z)
        return math.sqrt(max(v, 0.0))

    def rescale(self, x1: list[float], x2: list[float], x3: list[float]) -> None:
        """Pull each joint's state back onto the ellipsoid if a finite step left it (in place)."""
        for i in range(self.n):
            lev = self.level(x1[i], x2[i], x3[i])
            if lev > self.S:
                f = self.S / lev
                x1[i] *= f
                x2[i] *= f
                x3[i] *= f


def solve_small(M: list[list[float]], b: list[float]) -> list[float]:
    """M^-1 b; closed form for 1 and 2 joints (the hot path), numpy beyond."""
    if len(b) == 2:
        (a, c), (d, e) = M
        det = a * e - c * d
        return [(e * b[0] - c * b[1]) / det, (a * b[1] - d * b[0]) / det]
    if len(b) == 1:
        return [b[0] / M[0][0]]
    return [float(x) for x in np.linalg.solve(np.asarray(M), np.asarray(b))]


def observer_input(model: ArmModel, q: list[float], tau_applied: Vec) -> list[float]:
    """u = Mo(q)^-1 (tau_a - Go(q)), the known part of the ESO's x2' (held over the sample)."""
    ta = tau_applied.tolist() if isinstance(tau_applied, np.ndarray) else [float(x) for x in tau_applied]
    M, _, _, G = model_terms(model, q, [0.0] * len(q))
    return solve_small(M, [t - g for t, g in zip(ta, G)])
