"""The compiled controllers: the ``Controller`` contract over preallocated arrays and numba kernels.

Each class takes the same arguments as its reference (``EsoRbfController``, ``RobustAdaptiveController``,
``PidController``), validates them with the same functions and derives its constants from the same
code (``FalEso``, ``rbf_matrix``, ``rk4_weights``, ``gain_schedule``, ...); only the per-cycle loop
moves into ``kernels``, which run the reference's own ``@jitable`` math. Per cycle: ``compute``
copies q into its buffer and makes one kernel call (Kalman filter included), ``advance`` one more
(every RK4 sub-step inside). Nothing is allocated per cycle: ``compute`` returns the same torque
buffer every time and ``telemetry`` views of the work rows, both valid until the next ``compute``
(the daemon and the harness copy them at once). Once bound to a record (``bind_record``), the same
compute kernel also writes the record's fields and tests the watchdogs' quiet region: the daemon's
cycle makes no telemetry call and no copy of its own.

The first instance of each class compiles its kernels (or loads them from numba's cache) by running
one cycle on itself, then forbids further compilation: a call with other argument types raises
instead of compiling inside the loop. ``warm_up`` does this up front and reports the time.
"""

from __future__ import annotations

import time
from abc import abstractmethod
from collections.abc import Iterable
from typing import Any, ClassVar

import numpy as np

from hilctl.control import registry
from hilctl.control.base import RECORD_FIELDS, Controller, ControlTelemetry, Recorded, RecordSlots, Vec
from hilctl.control.compiled import kernels as K
from hilctl.control.eso import FalEso
from hilctl.control.eso_rbf import check_dimensions, cycle_substeps, rbf_matrix, rk4_weights
from hilctl.control.kalman import gain_schedule
from hilctl.control.model import ArmModel, TwoLinkModel
from hilctl.control.params import (
    EsoRbfParams,
    KalmanParams,
    PidParams,
    RobustAdaptiveParams,
    _EsoFields,
)
from hilctl.control.robust_adaptive import (
    Y_BETA,
    Y_LEN,
    Y_TH,
    Y_X1,
    Y_X2,
    check_inputs,
    nominal_theta,
    robust_gains,
)
from hilctl.control.trajectory import Sinusoid
from hilctl.exceptions import ControllerStateError

#: kind -> seconds its kernels took to compile or load in this process (set once, by the first instance)
_READY: dict[str, float] = {}


def _two_link(model: ArmModel) -> TwoLinkModel:
    if not isinstance(model, TwoLinkModel):
        raise TypeError(
            "the compiled core implements the 2-link model (TwoLinkModel); use core='reference' for another ArmModel"
        )
    return model


class CompiledController(Controller):
    """State arrays, buffers, ordering and compile-once bookkeeping shared by the compiled kinds."""

    kind: ClassVar[str]
    #: the kernels this class calls (compilation is disabled on them once warmed)
    kernels: ClassVar[tuple[Any, ...]]

    def __init__(
        self,
        model: TwoLinkModel,
        trajectory: Sinusoid,
        period_s: float,
        kalman: KalmanParams,
        p_len: int,
        pj_rows: int,
        x_rows: int,
    ) -> None:
        n = model.n
        self._n, self.period_s = n, period_s
        self.p = np.zeros(p_len)
        self.p[K.P_KF_ON] = 1.0 if kalman.enabled else 0.0
        self.p[K.P_MODEL : K.P_MODEL + K.MODEL_LEN] = model.coefficients
        self.pj = np.zeros((pj_rows, n))
        self.pj[K.J_AMP : K.J_TRAJ] = [
            trajectory.amplitude_rad,
            trajectory.omega_rad_s,
            trajectory.phase_rad,
            trajectory.offset_rad,
        ]
        self.kg = np.array(
            gain_schedule(kalman, period_s) if kalman.enabled else np.zeros((0, 2)), dtype=np.float64
        ).reshape(-1, 2)
        self.x = np.zeros((x_rows, n))
        self.s = np.zeros(K.S_LEN)
        self.s[K.S_KDT] = period_s
        self.work = np.zeros((K.WORK_ROWS, n))
        self.tau = np.zeros(n)
        self._q = np.zeros(n)
        self._tau_a = np.zeros(n)
        w = self.work
        self._tel = ControlTelemetry(
            q_d=w[K.W_QD],
            qdot_d=w[K.W_VD],
            e=w[K.W_E],
            q_filt=w[K.W_QF],
            xhat=w[K.W_XH : K.W_XH + 3].T,
            r=w[K.W_R],
            chi=w[K.W_CHI],
            nn_norm=0.0,
            qdot_est=w[K.W_XH + 1],
        )
        # the bound record (``bind_record``); unbound: no field written, no quiet region
        self._slots = RecordSlots(np.zeros(0), np.full(len(RECORD_FIELDS), -1, np.int64), np.zeros((2, 0)), np.zeros(n))
        self._pending = False
        self._dt = -1.0

    def _ensure_compiled(self) -> None:
        """Compile (or load) the kernels with the real argument types by running one cycle."""
        kind = self.kind
        if kind in _READY:
            return
        t0 = time.perf_counter()
        q0 = np.zeros(self._n)
        self.reset(0.0, q0)
        self.advance(self.compute(0.0, q0), self.period_s)
        for kernel in self.kernels:
            kernel.disable_compile()
        _READY[kind] = time.perf_counter() - t0
        self.reset(0.0, q0)

    @property
    def n(self) -> int:
        return self._n

    def reset(self, t: float, q: Vec) -> None:
        self.x[:] = 0.0
        self.x[K.K_POS] = q
        self.x[K.K_PPOS] = q
        dt = self.s[K.S_KDT]  # the filter keeps the last sample length (a velocity needs one)
        self.s[:] = 0.0
        self.s[K.S_KDT] = dt
        self.work[:] = 0.0
        self._reset_states(self.x[K.K_POS].copy())
        self._pending = False

    def compute(self, t: float, q: Vec) -> Vec:
        return self._recorded(t, q)[0]

    def bind_record(self, slots: RecordSlots) -> Recorded:
        """From now on every compute writes ``slots``' fields in its kernel and tests their quiet region."""
        n = self._n
        arrays = (slots.words, slots.at, slots.quiet, slots.prev)
        kinds = (np.float64, np.int64, np.float64, np.float64)
        if any(a.dtype != k or not a.flags.c_contiguous or not a.flags.writeable for a, k in zip(arrays, kinds)):
            raise TypeError("RecordSlots: writable C-contiguous arrays, float64 words, quiet and prev, int64 at")
        if slots.words.ndim != 1 or slots.at.shape != (len(RECORD_FIELDS),) or slots.prev.shape != (n,):
            raise ValueError(f"RecordSlots: 1-D words, {len(RECORD_FIELDS)} offsets and {n} prev values expected")
        sizes = [3 * n if f == "xhat" else 1 if f == "nn_norm" else n for f in RECORD_FIELDS]
        if any(a < 0 or a + size > slots.words.size for a, size in zip(slots.at.tolist(), sizes)):
            raise ValueError("RecordSlots: a field's words lie outside the record")
        if slots.quiet.ndim != 2 or slots.quiet.shape[0] != 2:
            raise ValueError(f"RecordSlots: quiet must be (2, m), got {slots.quiet.shape}")
        self._slots = slots
        return self._recorded

    def _recorded(self, t: float, q: Vec) -> tuple[Vec, bool]:
        self._q[:] = q
        quiet = self._compute(float(t))
        self._pending = True
        return self.tau, quiet

    def advance(self, tau_applied: Vec, dt: float) -> None:
        if not self._pending:
            raise ControllerStateError("advance() needs a compute() of this sample first")
        self._tau_a[:] = tau_applied
        if dt != self._dt:
            self._set_dt(float(dt))
            self._dt = dt
        self._advance(float(dt))
        self._pending = False

    def telemetry(self) -> ControlTelemetry:
        self._tel.nn_norm = float(self.s[K.S_NN])
        return self._tel

    def _reset_states(self, q: Vec) -> None:
        """Controller states at the first measurement q (the arrays are zeroed already)."""

    def _set_dt(self, dt: float) -> None:
        """Sample-length dependent constants (sub-steps, weights)."""

    @abstractmethod
    def _compute(self, t: float) -> bool:
        """The compute kernel on this instance's arrays (q is in ``_q``) and the bound record."""

    @abstractmethod
    def _advance(self, dt: float) -> None:
        """The advance kernel on this instance's arrays (the torque is in ``_tau_a``)."""


def _fill_eso(p: np.ndarray, params: _EsoFields, n: int) -> None:
    """The fal-ESO block of p: the reference observer's own constants, and the rescale flag."""
    p[K.P_ESO : K.P_ESO + K.ESO_LEN] = FalEso(params, n).k
    p[K.P_RESCALE] = float(params.eso_rescale)


class CompiledEsoRbfController(CompiledController):
    """``EsoRbfController`` with its per-cycle math in ``kernels.eso_rbf_*``."""

    label = "eso-rbf"
    kind = "eso-rbf"
    kernels = (K.eso_rbf_compute, K.eso_rbf_advance)

    def __init__(
        self, params: EsoRbfParams, model: ArmModel, trajectory: Sinusoid, period_s: float, kalman: KalmanParams
    ) -> None:
        check_dimensions(params, model, trajectory)
        super().__init__(_two_link(model), trajectory, period_s, kalman, K.P_ESO_RBF, K.J_ESO_RBF, K.X_ESO_RBF)
        self.params = params
        p = self.p
        _fill_eso(p, params, self._n)
        p[K.P_A] = params.alpha / (1.0 + 2.0 * params.beta)
        p[K.P_ALPHA], p[K.P_RHO] = params.alpha, params.rho
        p[K.P_X1DOT] = 1.0 if params.velocity_error == "x1dot" else 0.0
        p[K.P_CLIP] = 1.0 if params.nn_clip else 0.0
        self.pj[K.J_K1], self.pj[K.J_K2] = params.K1, params.K2
        self.pj[K.J_NNB] = [i * params.tau_n_nm for i in params.iota]
        zmat = rbf_matrix(params, self._n)
        self.rbf = np.zeros((K.B_ROWS, zmat.shape[1]))
        self.rbf[K.B_ZSUM : K.B_SIG] = zmat
        self.W = np.zeros((zmat.shape[1], self._n))
        self._set_dt(period_s)
        self._dt = period_s
        self.reset(0.0, np.zeros(self._n))
        self._ensure_compiled()

    def nn_output(self) -> list[float]:
        """The NN term of the last ``compute`` (after the optional clip)."""
        return [float(v) for v in self.work[K.W_NN]]

    def _reset_states(self, q: Vec) -> None:
        if self.params.observer_init == "first-measurement":
            self.x[K.X_X1] = q
        self.W[:] = 0.0

    def _set_dt(self, dt: float) -> None:
        nsub, decay, bw = rk4_weights(self.params, dt)
        self.p[K.P_NSUB], self.p[K.P_DECAY] = nsub, decay
        self.p[K.P_BW : K.P_BW + 4] = bw

    def _compute(self, t: float) -> bool:
        b = self._slots
        return K.eso_rbf_compute(
            t, self._q, self.p, self.pj, self.kg, self.x, self.s, self.W, self.rbf, self.work, self.tau,
            b.words, b.at, b.quiet, b.prev,
        )  # fmt: skip

    def _advance(self, dt: float) -> None:
        K.eso_rbf_advance(self._tau_a, dt, self.p, self.pj, self.x, self.s, self.W, self.rbf, self.work)


class CompiledRobustAdaptiveController(CompiledController):
    """``RobustAdaptiveController`` with its per-cycle math in ``kernels.robust_*``."""

    label = "robust-adaptive (stand-in for ref. 38)"
    kind = "robust-adaptive"
    kernels = (K.robust_compute, K.robust_advance)

    def __init__(
        self, params: RobustAdaptiveParams, model: ArmModel, trajectory: Sinusoid, period_s: float, kalman: KalmanParams
    ) -> None:
        two = check_inputs(params, model, trajectory, kalman)
        super().__init__(two, trajectory, period_s, kalman, K.P_ROBUST, K.J_TRAJ, K.K_ROWS)
        self.params = params
        p = self.p
        _fill_eso(p, params, 2)
        p[K.P_GAINS : K.P_GAINS + K.GAINS_LEN] = robust_gains(params)
        p[K.P_VESO] = 1.0 if params.velocity_source == "eso" else 0.0
        self.theta0 = nominal_theta(two)
        self.y = np.zeros(Y_LEN)
        self.scratch = np.zeros((3, Y_LEN))
        self._set_dt(period_s)
        self._dt = period_s
        self.reset(0.0, np.zeros(2))
        self._ensure_compiled()

    def _reset_states(self, q: Vec) -> None:
        self.y[:] = 0.0
        if self.params.observer_init == "first-measurement":
            self.y[Y_X1:Y_X2] = q
        self.y[Y_TH:Y_BETA] = self.theta0

    def _set_dt(self, dt: float) -> None:
        self.p[K.P_NSUB] = cycle_substeps(self.params, dt)

    def _compute(self, t: float) -> bool:
        b = self._slots
        return K.robust_compute(
            t, self._q, self.p, self.pj, self.kg, self.x, self.s, self.y, self.work, self.tau,
            b.words, b.at, b.quiet, b.prev,
        )  # fmt: skip

    def _advance(self, dt: float) -> None:
        K.robust_advance(self._tau_a, dt, self.p, self.x, self.s, self.y, self.scratch, self.work)


class CompiledPidController(CompiledController):
    """``PidController`` with its per-cycle math in ``kernels.pid_*``."""

    kind = "pid"
    kernels = (K.pid_compute, K.pid_advance)

    def __init__(
        self, params: PidParams, model: ArmModel, trajectory: Sinusoid, period_s: float, kalman: KalmanParams
    ) -> None:
        if trajectory.n != model.n:
            raise ValueError(f"trajectory has {trajectory.n} joints, model has {model.n}")
        super().__init__(_two_link(model), trajectory, period_s, kalman, K.P_PID, K.J_TRAJ, K.X_PID)
        self.params = params
        self.label = "pid+gravity" if params.gravity_compensation else "pid"
        self.p[K.P_PKP : K.P_GRAV + 1] = [params.kp, params.ki, params.kd, float(params.gravity_compensation)]
        self.reset(0.0, np.zeros(self._n))
        self._ensure_compiled()

    def _compute(self, t: float) -> bool:
        b = self._slots
        return K.pid_compute(
            t, self._q, self.p, self.pj, self.kg, self.x, self.s, self.work, self.tau, b.words, b.at, b.quiet, b.prev
        )

    def _advance(self, dt: float) -> None:
        K.pid_advance(self._tau_a, dt, self.p, self.x, self.s, self.work)


def warm_up(kinds: Iterable[str] | None = None) -> float:
    """Compile or load from cache the kernels of ``kinds`` (default: every registered kind with a
    compiled core) before any cycle runs.

    Returns the seconds this process spent on them (the first time; later calls add nothing), so a
    daemon can report it at start-up. Building a compiled controller warms its own kind anyway.
    """
    table = registry.kinds()
    names = [k for k, entry in table.items() if entry.compiled] if kinds is None else list(kinds)
    for kind in names:
        entry = registry.get(kind)
        if kind not in _READY:
            entry.builder("compiled")(entry.params.model_validate({}), TwoLinkModel(), Sinusoid(), 1e-3, KalmanParams())
    return sum(_READY[k] for k in names)
