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
    """Appends one ``ArmTruth`` per physics step into preallocated chunks (about 80 bytes a row
    for 2 joints, so an hour at 1 kHz stays under 300 MB); ``save()`` writes them as arrays."""

    CHUNK_ROWS = 10_000

    def __init__(self, n_joints: int) -> None:
        self._n = n_joints
        self._chunks: list[dict[str, NDArray[np.generic]]] = []
        self._rows = 0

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
        return chunk

    def append(self, truth: ArmTruth, mono_ns: int) -> None:
        """One row: ``truth`` taken when the monotonic clock read ``mono_ns``."""
        i = self._rows % self.CHUNK_ROWS
        chunk = self._new_chunk() if i == 0 else self._chunks[-1]
        chunk["t_s"][i] = truth.t_s
        chunk["q_rad"][i] = truth.q_rad
        chunk["qdot_rad_s"][i] = truth.qdot_rad_s
        chunk["tau_applied_nm"][i] = truth.tau_applied_nm
        chunk["tau_disturbance_nm"][i] = truth.tau_disturbance_nm
        chunk["states"][i] = truth.states
        chunk["mono_ns"][i] = mono_ns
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
