"""The paper's controller: fal-ESO + tanh auxiliary signals + projected RBF-NN (SPEC section 2).

Per sample (inputs held over the sample, as a sampled implementation sees them):

* ``compute``: e = q - q_d (eq. 20's Tanh argument, SPEC 3 item 8), r (eq. 20), h-hat (eq. 26) from the
  nominal model at the desired trajectory, NN output W^T sigma(z) (eqs. 29-30), tau = K1 chi - h - NN
  (eq. 32).
* ``advance``: RK4 (``substeps`` per sample) of the ESO (eq. 13 with projection 16), chi (eq. 21) and
  W (eq. 31 with the two-sided projection of SPEC 3 item 10). W does not feed back into the other
  states within a sample (tau is held), so its RK4 reduces to a quadrature of the stage values
  sigma_s r_s^T, with the leakage -gamma rho W integrated exactly; the projection is decided per
  stage and column from the weights at the sub-step start.

Scalars in Python floats; numpy only for the N-neuron vectors (with centres c_j 1 on the diagonal,
|z - c_j 1|^2 = |z|^2 - 2 c_j sum(z) + dim(z) c_j^2, so sigma costs O(N)). The per-joint math
(``filtered_error``, ``h_hat``, ``rk4_joint``, ``projected_forcing``) is ``@jitable``: the compiled
core (``compiled/kernels.py``) runs these same functions on its arrays.
"""

from __future__ import annotations

import math

import numpy as np

from hilctl.control.base import Controller, ControlTelemetry, Vec
from hilctl.control.eso import FalEso, eso_injection1, eso_rates, observer_input, substeps_for
from hilctl.control.jitable import Floats, MutFloats, jitable
from hilctl.control.kalman import KalmanFrontEnd
from hilctl.control.model import ArmModel, model_terms
from hilctl.control.params import EsoRbfParams, KalmanParams, RobustAdaptiveParams
from hilctl.control.registry import ControllerKind, register
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError

#: the classic RK4 tableau: each stage's node c_s (its state at t + c_s h) and weight b_s
RK4_C = (0.0, 0.5, 0.5, 1.0)
RK4_B = (1 / 6, 1 / 3, 1 / 3, 1 / 6)


@jitable
def filtered_error(
    k: Floats,
    x1dot: float,
    a: float,
    alpha: float,
    k2: float,
    qf: float,
    qd: float,
    vd: float,
    ad: float,
    x1: float,
    x2: float,
    chi: float,
) -> tuple[float, float, float, float, float]:
    """One joint's (e, Tanh e, r, vm, vc) of SPEC 2 steps 1-3.

    e = q - q_d (SPEC 3 item 8), edot-hat = X2 - qdot_d (or X1-hat' - qdot_d with ``x1dot``, item 7),
    r of eq. (20), and eq. (26)'s factors of Mo (vm) and Co (vc); ``k`` the observer's constants.
    """
    e = qf - qd
    th = math.tanh(e)
    ed = (x2 + eso_injection1(k, qf, x1) if x1dot else x2) - vd
    r = ed + a * th + alpha * chi
    vm = a * (1.0 - th * th) * ed - alpha * k2 * chi + alpha * alpha * th - ad
    vc = -vd + a * th + alpha * chi
    return e, th, r, vm, vc


@jitable
def h_hat(Mi: Floats, Ci: Floats, vm: Floats, vc: Floats, f: float, g: float) -> float:
    """Row i of eq. (26): (Mo vm + Co vc)_i - Fo_i - Go_i, the model terms at the desired trajectory."""
    acc = 0.0
    for j in range(len(vm)):
        acc += Mi[j] * vm[j] + Ci[j] * vc[j]
    return acc - f - g


@jitable
def rk4_joint(
    k: Floats,
    x1dot: float,
    h: float,
    a: float,
    alpha: float,
    k1: float,
    k2: float,
    th: float,
    vd: float,
    meas: float,
    u: float,
    state: tuple[float, float, float, float],
    R: MutFloats,
    i: int,
    n: int,
    zsum: MutFloats,
    zsq: MutFloats,
) -> tuple[float, float, float, float]:
    """One RK4 step h of joint i's (x1, x2, x3, chi): eq. (13) with (16), and eq. (21).

    With tau, q and the reference held, the joints' observers and chi are decoupled. Each stage's r
    goes to ``R[stage * n + i]`` (n joints, stage-major) and its z = [x1, x2] part to ``zsum`` and
    ``zsq`` (sum z, |z|^2 over joints).
    """
    x0, y0, z0, c0 = state
    off, cti = a * th - vd, alpha * th
    kx = ky = kz = kc = 0.0
    ax = ay = az = ac = 0.0
    for st in range(4):
        hc, w = RK4_C[st] * h, RK4_B[st]
        x, y, z, c = x0 + hc * kx, y0 + hc * ky, z0 + hc * kz, c0 + hc * kc
        zsum[st] += x + y
        zsq[st] += x * x + y * y
        kx, ky, kz = eso_rates(k, x, y, z, meas, u)
        r = (y + eso_injection1(k, meas, x) if x1dot else y) + off + alpha * c
        kc = cti - k1 * r - k2 * c
        R[st * n + i] = r
        ax += w * kx
        ay += w * ky
        az += w * kz
        ac += w * kc
    return x0 + h * ax, y0 + h * ay, z0 + h * az, c0 + h * ac


@jitable
def projected_forcing(r: float, y: float, ss: float, rho: float) -> float:
    """A stage's forcing of column i of eq. (31) once |y_i| = |sigma^T W_i| reaches its bound.

    With Gamma = gamma I and grad g_i = sign(y_i) sigma, the projection (SPEC 3 item 10) is active
    when it pushes outward, and then replaces r_i by rho y_i / |sigma|^2 (ss) while the leakage stays.
    """
    if math.copysign(1.0, y) * (ss * r - rho * y) > 0.0:
        return rho * y / ss
    return r


def check_dimensions(params: EsoRbfParams, model: ArmModel, trajectory: Sinusoid) -> None:
    """One gain per joint and a reference with the model's joints, else ValueError."""
    n = model.n
    for name in ("K1", "K2", "iota"):
        if len(getattr(params, name)) != n:
            got = len(getattr(params, name))
            raise ValueError(f"{name} needs {n} entries (one per joint), got {got}")
    if trajectory.n != n:
        raise ValueError(f"trajectory has {trajectory.n} joints, model has {n}")


def chi_rate(params: EsoRbfParams) -> float:
    """chi's fastest linear rate K1 alpha + K2, which the sub-step count must also resolve."""
    return max(k1 * params.alpha + k2 for k1, k2 in zip(params.K1, params.K2))


def cycle_substeps(params: EsoRbfParams | RobustAdaptiveParams, dt: float) -> int:
    """RK4 sub-steps one sample of ``params``' controller takes: the one rule for the runtime and ``validate``."""
    return substeps_for(params, dt, chi_rate(params) if isinstance(params, EsoRbfParams) else 0.0)


def rk4_weights(params: EsoRbfParams, dt: float) -> tuple[int, float, list[float]]:
    """(sub-steps, leakage decay e^{-gamma rho h}, stage weights gamma h b_s e^{-gamma rho h (1 - c_s)})."""
    nsub = cycle_substeps(params, dt)
    h = dt / nsub
    lk = params.gamma * params.rho * h
    return nsub, math.exp(-lk), [params.gamma * h * b * math.exp(-lk * (1 - c)) for b, c in zip(RK4_B, RK4_C)]


def rbf_matrix(params: EsoRbfParams, n: int) -> np.ndarray:
    """(3, N) zmat with sigma_j = exp([sum z, |z|^2, 1] @ zmat[:, j]) (|z - c_j 1|^2 expanded)."""
    N = params.n_neurons
    lo, hi = params.centre_range
    centres = np.linspace(lo, hi, N) if N > 1 else np.array([0.5 * (lo + hi)])
    den = 2 * params.p if params.rbf_width == "variance" else 2 * params.p**2
    dimz = 1 + 5 * n
    return np.vstack([2.0 * centres / den, np.full(N, -1.0 / den), -dimz * centres**2 / den])


class EsoRbfController(Controller):
    """tau = K1 chi - h-hat - W^T sigma(z), with the fal-ESO estimating velocity and disturbance."""

    label = "eso-rbf"

    def __init__(
        self,
        params: EsoRbfParams,
        model: ArmModel,
        trajectory: Sinusoid,
        period_s: float,
        kalman: KalmanParams,
    ) -> None:
        n = model.n
        check_dimensions(params, model, trajectory)
        self.params, self.model, self.trajectory, self.period_s = params, model, trajectory, period_s
        self._n = n
        self.kf = KalmanFrontEnd(n, period_s, kalman)
        self.eso = FalEso(params, n)
        self.a = params.alpha / (1.0 + 2.0 * params.beta)
        self.K1, self.K2 = list(params.K1), list(params.K2)
        self.nn_bound = [i * params.tau_n_nm for i in params.iota]
        self._dt_cached = -1.0
        self._setup_step(period_s)
        N = params.n_neurons
        self._zmat = rbf_matrix(params, n)
        self._buf = np.empty((4, N))
        self._sig = np.empty((4, N))
        self._tmp = np.empty((N, n))
        self.W = np.zeros((N, n))
        self.reset(0.0, np.zeros(n))

    @property
    def n(self) -> int:
        return self._n

    def _setup_step(self, dt: float) -> None:
        """Sub-step count and RK4 weights for a sample of length dt (recomputed if dt changes)."""
        self._nsub, self._decay, self._bw = rk4_weights(self.params, dt)
        self._dt_cached = dt

    def reset(self, t: float, q: Vec) -> None:
        qf = [float(x) for x in q]
        self.kf.reset(qf)
        n = self._n
        self.x1 = list(qf) if self.params.observer_init == "first-measurement" else [0.0] * n
        self.x2, self.x3, self.chi = [0.0] * n, [0.0] * n, [0.0] * n
        self.W[:] = 0.0
        self._last: dict[str, list[float]] = {}
        self._pending = False

    def _sigma_rows(self, rows: list[list[float]], out: np.ndarray) -> None:
        """RBF activations for rows [sum z, |z|^2, 1] of z = [1, x1, x2, q_d, qdot_d, qddot_d]."""
        buf = self._buf[: len(rows)]
        np.matmul(np.array(rows), self._zmat, out=buf)
        np.exp(buf, out=out)

    def compute(self, t: float, q: Vec) -> Vec:
        qf, _ = self.kf.filter(q)
        qd, vd, ad = self.trajectory.sample(t)
        p, n, a, alpha = self.params, self._n, self.a, self.params.alpha
        x1, x2, chi, K2 = self.x1, self.x2, self.chi, self.K2
        x1dot = p.velocity_error == "x1dot"
        e, th, r, vm, vc = ([0.0] * n for _ in range(5))
        for i in range(n):
            e[i], th[i], r[i], vm[i], vc[i] = filtered_error(
                self.eso.k, x1dot, a, alpha, K2[i], qf[i], qd[i], vd[i], ad[i], x1[i], x2[i], chi[i]
            )
        Mo, Co, Fo, Go = model_terms(self.model, qd, vd)
        # z = [1, x1, x2, q_d, qdot_d, qddot_d]: the reference part of sum(z) and |z|^2 is held
        ref_sq = sum(v * v for v in qd) + sum(v * v for v in vd) + sum(v * v for v in ad)
        ref = self._ref_sum = (1.0 + sum(qd) + sum(vd) + sum(ad), 1.0 + ref_sq)
        x_sq = sum(v * v for v in x1) + sum(v * v for v in x2)
        sig0 = self._sig[:1]
        self._sigma_rows([[ref[0] + sum(x1) + sum(x2), ref[1] + x_sq, 1.0]], sig0)
        nn = (sig0[0] @ self.W).tolist()
        if p.nn_clip:
            nn = [max(-b, min(b, v)) for v, b in zip(nn, self.nn_bound)]
        # eq. (32)
        tau = [self.K1[i] * chi[i] - h_hat(Mo[i], Co[i], vm, vc, Fo[i], Go[i]) - nn[i] for i in range(n)]
        self._last = {
            "qf": qf,
            "qd": qd,
            "vd": vd,
            "e": e,
            "th": th,
            "r": r,
            "nn": nn,
            "x1": list(x1),
            "x2": list(x2),
            "x3": list(self.x3),
            "chi": list(chi),
        }
        self._pending = True
        return np.array(tau)

    def advance(self, tau_applied: Vec, dt: float) -> None:
        if not self._pending:
            raise ControllerStateError("advance() needs a compute() of this sample first")
        if dt != self._dt_cached:
            self._setup_step(dt)
        last = self._last
        u = observer_input(self.model, last["qf"], tau_applied)
        h = dt / self._nsub
        for _ in range(self._nsub):
            R, rows = self._rk4_observer(h, u, last["qf"], last["vd"], last["th"])
            self._sigma_rows(rows, self._sig)
            self._update_weights(R)
        if self.params.eso_rescale:
            self.eso.rescale(self.x1, self.x2, self.x3)
        self.kf.advance(dt)
        self._pending = False

    def _rk4_observer(
        self, h: float, u: list[float], qf: list[float], vd: list[float], th: list[float]
    ) -> tuple[list[list[float]], list[list[float]]]:
        """One RK4 step of (x-hat, chi) in place (``rk4_joint`` per joint); returns each stage's r
        (stage, joint) and its sigma rows."""
        n, a, alpha = self._n, self.a, self.params.alpha
        x1dot = self.params.velocity_error == "x1dot"
        x1, x2, x3, chi = self.x1, self.x2, self.x3, self.chi
        ref_s, ref_z = self._ref_sum
        S1, Z2 = [ref_s] * 4, [ref_z] * 4
        R = [0.0] * (4 * n)
        for i in range(n):
            x1[i], x2[i], x3[i], chi[i] = rk4_joint(
                self.eso.k, x1dot, h, a, alpha, self.K1[i], self.K2[i], th[i], vd[i], qf[i], u[i],
                (x1[i], x2[i], x3[i], chi[i]), R, i, n, S1, Z2,
            )  # fmt: skip
        return [R[s * n : (s + 1) * n] for s in range(4)], [[S1[s], Z2[s], 1.0] for s in range(4)]

    def _update_weights(self, R: list[list[float]]) -> None:
        """W <- e^{-gamma rho h} W + sum_s b_s gamma h sigma_s r_s^T, projected per stage and column."""
        sig, W, rho, bnd = self._sig, self.W, self.params.rho, self.nn_bound
        Y = (sig @ W).tolist()
        Rw = []
        for s in range(4):
            row, ys, bw = R[s], Y[s], self._bw[s]
            out = [0.0] * self._n
            ss = -1.0
            for i in range(self._n):
                ri, yi = row[i], ys[i]
                if abs(yi) >= bnd[i]:
                    if ss < 0.0:
                        ss = float(sig[s] @ sig[s])
                    ri = projected_forcing(ri, yi, ss, rho)
                out[i] = bw * ri
            Rw.append(out)
        np.matmul(sig.T, np.array(Rw), out=self._tmp)
        if self._decay != 1.0:
            W *= self._decay
        W += self._tmp

    def nn_output(self) -> list[float]:
        """The NN term of the last ``compute`` (after the optional clip)."""
        return list(self._last.get("nn", [0.0] * self._n))

    def telemetry(self) -> ControlTelemetry:
        last = self._last
        if not last:
            return ControlTelemetry.zeros(self._n)
        n, b_f = self._n, self.eso.k.b_f
        # one array for every field (views into it): the daemon calls this every cycle
        flat = np.array(
            last["qd"]
            + last["vd"]
            + last["e"]
            + last["qf"]
            + last["r"]
            + last["chi"]
            + last["x1"]
            + last["x2"]
            + [b_f * v for v in last["x3"]]
        )
        xhat = flat[6 * n :].reshape(3, n).T
        return ControlTelemetry(
            q_d=flat[0:n],
            qdot_d=flat[n : 2 * n],
            e=flat[2 * n : 3 * n],
            q_filt=flat[3 * n : 4 * n],
            xhat=xhat,
            r=flat[4 * n : 5 * n],
            chi=flat[5 * n : 6 * n],
            nn_norm=math.sqrt(float(np.einsum("ij,ij->", self.W, self.W))),
            qdot_est=xhat[:, 1],
        )


register(
    ControllerKind(
        params=EsoRbfParams,
        reference=EsoRbfController,
        compiled="hilctl.control.compiled.controllers:CompiledEsoRbfController",
        per_joint=frozenset({"K1", "K2", "iota"}),
    )
)
