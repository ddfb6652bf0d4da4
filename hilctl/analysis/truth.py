"""Pair a realtime run's cycles with the ground truth its own-process virtual arm saved beside the log.

In lock-step the truth is in every cycle record already. A virtual arm in its own process saves
``<deployment id>.truth.npz`` instead, each physics step stamped with the machine's monotonic
clock; the log's clock is anchored to the same clock (``clock_anchor_*`` metadata), so each cycle
takes the last truth row before its sample (the record's log time is its SYNC). That is
within about a millisecond of the sample: good for the velocity-estimate error (the paper's
trajectory changes velocity by under 1e-3 rad/s in that time), not meant for position errors.
"""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path

import numpy as np

from hilctl.recorder.reader import RunLog
from hilctl_sim.truth import load_truth

#: a cycle further than this from the truth row before it gets none (the arm was not running)
MAX_GAP_NS = 2_000_000


def truth_file(log: RunLog) -> Path | None:
    """The truth file an own-process virtual arm saved for this run, if there is one."""
    dep_id = log.metadata.get("hilctl", {}).get("deployment_id")
    if not dep_id:
        return None
    path = log.path.parent / f"{dep_id}.truth.npz"
    return path if path.is_file() else None


def with_truth(log: RunLog) -> RunLog:
    """``log`` with ``q_true`` / ``qdot_true`` filled from its truth file where the records lack them."""
    c = log.cycles
    meta = log.metadata.get("hilctl", {})
    path = truth_file(log)
    if (
        len(c) == 0
        or np.isfinite(c["qdot_true"]).any()
        or path is None
        or "clock_anchor_monotonic_ns" not in meta
        or "clock_anchor_epoch_ns" not in meta
    ):
        return log
    try:
        truth = load_truth(path)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):  # not whole: the log stands alone
        return log
    if "mono_ns" not in truth or len(truth["mono_ns"]) == 0:
        return log
    t_mono = truth["mono_ns"].astype(np.int64)
    sample_mono = (
        c["t_ns"].astype(np.int64) - int(meta["clock_anchor_epoch_ns"]) + int(meta["clock_anchor_monotonic_ns"])
    )
    idx = np.searchsorted(t_mono, sample_mono, side="right") - 1
    ok = idx >= 0
    ok[ok] = sample_mono[ok] - t_mono[idx[ok]] <= MAX_GAP_NS
    cycles = c.copy()
    cycles["q_true"][ok] = truth["q_rad"][idx[ok]]
    cycles["qdot_true"][ok] = truth["qdot_rad_s"][idx[ok]]
    return dataclasses.replace(log, cycles=cycles)
