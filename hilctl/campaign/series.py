"""One run's time series in a reading-independent form: what figures and windowed metrics read.

Every reading produces it: the sampled CAN path (a lock-step deployment's MCAP log; its error is the
true one, q_true - q_d, where the truth is known), the zero-order-hold harness
(``hilctl_sim.closed_loop``) and the continuous reading (``hilctl_sim.continuous``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
    chi: Arr  # the auxiliary signal of eq. (21) (zeros for a controller without it)

    @property
    def n_joints(self) -> int:
        return int(self.e_rad.shape[1])


def from_log(log: RunLog, torque_limit_nm: tuple[float, ...]) -> Series:
    """The series of a deployment's log (``with_truth`` applied, so the velocity error is known)."""
    c = log.cycles
    n = log.n_joints
    x2 = c["xhat"].reshape(len(c), n, 3)[:, :, 1]
    # the true tracking error where the truth is known: a stuck or clipped sensor does not hide it
    e = np.where(np.isfinite(c["q_true"]), c["q_true"] - c["q_d"], c["e"])
    return Series(
        t_s=np.asarray(c["t_s"], dtype=float),
        e_rad=np.asarray(e, dtype=float),
        tau_cmd_nm=np.asarray(c["tau_cmd"], dtype=float),
        tau_applied_nm=np.asarray(c["tau_applied"], dtype=float),
        velocity_error_rad_s=np.asarray(x2 - c["qdot_true"], dtype=float),
        nn_norm=np.asarray(c["nn_norm"], dtype=float),
        torque_limit_nm=torque_limit_nm,
        chi=np.asarray(c["chi"], dtype=float),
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
        chi=result.chi if result.chi.size else np.zeros_like(result.e),
    )


def save_series(s: Series, path: Path) -> None:
    """The series as an ``.npz`` (what a resumed reproduction reads back instead of rerunning)."""
    with path.open("wb") as f:
        np.savez(f, torque_limit_nm=np.array(s.torque_limit_nm), **{k: getattr(s, k) for k in _ARRAYS})


def load_series(path: Path) -> Series:
    with np.load(path) as z:
        limits = tuple(float(v) for v in np.atleast_1d(z["torque_limit_nm"]))
        return Series(torque_limit_nm=limits, **{k: np.asarray(z[k]) for k in _ARRAYS})


_ARRAYS = ("t_s", "e_rad", "tau_cmd_nm", "tau_applied_nm", "velocity_error_rad_s", "nn_norm", "chi")
