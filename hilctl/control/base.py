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
"""

from __future__ import annotations

from abc import ABC, abstractmethod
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
