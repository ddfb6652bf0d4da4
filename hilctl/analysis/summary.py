"""The run summary: the numbers of the CLI's ``analyze --json`` / ``run --json`` contract.

Keys of the contract: ``log, cycles, duration_s, rate_hz, joints, rmse_rad, steady_rmse_rad,
max_abs_error_rad, max_abs_torque_nm, torque_limit_nm, watchdog, faults, loop, records_dropped,
recovered``. Extras are added beside them, never instead. Every value is JSON-ready (no NaN: null).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from hilctl import checks
from hilctl.recorder.decimate import META_DECIMATION, decimation_of
from hilctl.recorder.reader import RunLog


def _clean(value: Any) -> Any:
    """numpy -> Python, non-finite -> None, recursively."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _per_joint(x: np.ndarray, fn: str) -> list[float | None]:
    """RMS or max-abs per joint over rows of ``x`` (n_cycles, n); None when no rows."""
    if len(x) == 0:
        return [None] * x.shape[1]
    with np.errstate(invalid="ignore"):
        out = np.sqrt(np.mean(x**2, axis=0)) if fn == "rms" else np.max(np.abs(x), axis=0)
    return [float(v) for v in out]


def _meta_number(meta: dict[str, str], key: str) -> Any:
    """A numeric metadata value (JSON text: a number or a list), or None when absent/unparsable."""
    try:
        return json.loads(meta[key])
    except (KeyError, ValueError):
        return None


def records_dropped(log: RunLog) -> int:
    """Cycles missing from the log: gaps in the cycle index, or the recorder's own count if larger.

    Ring drops show up as gaps, so the two are not added; the recorder's count (written at finish)
    also covers drops after the last recorded cycle. A recovered log has no final count.
    """
    cyc = log.cycles["cycle"].astype(np.int64)
    every = decimation_of(log.metadata)  # a decimated log keeps cycles every N apart
    gaps = int((cyc[-1] - cyc[0]) // every + 1 - len(np.unique(cyc))) if len(cyc) else 0
    reported = log.metadata.get("hilctl.result", {}).get("records_dropped")
    return max(gaps, int(reported)) if reported is not None else gaps


def summarize(log: RunLog, settle_s: float = 2.0) -> dict[str, Any]:
    """Summary of one run; ``settle_s`` seconds from the first cycle are left out of ``steady_*``.

    Of a decimated log (``hilctl.recorder.decimate``) each kept cycle stands for ``decimation``
    cycles in the time counts; ``cycles``, ``watchdog`` and ``loop.overruns`` are the full run's,
    from the decimation record (``cycles_kept``: the cycles in the log); its peaks and RMS are
    those of the kept cycles.
    """
    c = log.cycles
    run = log.metadata.get("hilctl", {})
    result = log.metadata.get("hilctl.result", {})
    n = log.n_joints
    t = c["t_s"]
    period = _meta_number(run, "period_s")
    rate = _meta_number(run, "rate_hz")
    if rate is None and len(t) > 1:
        rate = 1.0 / float(np.median(np.diff(t)))
    if period is None and rate:
        period = 1.0 / rate
    every = decimation_of(log.metadata)
    held = period * every if period else None  # the time one recorded cycle stands for
    duration = float(t[-1] - t[0] + (held or 0.0)) if len(t) else 0.0
    joints = _meta_number(run, "joints")
    limit = _meta_number(run, "torque_limit_nm")
    steady = c[t - t[0] >= settle_s] if len(t) else c
    lateness = c["lateness_s"][np.isfinite(c["lateness_s"])]
    flags = c["watchdog_flags"]
    full = log.metadata.get(META_DECIMATION, {})  # counts over every cycle, kept or not
    fired = json.loads(full["watchdog_bits"]) if "watchdog_bits" in full else None

    out: dict[str, Any] = {
        "log": str(log.path),
        "cycles": int(full.get("cycles_recorded", len(c))),
        "duration_s": duration,
        "rate_hz": rate,
        "joints": joints if joints is not None else [f"joint{i + 1}" for i in range(n)],
        "rmse_rad": _per_joint(c["e"], "rms"),
        "steady_rmse_rad": _per_joint(steady["e"], "rms"),
        "max_abs_error_rad": _per_joint(c["e"], "max"),
        "max_abs_torque_nm": _per_joint(c["tau_cmd"], "max"),
        "torque_limit_nm": limit,
        "watchdog": {
            key: int(np.count_nonzero(flags & kind.bit)) if fired is None else int(fired.get(str(kind.bit), 0))
            for key, kind in checks.kinds().items()
        },
        "faults": [e for e in log.events if e.get("kind") == "fault"],
        "loop": {
            "lateness_p50_s": float(np.percentile(lateness, 50)) if len(lateness) else None,
            "lateness_p99_s": float(np.percentile(lateness, 99)) if len(lateness) else None,
            "lateness_max_s": float(lateness.max()) if len(lateness) else None,
            "overruns": int(full.get("overruns", np.count_nonzero(c["overrun"]))),
        },
        "records_dropped": records_dropped(log),
        "recovered": bool(log.recovered),
        # extras
        "settle_s": settle_s,
        "max_abs_applied_torque_nm": _per_joint(c["tau_applied"], "max"),
        "time_at_limit_s": _time_at_limit(c["tau_applied"], limit, held),
        "decimation": every,
        "cycles_kept": len(c),
        "nn_norm_final": float(c["nn_norm"][-1]) if len(c) else None,
        "velocity_error_rmse_rad_s": _velocity_error_rmse(c),
        "compute_p99_s": float(np.nanpercentile(c["compute_s"], 99))
        if len(c) and np.isfinite(c["compute_s"]).any()
        else None,
        "events": len(log.events),
        "link_events": link_event_counts(log.events),
        "driver": _driver_counters(log.events, result),
        "segments": [str(p) for p in log.paths],
        "truncated_reason": log.truncated_reason,
        "damaged_records": log.damaged_records,
        "cycles_lost": log.cycles_lost,
        "end_reason": result.get("reason"),
        "deployment_id": run.get("deployment_id"),
        "controller": run.get("controller"),
        "profile": run.get("profile_name"),
    }
    cleaned: dict[str, Any] = _clean(out)
    return cleaned


def link_event_counts(events: list[dict[str, Any]]) -> dict[str, int]:
    """How many link events of each type (loss, restore, late, gap, drive fault) the run logged."""
    counts: dict[str, int] = {}
    for e in events:
        if e.get("kind") == "link":
            key = str(e.get("type", "unknown"))
            counts[key] = counts.get(key, 0) + 1
    return counts


def _driver_counters(events: list[dict[str, Any]], result: dict[str, str]) -> dict[str, Any] | None:
    """The driver's final counters and last drive STATUS: from the result metadata, or the event."""
    if "driver" in result:
        try:
            found: dict[str, Any] = json.loads(result["driver"])
        except ValueError:
            found = {}
    else:
        found = next((e for e in reversed(events) if e.get("kind") == "driver"), {})
    return {k: v for k, v in found.items() if k not in ("t_ns", "cycle", "kind")} or None


def _time_at_limit(tau: np.ndarray, limit: Any, period: float | None) -> list[float | None]:
    """Seconds per joint the applied torque sat at the limit (within 0.1 %)."""
    if limit is None or period is None or len(tau) == 0:
        return [None] * tau.shape[1]
    lim = np.broadcast_to(np.asarray(limit, dtype=float), (tau.shape[1],))
    at = np.abs(tau) >= lim * (1.0 - 1e-3)
    return [float(v) * period for v in at.sum(axis=0)]


def _velocity_error_rmse(c: np.ndarray) -> list[float | None] | None:
    """RMS of the observer's velocity estimate x2 against simulation truth; None without truth."""
    n = c["q"].shape[1]
    err = c["xhat"].reshape(len(c), n, 3)[:, :, 1] - c["qdot_true"]
    ok = np.isfinite(err).all(axis=1)
    if not ok.any():
        return None
    return _per_joint(err[ok], "rms")
