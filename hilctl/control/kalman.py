"""Kalman-filter front end on measured joint positions (SPEC section 5), shared by every controller.

One constant-velocity filter per joint, all with the same F, H, Q, R and prior. Their covariance
recursion does not depend on the measurements, so it is run once at set-up through filterpy's
``KalmanFilter`` and the gain sequence K_k is stored until it converges; the hot path then only
applies x+ = x- + K_k (z - x-_pos) and x- = F x+ per joint in scalar arithmetic. The outputs equal
filterpy's step-by-step filter to round-off (tested) at a fraction of its per-call cost.

Like the controllers, ``filter`` does not move the state and ``advance`` commits it and predicts.
Disabled, the front end passes positions through and differentiates them for a velocity.
filterpy (and the scipy.stats it pulls in, about a second of start-up) is imported only when a
filter is enabled: a deployment with the filter off never loads it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hilctl.control.params import KalmanParams

if TYPE_CHECKING:
    from filterpy.kalman import KalmanFilter

_MAX_GAIN_STEPS = 100_000
_GAIN_TOL = 1e-15


def make_joint_filter(params: KalmanParams, period_s: float, q0: float = 0.0) -> KalmanFilter:
    """The per-joint filterpy filter of SPEC 5 (state [position, velocity], measured position)."""
    from filterpy.common import Q_discrete_white_noise
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F = np.array([[1.0, period_s], [0.0, 1.0]])
    kf.H = np.array([[1.0, 0.0]])
    kf.Q = Q_discrete_white_noise(dim=2, dt=period_s, var=params.sigma_a_rad_s2**2)
    kf.R = np.array([[params.sigma_q_rad**2]])
    kf.P = np.diag([params.sigma_q_rad**2, params.initial_velocity_std_rad_s**2])
    kf.x = np.array([[q0], [0.0]])
    return kf


def gain_schedule(params: KalmanParams, period_s: float) -> list[tuple[float, float]]:
    """Kalman gains of successive updates (update, predict, update, ...) until they converge."""
    kf = make_joint_filter(params, period_s)
    gains: list[tuple[float, float]] = []
    for _ in range(_MAX_GAIN_STEPS):
        kf.update(np.array([[0.0]]))
        k = (float(kf.K[0, 0]), float(kf.K[1, 0]))
        if gains and abs(k[0] - gains[-1][0]) < _GAIN_TOL and abs(k[1] - gains[-1][1]) < _GAIN_TOL:
            break
        gains.append(k)
        kf.predict()
    return gains


class KalmanFrontEnd:
    """Filtered positions and velocities for n joints; ``filter`` then ``advance`` once per sample."""

    def __init__(self, n: int, period_s: float, params: KalmanParams) -> None:
        if period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.n = n
        self.params = params
        self.enabled = params.enabled
        self._gains = gain_schedule(params, period_s) if params.enabled else []
        self._k = 0
        self._pos = [0.0] * n
        self._vel = [0.0] * n
        self._post_pos = [0.0] * n
        self._post_vel = [0.0] * n
        self._last_q: list[float] | None = None
        self._dt = period_s

    def reset(self, q: Sequence[float]) -> None:
        """Prior at the first measurement: position q, velocity 0."""
        self._k = 0
        self._pos = [float(x) for x in q]
        self._vel = [0.0] * self.n
        self._post_pos = list(self._pos)
        self._post_vel = [0.0] * self.n
        self._last_q = None

    def filter(self, q: Sequence[float] | NDArray[np.float64]) -> tuple[list[float], list[float]]:
        """Posterior (positions, velocities) given this measurement; the state does not move."""
        # Python floats throughout: numpy scalars would slow every downstream scalar operation
        q = q.tolist() if isinstance(q, np.ndarray) else [float(x) for x in q]
        if not self.enabled:
            pos = q
            last = self._last_q
            vel = [0.0] * self.n if last is None else [(a - b) / self._dt for a, b in zip(pos, last)]
            self._post_pos, self._post_vel = pos, vel
            return pos, vel
        g = self._gains
        k0, k1 = g[self._k] if self._k < len(g) else g[-1]
        pos, vel = self._pos, self._vel
        post_p = [0.0] * self.n
        post_v = [0.0] * self.n
        for i in range(self.n):
            y = q[i] - pos[i]
            post_p[i] = pos[i] + k0 * y
            post_v[i] = vel[i] + k1 * y
        self._post_pos, self._post_vel = post_p, post_v
        return post_p, post_v

    def advance(self, dt: float) -> None:
        """Commit the last posterior and predict over dt (constant velocity)."""
        if not self.enabled:
            self._last_q = self._post_pos
            self._dt = dt
            return
        self._k += 1
        self._vel = self._post_vel
        self._pos = [p + dt * v for p, v in zip(self._post_pos, self._post_vel)]
