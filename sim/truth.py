"""Ground truth of a virtual arm run: what really happened, to compare a realtime run against.

One row per physics step; saved as an ``.npz`` (plain numpy arrays, no schema to drift).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hilctl.drivers.base import DriveState

TRUTH_FIELDS = ("t_s", "q_rad", "qdot_rad_s", "tau_applied_nm", "tau_disturbance_nm", "states")


@dataclass(frozen=True)
class ArmTruth:
    """The arm's true state now. ``tau_applied_nm`` is the drives' output (after their limit);
    the plant gets ``tau_applied_nm + tau_disturbance_nm``."""

    t_s: float
    q_rad: NDArray[np.float64]
    qdot_rad_s: NDArray[np.float64]
    tau_applied_nm: NDArray[np.float64]
    tau_disturbance_nm: NDArray[np.float64]
    states: tuple[DriveState, ...]


class TruthRecorder:
    """Appends one ``ArmTruth`` per physics step; ``save()`` writes them as arrays."""

    def __init__(self) -> None:
        self._rows: list[ArmTruth] = []

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, truth: ArmTruth) -> None:
        self._rows.append(truth)

    def save(self, path: str | Path) -> Path:
        """Write ``t_s``, ``q_rad``, ``qdot_rad_s``, ``tau_applied_nm``, ``tau_disturbance_nm``,
        ``states`` (int) to ``path`` (npz); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        rows = self._rows
        with path.open("wb") as f:
            np.savez(
                f,
                t_s=np.array([r.t_s for r in rows]),
                q_rad=np.array([r.q_rad for r in rows]).reshape(len(rows), -1),
                qdot_rad_s=np.array([r.qdot_rad_s for r in rows]).reshape(len(rows), -1),
                tau_applied_nm=np.array([r.tau_applied_nm for r in rows]).reshape(len(rows), -1),
                tau_disturbance_nm=np.array([r.tau_disturbance_nm for r in rows]).reshape(len(rows), -1),
                states=np.array([[int(s) for s in r.states] for r in rows], dtype=np.int8).reshape(len(rows), -1),
            )
        return path


def load_truth(path: str | Path) -> dict[str, NDArray[np.generic]]:
    """Read a truth file back as ``{field: array}``."""
    with np.load(Path(path)) as z:
        return {k: z[k] for k in TRUTH_FIELDS}
