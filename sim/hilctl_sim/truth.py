"""Ground truth of a virtual arm run: what really happened, to compare a realtime run against.

One row per physics step; saved as an ``.npz`` (plain numpy arrays, no schema to drift). Each row
also carries the machine's monotonic clock (``mono_ns``): the host's cycle log is anchored to the
same clock, so ``hilctl.analysis.truth`` can pair a realtime run's cycles with the truth of its
own-process arm.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hilctl_drivers.base import DriveState

TRUTH_FIELDS = ("t_s", "q_rad", "qdot_rad_s", "tau_applied_nm", "tau_disturbance_nm", "states", "mono_ns")
#: the run's log mode (``hilctl.recorder.writer.LOG_FILE_MODE``): owner writes, group may analyse
TRUTH_FILE_MODE = 0o640
_PER_JOINT = ("q_rad", "qdot_rad_s", "tau_applied_nm", "tau_disturbance_nm")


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
    """Appends one row per physics step into preallocated chunks (about 80 bytes a row for 2
    joints, so an hour at 1 kHz stays under 300 MB); ``save()`` writes them as arrays.

    ``record`` takes the arm's own arrays (no ``ArmTruth`` built, no copies but the chunk's: a
    realtime arm records 1000 rows a second on the CPU it shares with the host's loop)."""

    CHUNK_ROWS = 10_000

    def __init__(self, n_joints: int) -> None:
        self._n = n_joints
        self._chunks: list[dict[str, NDArray[np.generic]]] = []
        self._rows = 0
        self._columns: tuple[NDArray[np.generic], ...] = ()  # the last chunk's, in ``TRUTH_FIELDS`` order

    def __len__(self) -> int:
        return self._rows

    def _new_chunk(self) -> dict[str, NDArray[np.generic]]:
        rows, n = self.CHUNK_ROWS, self._n
        chunk: dict[str, NDArray[np.generic]] = {
            "t_s": np.empty(rows),
            "states": np.empty((rows, n), dtype=np.int8),
            "mono_ns": np.empty(rows, dtype=np.int64),
        }
        for name in _PER_JOINT:
            chunk[name] = np.empty((rows, n))
        self._chunks.append(chunk)
        self._columns = tuple(chunk[k] for k in TRUTH_FIELDS)
        return chunk

    def append(self, truth: ArmTruth, mono_ns: int) -> None:
        """One row: ``truth`` taken when the monotonic clock read ``mono_ns``."""
        self.record(
            truth.t_s,
            truth.q_rad,
            truth.qdot_rad_s,
            truth.tau_applied_nm,
            truth.tau_disturbance_nm,
            truth.states,
            mono_ns,
        )

    def record(
        self,
        t_s: float,
        q_rad: NDArray[np.float64],
        qdot_rad_s: NDArray[np.float64],
        tau_applied_nm: NDArray[np.float64],
        tau_disturbance_nm: NDArray[np.float64],
        states: NDArray[np.int64] | tuple[DriveState, ...],
        mono_ns: int,
    ) -> None:
        """One row from the arm's arrays (copied into the chunk), taken when the monotonic clock read ``mono_ns``."""
        i = self._rows % self.CHUNK_ROWS
        if i == 0:
            self._new_chunk()
        t, q, qd, tau, dist, st, mono = self._columns
        t[i] = t_s
        q[i] = q_rad
        qd[i] = qdot_rad_s
        tau[i] = tau_applied_nm
        dist[i] = tau_disturbance_nm
        st[i] = states
        mono[i] = mono_ns
        self._rows += 1

    def arrays(self) -> dict[str, NDArray[np.generic]]:
        """Every row so far as ``{field: array}`` (the layout ``load_truth`` returns)."""
        if not self._chunks:
            return {k: np.empty((0, self._n) if k in _PER_JOINT or k == "states" else (0,)) for k in TRUTH_FIELDS}
        return {k: np.concatenate([c[k] for c in self._chunks])[: self._rows] for k in TRUTH_FIELDS}

    def save(self, path: str | Path) -> Path:
        """Write ``t_s``, ``q_rad``, ``qdot_rad_s``, ``tau_applied_nm``, ``tau_disturbance_nm``,
        ``states`` (int) and ``mono_ns`` to ``path`` (npz, the log's mode 0640); returns the path.

        Atomic: a fresh temporary file beside it, renamed into place once whole, so a full disk or
        a kill leaves the complete file or none (``OSError`` then, with nothing left behind)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            os.fchmod(fd, TRUTH_FILE_MODE)
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **self.arrays())  # type: ignore[arg-type]
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        return path


def load_truth(path: str | Path) -> dict[str, NDArray[np.generic]]:
    """Read a truth file back as ``{field: array}`` (files from before ``mono_ns`` lack it)."""
    with np.load(Path(path)) as z:
        return {k: z[k] for k in TRUTH_FIELDS if k in z.files}
