"""Nominal rigid-body model M(q) qdd + C(q, qd) qd + F(qd) + G(q) = tau, and the paper's 2-link arm.

Controllers only see the ``ArmModel`` protocol, so a 7-joint model can replace the 2-link one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]
Mat = NDArray[np.float64]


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

    @property
    def n(self) -> int:
        return 2

    @property
    def coefficients(self) -> tuple[float, float, float, float, float, float]:
        """(a, b, c, g1, g2, viscous): M11 = a + 2b cos q2, M12 = c + b cos q2, M22 = c,
        G = (g1 cos q1 + g2 cos(q1 + q2), g2 cos(q1 + q2)), F = viscous qd (for compiled kernels)."""
        return self._a, self._b, self._c, self._g1, self._g2, self.params.viscous_nms

    def M(self, q: Vec) -> Mat:
        c2 = math.cos(q[1])
        m12 = self._c + self._b * c2
        return np.array([[self._a + 2 * self._b * c2, m12], [m12, self._c]])

    def C(self, q: Vec, qd: Vec) -> Mat:
        b = self._b * math.sin(q[1])
        return np.array([[-b * qd[1], -b * (qd[0] + qd[1])], [b * qd[0], 0.0]])

    def F(self, qd: Vec) -> Vec:
        out: Vec = self.params.viscous_nms * np.asarray(qd, dtype=float)
        return out

    def G(self, q: Vec) -> Vec:
        c12 = math.cos(q[0] + q[1])
        return np.array([self._g1 * math.cos(q[0]) + self._g2 * c12, self._g2 * c12])

    def terms(
        self, q: Sequence[float], qd: Sequence[float]
    ) -> tuple[list[list[float]], list[list[float]], list[float], list[float]]:
        """M, C, F, G in Python floats: the same numbers, cheaper on a per-cycle hot path."""
        c2, b = math.cos(q[1]), self._b * math.sin(q[1])
        c12 = math.cos(q[0] + q[1])
        m12 = self._c + self._b * c2
        v = self.params.viscous_nms
        return (
            [[self._a + 2 * self._b * c2, m12], [m12, self._c]],
            [[-b * qd[1], -b * (qd[0] + qd[1])], [b * qd[0], 0.0]],
            [v * qd[0], v * qd[1]],
            [self._g1 * math.cos(q[0]) + self._g2 * c12, self._g2 * c12],
        )


def model_terms(
    model: ArmModel, q: Sequence[float], qd: Sequence[float]
) -> tuple[list[list[float]], list[list[float]], list[float], list[float]]:
    """(M, C, F, G) as Python lists, through the model's ``terms`` fast path when it has one."""
    fast = getattr(model, "terms", None)
    if fast is not None:
        return fast(q, qd)  # type: ignore[no-any-return]
    qa, va = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    return model.M(qa).tolist(), model.C(qa, va).tolist(), model.F(va).tolist(), model.G(qa).tolist()
