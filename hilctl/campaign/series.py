"""One run's time series in a reading-independent form: what figures and windowed metrics read.

Both readings produce it: the sampled CAN path (a lock-step deployment's MCAP log) and the
continuous reading (``hilctl_sim.closed_loop``: measurement and torque at the same instant).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hilctl.recorder.reader import RunLog
from hilctl_sim.closed_loop import ClosedLoopResult

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class Series:
    """Rows = samples, columns = joints; torques in Nm, the torque limit each joint's actuator saturates at."""

    t_s: Arr
    e_rad: Arr
    tau_cmd_nm: Arr
    tau_applied_nm: Arr
    velocity_error_rad_s: Arr  # observer's velocity estimate minus the true velocity (NaN: unknown)
    nn_norm: Arr
    torque_limit_nm: tuple[float, ...]  # per joint

    @property
    def n_joints(self) -> int:
        return int(self.e_rad.shape[1])


def from_log(log: RunLog, torque_limit_nm: tuple[float, ...]) -> Series:
    """The series of a deployment's log (``with_truth`` applied, so the velocity error is known)."""
    c = log.cycles
    n = log.n_joints
    x2 = c["xhat"].reshape(len(c), n, 3)[:, :, 1]
    return Series(
        t_s=np.asarray(c["t_s"], dtype=float),
        e_rad=np.asarray(c["e"], dtype=float),
        tau_cmd_nm=np.asarray(c["tau_cmd"], dtype=float),
        tau_applied_nm=np.asarray(c["tau_applied"], dtype=float),
        velocity_error_rad_s=np.asarray(x2 - c["qdot_true"], dtype=float),
        nn_norm=np.asarray(c["nn_norm"], dtype=float),
        torque_limit_nm=torque_limit_nm,
    )


def from_closed_loop(result: ClosedLoopResult) -> Series:
    """The series of a closed-loop harness run."""
    limit = result.scenario.saturation_nm
    return Series(
        t_s=result.t,
        e_rad=result.e,
        tau_cmd_nm=result.tau_cmd,
        tau_applied_nm=result.tau_applied,
        velocity_error_rad_s=result.vel_est_error,
        nn_norm=result.nn_norm,
        torque_limit_nm=tuple(
            float(v) for v in np.broadcast_to(np.inf if limit is None else np.asarray(limit, float), result.e.shape[1])
        ),
    )
