"""Desired joint trajectories q_d(t) with their first two derivatives."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hilctl.control.jitable import jitable

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class Sinusoid:
    """q_d,i(t) = offset_i + amplitude_i * sin(omega_i t + phase_i), per joint.

    The paper's nominal q_d = [sin 0.5t, cos 0.5t] is phase (0, pi/2); its experiment's
    [sin 0.5t + 1.5, sin 0.5t] is offset (1.5, 0).
    """

    amplitude_rad: tuple[float, ...] = (1.0, 1.0)
    omega_rad_s: tuple[float, ...] = (0.5, 0.5)
    phase_rad: tuple[float, ...] = (0.0, np.pi / 2)
    offset_rad: tuple[float, ...] = (0.0, 0.0)

    def __post_init__(self) -> None:
        n = len(self.amplitude_rad)
        if not (len(self.omega_rad_s) == len(self.phase_rad) == len(self.offset_rad) == n):
            raise ValueError("amplitude, omega, phase and offset need one entry per joint")

    @property
    def n(self) -> int:
        return len(self.amplitude_rad)

    def __call__(self, t: float) -> tuple[Vec, Vec, Vec]:
        """(q_d, qdot_d, qddot_d) at time t seconds."""
        a = np.asarray(self.amplitude_rad)
        w = np.asarray(self.omega_rad_s)
        arg = w * t + np.asarray(self.phase_rad)
        s, c = np.sin(arg), np.cos(arg)
        return np.asarray(self.offset_rad) + a * s, a * w * c, -a * w * w * s

    def sample(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Same as ``__call__`` in Python floats (cheaper on a per-cycle hot path)."""
        q, v, a = [], [], []
        for amp, w, ph, off in zip(self.amplitude_rad, self.omega_rad_s, self.phase_rad, self.offset_rad):
            qi, vi, ai = sinusoid(amp, w, ph, off, t)
            q.append(qi)
            v.append(vi)
            a.append(ai)
        return q, v, a

    def bounds(self) -> tuple[Vec, Vec]:
        """Per-joint velocity and acceleration bounds (the paper's B_v, B_a)."""
        a = np.abs(np.asarray(self.amplitude_rad))
        w = np.abs(np.asarray(self.omega_rad_s))
        return a * w, a * w * w


@jitable
def sinusoid(amp: float, w: float, phase: float, offset: float, t: float) -> tuple[float, float, float]:
    """One joint's (q_d, qdot_d, qddot_d) at time t."""
    arg = w * t + phase
    s, c = math.sin(arg), math.cos(arg)
    return offset + amp * s, amp * w * c, -amp * w * w * s
