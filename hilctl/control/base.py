"""The controller contract shared by the closed-loop harness and the deployment daemon.

One sample period, in this order::

    tau = ctrl.compute(t, q_measured)        # from the current states and this measurement
    tau_a = watchdogs / saturation (tau)     # what actually reaches the actuator
    ctrl.advance(tau_a, period_s)            # integrate internal states over the sample (ZOH)

``compute`` must not change the states (it may cache intermediates for ``advance``), so the host
can clamp tau before the observer learns which torque was applied. ``telemetry`` is fixed-size
numbers only, so every cycle record has the same layout whichever controller runs. The torque and
telemetry arrays may be buffers reused by the next ``compute`` (the compiled core's are): copy them
to keep them.

The daemon binds the controller to its record buffer once (``bind_record``) and then calls the
returned function in place of ``compute``: it also writes the cycle's telemetry (``RECORD_FIELDS``)
into the record, and may prove the cycle inside the watchdogs' quiet region. By default that is
``compute`` plus a copy of ``telemetry``; the compiled core does it inside its compute kernel.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]


@dataclass
class ControlTelemetry:
    """Per-cycle internals; zeros where a controller has no such quantity.

    ``xhat`` is (n, 3): observer position, velocity and scaled disturbance per joint
    (for PID: filtered position, filtered velocity, 0). ``qdot_est`` is the velocity estimate the
    host's velocity check judges: each controller says which of its signals that is.
    """

    q_d: Vec
    qdot_d: Vec
    e: Vec
    q_filt: Vec
    xhat: NDArray[np.float64]
    r: Vec
    chi: Vec
    nn_norm: float
    qdot_est: Vec

    @classmethod
    def zeros(cls, n: int) -> ControlTelemetry:
        z = np.zeros(n)
        return cls(z.copy(), z.copy(), z.copy(), z.copy(), np.zeros((n, 3)), z.copy(), z.copy(), 0.0, z.copy())


#: the cycle record's fields a bound controller writes (``RecordSlots.at`` holds their word offsets in
#: this order): the measured q, the telemetry, the commanded torque
RECORD_FIELDS = ("q", "q_filt", "xhat", "q_d", "qdot_d", "e", "r", "chi", "tau_cmd", "nn_norm")

Recorded = Callable[[float, Vec], tuple[Vec, bool]]
"""``(t, q) -> (tau, quiet)``: ``compute`` that also fills the bound record; ``quiet`` True only when
it proved the cycle inside the bound quiet region (False says nothing)."""


@dataclass(frozen=True)
class RecordSlots:
    """Where a bound controller writes each cycle, and the quiet region it may test.

    ``words``: the record's memory as float64 words; ``at``: the word offset of each of
    ``RECORD_FIELDS`` (``xhat`` joint-major, 3 per joint). ``quiet``: (2, m) lower and upper bounds
    over the watchdogs' inputs laid end to end (q, the telemetry's qdot_est and e, tau, and with
    m = 5n the slew tau - ``prev``); m = 0: no test. ``prev``: the torque the watchdogs let out
    last, kept current by them (``Watchdogs.quiet_region``).
    """

    words: NDArray[np.float64]
    at: NDArray[np.int64]
    quiet: NDArray[np.float64]
    prev: NDArray[np.float64]

    def view(self, field: str, n: int) -> NDArray[np.float64]:
        """The words of one of ``RECORD_FIELDS`` for n joints (xhat as (n, 3))."""
        at = int(self.at[RECORD_FIELDS.index(field)])
        if field == "nn_norm":
            return self.words[at : at + 1]
        if field == "xhat":
            return self.words[at : at + 3 * n].reshape(n, 3)
        return self.words[at : at + n]


class Controller(ABC):
    """A joint-torque controller with its own state, fed by measured positions only."""

    #: label shown in logs and summaries (e.g. "eso-rbf", "pid", "robust-adaptive (ref. 38 stand-in)")
    label: str = "controller"

    @property
    @abstractmethod
    def n(self) -> int: ...

    @abstractmethod
    def reset(self, t: float, q: Vec) -> None:
        """Initialise every state at the first measurement (time t, positions q)."""

    @abstractmethod
    def compute(self, t: float, q: Vec) -> Vec:
        """Commanded torque for this sample; does not advance the states."""

    @abstractmethod
    def advance(self, tau_applied: Vec, dt: float) -> None:
        """Integrate the states from t to t + dt with the applied torque held constant."""

    @abstractmethod
    def telemetry(self) -> ControlTelemetry:
        """Internals of the last ``compute``."""

    def bind_record(self, slots: RecordSlots) -> Recorded:
        """The per-cycle call that computes and writes the record's ``RECORD_FIELDS`` into ``slots``.

        This default copies ``telemetry`` after ``compute`` and proves nothing quiet.
        """
        n = self.n
        q_v, tau_v, nn_v = slots.view("q", n), slots.view("tau_cmd", n), slots.view("nn_norm", n)
        q_filt_v, xhat_v, q_d_v, qdot_d_v, e_v, r_v, chi_v = (
            slots.view(k, n) for k in ("q_filt", "xhat", "q_d", "qdot_d", "e", "r", "chi")
        )

        def recorded(t: float, q: Vec) -> tuple[Vec, bool]:
            tau = self.compute(t, q)
            tel = self.telemetry()
            q_v[...] = q
            q_filt_v[...] = tel.q_filt
            xhat_v[...] = tel.xhat
            q_d_v[...] = tel.q_d
            qdot_d_v[...] = tel.qdot_d
            e_v[...] = tel.e
            r_v[...] = tel.r
            chi_v[...] = tel.chi
            tau_v[...] = tau
            nn_v[0] = tel.nn_norm
            return tau, False

        return recorded
