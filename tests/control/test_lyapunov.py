"""The observer's numpy Lyapunov solve against scipy's (scipy stays a test dependency only)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from hilctl.control.eso import lyapunov
from hilctl.control.params import EsoRbfParams, RobustAdaptiveParams


def _observer_matrix(k1: float, k2: float, k3: float) -> np.ndarray:
    return np.array([[-k1, 1.0, 0.0], [-k2, 0.0, 1.0], [-k3, 0.0, 0.0]])


def _check(a: np.ndarray, q: np.ndarray) -> None:
    ours, ref = lyapunov(a, q), solve_continuous_lyapunov(a, q)
    assert np.abs(ours - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
    assert np.abs(a @ ours + ours @ a.T - q).max() <= 1e-12 * max(1.0, np.abs(ours).max())


@pytest.mark.parametrize("params", [EsoRbfParams(), RobustAdaptiveParams()])
def test_shipped_gains_match_scipy(params: EsoRbfParams | RobustAdaptiveParams) -> None:
    _check(_observer_matrix(*params.eso_gains).T, -np.eye(3))


def test_random_stable_gains_match_scipy() -> None:
    rng = np.random.default_rng(1)
    checked = 0
    while checked < 200:
        k1, k2, k3 = rng.uniform(0.05, 20.0, 3)
        if k1 * k2 <= k3:  # Routh-Hurwitz for s^3 + k1 s^2 + k2 s + k3
            continue
        _check(_observer_matrix(k1, k2, k3).T, -np.eye(3))
        checked += 1


def test_random_stable_matrices_and_right_sides_match_scipy() -> None:
    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 4):
        m = rng.normal(size=(n, n))
        a = m - (np.abs(np.linalg.eigvals(m).real).max() + 0.5) * np.eye(n)
        q = rng.normal(size=(n, n))
        _check(a, q + q.T)
