"""An independent reference of the paper's nominal loop: equations of SPEC section 2, nothing else.

Written from the paper (via SPEC) without importing hilctl's controller, model or plant: its own
M, C, F, G, its own fal-ESO with the ellipsoid projection (16)-(17), eq. (20)-(21), (26), (29)-(32),
the two-sided NN projection, one fixed-step RK4 over plant and controller together (the controller
evaluated at every stage, as Simulink does). Used by tests/sim/test_continuous.py and
bench/bench_campaign.py.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_continuous_lyapunov

Arr = NDArray[np.float64]
G_ACC = 9.8


def arm(q: Arr, qd: Arr, m1: float, m2: float, l1: float, l2: float) -> tuple[Arr, Arr, Arr, Arr]:
    """M, C, F, G of section 6 (I_i = m_i l_i^2 / 4; G1's 'm1 l2' read as (m1 + m2) l1, equal here)."""
    i1, i2 = m1 * l1**2 / 4, m2 * l2**2 / 4
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    m11 = m1 * l1**2 + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2) + i1 + i2
    m12 = m2 * (l2**2 + l1 * l2 * c2) + i2
    M = np.array([[m11, m12], [m12, m2 * l2**2 + i2]])
    b = m2 * l1 * l2 * s2
    C = np.array([[-b * qd[1], -b * (qd[0] + qd[1])], [b * qd[0], 0.0]])
    F = 0.5 * qd
    g2 = m2 * l2 * G_ACC * np.cos(q[0] + q[1])
    G = np.array([(m1 + m2) * l1 * G_ACC * np.cos(q[0]) + g2, g2])
    return M, C, F, G


class PaperLoop:
    """The nominal case's closed loop as one ODE: x = [q, qdot, xhat (2x3), chi, W (30x2)]."""

    def __init__(self, x1_start: str = "zero", mass: float = 1.0, length: float = 1.0) -> None:
        self.nom = (1.7, 2.0, 0.41, 0.41)
        self.plant = (1.7 * mass, 2.0 * mass, 0.41 * length, 0.41 * length)
        self.K1, self.K2, self.alpha, self.beta = 1.8, 49.8, 11.0, 1.5
        self.a = self.alpha / (1 + 2 * self.beta)
        self.tau_n, self.iota, self.gamma, self.rho, self.p = 40.0, 0.5, 30.0, 0.001, 1.5
        self.l, self.k, self.bf, self.theta = 130.0, (3.0, 3.0, 1.0), 50.0, 0.7
        self.mu = -3 + 6 * np.arange(30) / 29
        K = np.array([[-self.k[0], 1, 0], [-self.k[1], 0, 1], [-self.k[2], 0, 0]], dtype=float)
        P = solve_continuous_lyapunov(K.T, -np.eye(3))
        Li = np.diag([1 / self.l**2, 1 / self.l, 1 / self.bf])
        self.A = Li @ np.linalg.inv(P) @ Li
        self.S = np.sqrt(np.linalg.eigvalsh(self.A).max()) * np.sqrt(np.pi**2 + self.beta**2 + 1)
        self.x1_start = x1_start

    def start(self) -> Arr:
        q0 = np.array([0.5, 0.5])
        xhat = np.zeros((2, 3))
        if self.x1_start == "q0":
            xhat[:, 0] = q0
        return np.concatenate([q0, np.zeros(2), xhat.ravel(), np.zeros(2), np.zeros(60)])

    @staticmethod
    def reference(t: float) -> tuple[Arr, Arr, Arr]:
        return (
            np.array([np.sin(0.5 * t), np.cos(0.5 * t)]),
            np.array([0.5 * np.cos(0.5 * t), -0.5 * np.sin(0.5 * t)]),
            np.array([-0.25 * np.sin(0.5 * t), -0.25 * np.cos(0.5 * t)]),
        )

    def torque(self, t: float, x: Arr) -> tuple[Arr, dict[str, Arr]]:
        q, xh, chi, W = x[0:2], x[4:10].reshape(2, 3), x[10:12], x[12:].reshape(30, 2)
        qd, vd, ad = self.reference(t)
        e = q - qd
        ed = xh[:, 1] - vd
        th = np.tanh(e)
        r = ed + self.a * th + self.alpha * chi
        Mo, Co, Fo, Go = arm(qd, vd, *self.nom)
        h = (
            Mo @ (self.a * ed / np.cosh(e) ** 2 - self.alpha * self.K2 * chi + self.alpha**2 * th - ad)
            + Co @ (-vd + self.a * th + self.alpha * chi)
            - Fo
            - Go
        )
        z = np.concatenate([[1.0], xh[:, 0], xh[:, 1], qd, vd, ad])
        sigma = np.exp(-np.sum((z[None, :] - self.mu[:, None]) ** 2, axis=1) / (2 * self.p))
        nn = np.clip(W.T @ sigma, -self.iota * self.tau_n, self.iota * self.tau_n)
        tau = self.K1 * chi - h - nn
        return tau, {"e": e, "th": th, "r": r, "sigma": sigma}

    def rates(self, t: float, x: Arr) -> tuple[Arr, Arr]:
        q, v, xh, chi, W = x[0:2], x[2:4], x[4:10].reshape(2, 3), x[10:12], x[12:].reshape(30, 2)
        tau, s = self.torque(t, x)
        M, C, F, G = arm(q, v, *self.plant)
        qdd = np.linalg.solve(M, tau - C @ v - F - G)
        Mo, _, _, Go = arm(q, np.zeros(2), *self.nom)
        u = np.linalg.solve(Mo, tau - Go)
        dxh = np.zeros((2, 3))
        for i in range(2):
            nu = self.l**2 * (q[i] - xh[i, 0])
            g = [nu if abs(nu) <= 1 else abs(nu) ** (j * self.theta - (j - 1)) * np.sign(nu) for j in (1, 2, 3)]
            d = np.array(
                [
                    xh[i, 1] + self.k[0] / self.l * g[0],
                    self.bf * xh[i, 2] + u[i] + self.k[1] * g[1],
                    self.k[2] * self.l / self.bf * g[2],
                ]
            )
            nvec = self.A @ xh[i]
            if np.sqrt(xh[i] @ nvec) >= self.S and d @ nvec > 0:
                d = d - nvec * (nvec @ d) / (nvec @ nvec)
            dxh[i] = d
        dchi = -self.K1 * s["r"] - self.K2 * chi + self.alpha * s["th"]
        sigma = s["sigma"]
        dW = np.zeros((30, 2))
        for i in range(2):
            wd = self.gamma * (sigma * s["r"][i] - self.rho * W[:, i])
            y = W[:, i] @ sigma
            grad = np.sign(y) * sigma
            if abs(y) - self.iota * self.tau_n >= 0 and wd @ grad > 0:
                wd = wd - self.gamma * grad * (grad @ wd) / (self.gamma * grad @ grad)
            dW[:, i] = wd
        return np.concatenate([v, qdd, dxh.ravel(), dchi, dW.ravel()]), tau

    def run(self, duration_s: float, step_s: float = 0.5e-3, sample_s: float = 1e-3) -> dict[str, Arr]:
        """Rows at every ``sample_s``: t, e, tau, velocity-estimate error, ||W||."""
        x = self.start()
        rows: dict[str, list[Arr]] = {"t": [], "e": [], "tau": [], "v": [], "nn": []}
        per = round(sample_s / step_s)
        h = step_s
        for k in range(round(duration_s / sample_s)):
            t = k * sample_s
            tau, s = self.torque(t, x)
            rows["t"].append(np.array(t))
            rows["e"].append(s["e"])
            rows["tau"].append(tau)
            rows["v"].append(x[4:10].reshape(2, 3)[:, 1] - x[2:4])
            rows["nn"].append(np.array(np.linalg.norm(x[12:])))
            for j in range(per):
                tj = t + j * h
                a = self.rates(tj, x)[0]
                b = self.rates(tj + h / 2, x + h / 2 * a)[0]
                c = self.rates(tj + h / 2, x + h / 2 * b)[0]
                d = self.rates(tj + h, x + h * c)[0]
                x = x + h / 6 * (a + 2 * b + 2 * c + d)
        return {k: np.array(v) for k, v in rows.items()}
