"""Nominal rigid-body model M(q) qdd + C(q, qd) qd + F(qd) + G(q) = tau, and the paper's 2-link arm.

Controllers only see the ``ArmModel`` protocol, so a 7-joint model can replace the 2-link one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hilctl.control.jitable import Floats, jitable

Vec = NDArray[np.float64]
Mat = NDArray[np.float64]


class Coefficients(NamedTuple):
    """The 2-link model's base parameters, in the order its ``@jitable`` terms unpack them."""

    a: float  # M11 = a + 2b cos q2
    b: float  # M12 = c + b cos q2; C's b sin q2
    c: float  # M22
    g1: float  # G1 = g1 cos q1 + g2 cos(q1 + q2)
    g2: float  # G2 = g2 cos(q1 + q2)
    viscous: float  # F = viscous qd


#: M, C, F, G of one configuration as nested sequences (tuples from ``TwoLinkModel.terms``)
Terms = tuple[Sequence[Sequence[float]], Sequence[Sequence[float]], Sequence[float], Sequence[float]]


class ArmModel(Protocol):
    """The four terms of the manipulator equation, evaluated numerically."""

    @property
    def n(self) -> int: ...

    def M(self, q: Vec) -> Mat: ...

    def C(self, q: Vec, qd: Vec) -> Mat: ...

    def F(self, qd: Vec) -> Vec: ...

    def G(self, q: Vec) -> Vec: ...


@dataclass(frozen=True)
class TwoLinkParams:
    """Paper section 6: point masses at the link tips plus I_i = m_i l_i^2 / 4 about each tip.

    ``viscous_nms`` is F = viscous * qd (the paper's 0.5); ``g_m_s2`` is 9.8 as in the paper.
    """

    m1_kg: float = 1.7
    m2_kg: float = 2.0
    l1_m: float = 0.41
    l2_m: float = 0.41
    g_m_s2: float = 9.8
    viscous_nms: float = 0.5

    def __post_init__(self) -> None:
        for name in ("m1_kg", "m2_kg", "l1_m", "l2_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")

    @property
    def i1(self) -> float:
        return self.m1_kg * self.l1_m**2 / 4

    @property
    def i2(self) -> float:
        return self.m2_kg * self.l2_m**2 / 4

    def scaled(self, mass: float = 1.0, length: float = 1.0) -> TwoLinkParams:
        """The paper's mismatch cases: every mass times ``mass``, every length times ``length``."""
        return TwoLinkParams(
            self.m1_kg * mass,
            self.m2_kg * mass,
            self.l1_m * length,
            self.l2_m * length,
            self.g_m_s2,
            self.viscous_nms,
        )


class TwoLinkModel:
    """The paper's analytic 2-link model (SPEC section 1), q measured from the horizontal."""

    def __init__(self, params: TwoLinkParams | None = None) -> None:
        self.params = params or TwoLinkParams()
        p = self.params
        self._a = p.m1_kg * p.l1_m**2 + p.m2_kg * (p.l1_m**2 + p.l2_m**2) + p.i1 + p.i2
        self._b = p.m2_kg * p.l1_m * p.l2_m
        self._c = p.m2_kg * p.l2_m**2 + p.i2
        # SPEC item: the paper's "m1 l2" is read as (m1 + m2) l1 physically; we keep the
        # physical form so the MuJoCo plant agrees (identical numbers when l1 == l2).
        self._g1 = (p.m1_kg + p.m2_kg) * p.l1_m * p.g_m_s2
        self._g2 = p.m2_kg * p.l2_m * p.g_m_s2
        self._coef = Coefficients(self._a, self._b, self._c, self._g1, self._g2, p.viscous_nms)

    @property
    def n(self) -> int:
        return 2

    @property
    def coefficients(self) -> Coefficients:
        """(a, b, c, g1, g2, viscous): M11 = a + 2b cos q2, M12 = c + b cos q2, M22 = c,
        G = (g1 cos q1 + g2 cos(q1 + q2), g2 cos(q1 + q2)), F = viscous qd (for compiled kernels)."""
        return self._coef

    def M(self, q: Vec) -> Mat:
        return np.array(two_link_mass(self._coef, q[1]))

    def C(self, q: Vec, qd: Vec) -> Mat:
        return np.array(two_link_coriolis(self._coef, q[1], qd[0], qd[1]))

    def F(self, qd: Vec) -> Vec:
        out: Vec = self.params.viscous_nms * np.asarray(qd, dtype=float)
        return out

    def G(self, q: Vec) -> Vec:
        return np.array(two_link_gravity(self._coef, q[0], q[1]))

    def terms(self, q: Sequence[float], qd: Sequence[float]) -> Terms:
        """M, C, F, G in Python floats: the same numbers, cheaper on a per-cycle hot path."""
        return two_link_terms(self._coef, q[0], q[1], qd[0], qd[1])


Pair = tuple[float, float]


@jitable
def two_link_mass(coef: Floats, q1: float) -> tuple[Pair, Pair]:
    """M(q) of SPEC 1 from ``TwoLinkModel.coefficients``: M11 = a + 2b cos q2, M12 = c + b cos q2, M22 = c."""
    a, b, c, _g1, _g2, _visc = coef
    c2 = math.cos(q1)
    m12 = c + b * c2
    return (a + 2 * b * c2, m12), (m12, c)


@jitable
def two_link_coriolis(coef: Floats, q1: float, v0: float, v1: float) -> tuple[Pair, Pair]:
    """C(q, qd) of SPEC 1 with b' = b sin q2: [[-b' qd2, -b' (qd1 + qd2)], [b' qd1, 0]]."""
    _a, b0, _c, _g1, _g2, _visc = coef
    b = b0 * math.sin(q1)
    return (-b * v1, -b * (v0 + v1)), (b * v0, 0.0)


@jitable
def two_link_gravity(coef: Floats, q0: float, q1: float) -> Pair:
    """G(q) of SPEC 1: (g1 cos q1 + g2 cos(q1 + q2), g2 cos(q1 + q2))."""
    _a, _b, _c, g1, g2, _visc = coef
    c12 = math.cos(q0 + q1)
    return g1 * math.cos(q0) + g2 * c12, g2 * c12


@jitable
def two_link_friction(coef: Floats, v0: float, v1: float) -> Pair:
    """F(qd) = viscous qd."""
    _a, _b, _c, _g1, _g2, visc = coef
    return visc * v0, visc * v1


@jitable
def two_link_terms(
    coef: Floats, q0: float, q1: float, v0: float, v1: float
) -> tuple[tuple[Pair, Pair], tuple[Pair, Pair], Pair, Pair]:
    """(M, C, F, G) of the 2-link model at (q, qd)."""
    return (
        two_link_mass(coef, q1),
        two_link_coriolis(coef, q1, v0, v1),
        two_link_friction(coef, v0, v1),
        two_link_gravity(coef, q0, q1),
    )


def model_terms(model: ArmModel, q: Sequence[float], qd: Sequence[float]) -> Terms:
    """(M, C, F, G) as Python sequences, through the model's ``terms`` fast path when it has one."""
    fast = getattr(model, "terms", None)
    if fast is not None:
        return fast(q, qd)  # type: ignore[no-any-return]
    qa, va = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    return model.M(qa).tolist(), model.C(qa, va).tolist(), model.F(va).tolist(), model.G(qa).tolist()
