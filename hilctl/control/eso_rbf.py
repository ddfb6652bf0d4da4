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
|z - c_j 1|^2 = |z|^2 - 2 c_j sum(z) + dim(z) c_j^2, so sigma costs O(N)).
"""

from __future__ import annotations

import math

import numpy as np

from hilctl.control.base import ControlTelemetry, Controller, Vec
from hilctl.control.eso import FalEso, fal, observer_input, substeps_for
from hilctl.control.kalman import KalmanFrontEnd
from hilctl.control.model import ArmModel
from hilctl.control.params import EsoRbfParams, KalmanParams
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError

_C = (0.0, 0.5, 0.5, 1.0)
_B = (1 / 6, 1 / 3, 1 / 3, 1 / 6)


def matvec(M: list[list[float]], v: list[float]) -> list[float]:
    return [sum(m * x for m, x in zip(row, v)) for row in M]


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
        for name in ("K1", "K2", "iota"):
            if len(getattr(params, name)) != n:
                raise ValueError(f"{name} needs {n} entries (one per joint), got {len(getattr(params, name))}")
        if trajectory.n != n:
            raise ValueError(f"trajectory has {trajectory.n} joints, model has {n}")
        self.params, self.model, self.trajectory, self.period_s = params, model, trajectory, period_s
        self._n = n
        self.kf = KalmanFrontEnd(n, period_s, kalman)
        self.eso = FalEso(params, n)
        self.a = params.alpha / (1.0 + 2.0 * params.beta)
        self.K1, self.K2 = list(params.K1), list(params.K2)
        self.nn_bound = [i * params.tau_n_nm for i in params.iota]
        chi_rate = max(k1 * params.alpha + k2 for k1, k2 in zip(self.K1, self.K2))
        self._dt_cached = -1.0
        self._nsub = 1
        self._setup_step(period_s, chi_rate)
        self._chi_rate = chi_rate
        # RBF constants: sigma_j = exp(A0_j + c_j * 2 sum(z)/den - |z|^2/den)
        N = params.n_neurons
        lo, hi = params.centre_range
        self.centres = np.linspace(lo, hi, N) if N > 1 else np.array([0.5 * (lo + hi)])
        self._den = 2 * params.p if params.rbf_width == "variance" else 2 * params.p**2
        self._dimz = 1 + 5 * n
        self._A0 = -self._dimz * self.centres**2 / self._den
        self._buf = np.empty(N)
        self._sig = np.empty((4, N))
        self._tmp = np.empty((N, n))
        self.W = np.zeros((N, n))
        self.reset(0.0, np.zeros(n))

    @property
    def n(self) -> int:
        return self._n

    def _setup_step(self, dt: float, chi_rate: float) -> None:
        """Sub-step count and RK4 weights for a sample of length dt (recomputed if dt changes)."""
        self._nsub = substeps_for(self.params, dt, chi_rate)
        h = dt / self._nsub
        lk = self.params.gamma * self.params.rho * h
        self._decay = math.exp(-lk)
        self._bw = [self.params.gamma * h * b * math.exp(-lk * (1 - c)) for b, c in zip(_B, _C)]
        self._dt_cached = dt

    def reset(self, t: float, q: Vec) -> None:
        qf = [float(x) for x in q]
        self.kf.reset(qf)
        n = self._n
        self.x1 = list(qf) if self.params.observer_init == "first-measurement" else [0.0] * n
        self.x2, self.x3, self.chi = [0.0] * n, [0.0] * n, [0.0] * n
        self.W[:] = 0.0
        self._t = t
        self._last: dict[str, list[float]] = {}
        self._pending = False

    def _sigma(self, x1: list[float], x2: list[float], out: np.ndarray) -> None:
        """RBF activations of z = [1, x1, x2, q_d, qdot_d, qddot_d] into ``out``."""
        ref = self._ref_sum
        s1 = ref[0] + sum(x1) + sum(x2)
        z2 = ref[1] + sum(v * v for v in x1) + sum(v * v for v in x2)
        buf = self._buf
        np.multiply(self.centres, 2.0 * s1 / self._den, out=buf)
        buf += self._A0
        buf -= z2 / self._den
        np.exp(buf, out=out)

    def compute(self, t: float, q: Vec) -> Vec:
        qf, _ = self.kf.filter(q)
        qd_a, vd_a, ad_a = self.trajectory(t)
        qd, vd, ad = qd_a.tolist(), vd_a.tolist(), ad_a.tolist()
        p, n, a, alpha = self.params, self._n, self.a, self.params.alpha
        x1, x2, chi = self.x1, self.x2, self.chi
        e = [qf[i] - qd[i] for i in range(n)]
        th = [math.tanh(v) for v in e]
        if p.velocity_error == "x2":
            ed = [x2[i] - vd[i] for i in range(n)]
        else:
            l2, c1, th1 = self.eso.l2, self.eso.c1, self.eso.th[0]
            ed = [x2[i] + c1 * fal(l2 * (qf[i] - x1[i]), th1) - vd[i] for i in range(n)]
        r = [ed[i] + a * th[i] + alpha * chi[i] for i in range(n)]
        vm = [
            a * (1.0 - th[i] * th[i]) * ed[i] - alpha * self.K2[i] * chi[i] + alpha * alpha * th[i] - ad[i]
            for i in range(n)
        ]
        vc = [-vd[i] + a * th[i] + alpha * chi[i] for i in range(n)]
        Mo = self.model.M(qd_a).tolist()
        Co = self.model.C(qd_a, vd_a).tolist()
        FG = (self.model.F(vd_a) + self.model.G(qd_a)).tolist()
        hm, hc = matvec(Mo, vm), matvec(Co, vc)
        h = [hm[i] + hc[i] - FG[i] for i in range(n)]
        self._ref_sum = (
            1.0 + sum(qd) + sum(vd) + sum(ad),
            1.0 + sum(v * v for v in qd) + sum(v * v for v in vd) + sum(v * v for v in ad),
        )
        self._sigma(x1, x2, self._sig[0])
        nn = (self._sig[0] @ self.W).tolist()
        if p.nn_clip:
            nn = [max(-b, min(b, v)) for v, b in zip(nn, self.nn_bound)]
        tau = [self.K1[i] * chi[i] - h[i] - nn[i] for i in range(n)]
        self._t = t
        self._last = {"qf": qf, "qd": qd, "vd": vd, "e": e, "th": th, "r": r, "nn": nn,
                      "x1": list(x1), "x2": list(x2), "x3": list(self.x3), "chi": list(chi)}
        self._pending = True
        return np.array(tau)

    def _stage(
        self, x1: list[float], x2: list[float], x3: list[float], chi: list[float], u: list[float]
    ) -> tuple[list[float], list[float], list[float], list[float], list[float]]:
        """Derivatives of (x1, x2, x3, chi) and the stage's r, inputs held."""
        last, n, a, alpha = self._last, self._n, self.a, self.params.alpha
        qf, vd, th = last["qf"], last["vd"], last["th"]
        d1, d2, d3 = self.eso.deriv(x1, x2, x3, qf, u)
        if self.params.velocity_error == "x2":
            ed = [x2[i] - vd[i] for i in range(n)]
        else:
            l2, c1, th1 = self.eso.l2, self.eso.c1, self.eso.th[0]
            ed = [x2[i] + c1 * fal(l2 * (qf[i] - x1[i]), th1) - vd[i] for i in range(n)]
        r = [ed[i] + a * th[i] + alpha * chi[i] for i in range(n)]
        dchi = [-self.K1[i] * r[i] - self.K2[i] * chi[i] + alpha * th[i] for i in range(n)]
        return d1, d2, d3, dchi, r

    def advance(self, tau_applied: Vec, dt: float) -> None:
        if not self._pending:
            raise ControllerStateError("advance() needs a compute() of this sample first")
        if dt != self._dt_cached:
            self._setup_step(dt, self._chi_rate)
        n, last = self._n, self._last
        u = observer_input(self.model, last["qf"], tau_applied)
        h = dt / self._nsub
        sig = self._sig
        for sub in range(self._nsub):
            y0 = (self.x1, self.x2, self.x3, self.chi)
            acc = [list(v) for v in y0]
            R: list[list[float]] = []
            k = None
            for s in range(4):
                if s == 0:
                    ys = y0
                else:
                    hc = h * _C[s]
                    ys = tuple([y0[j][i] + hc * k[j][i] for i in range(n)] for j in range(4))
                if s > 0 or sub > 0:
                    self._sigma(ys[0], ys[1], sig[s])
                *k, r = self._stage(*ys, u)
                R.append(r)
                hb = h * _B[s]
                for j in range(4):
                    aj, kj = acc[j], k[j]
                    for i in range(n):
                        aj[i] += hb * kj[i]
            self._update_weights(R)
            self.x1, self.x2, self.x3, self.chi = acc
        if self.params.eso_rescale:
            self.eso.rescale(self.x1, self.x2, self.x3)
        self.kf.advance(dt)
        self._pending = False

    def _update_weights(self, R: list[list[float]]) -> None:
        """W <- e^{-gamma rho h} W + sum_s b_s gamma h sigma_s r_s^T, projected per stage and column."""
        sig, W, rho, bnd = self._sig, self.W, self.params.rho, self.nn_bound
        Y = (sig @ W).tolist()
        Rw = []
        for s in range(4):
            row = R[s]
            ys = Y[s]
            bw = self._bw[s]
            out = [0.0] * self._n
            ss = -1.0
            for i in range(self._n):
                ri, yi = row[i], ys[i]
                if abs(yi) >= bnd[i]:
                    if ss < 0.0:
                        ss = float(sig[s] @ sig[s])
                    if math.copysign(1.0, yi) * (ss * ri - rho * yi) > 0.0:
                        ri = rho * yi / ss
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
        xhat = np.column_stack([last["x1"], last["x2"], [self.eso.b_f * v for v in last["x3"]]])
        return ControlTelemetry(
            q_d=np.array(last["qd"]), qdot_d=np.array(last["vd"]), e=np.array(last["e"]),
            q_filt=np.array(last["qf"]), xhat=xhat, r=np.array(last["r"]), chi=np.array(last["chi"]),
            nn_norm=float(np.linalg.norm(self.W)),
        )
