"""``hilctl compare``: runs side by side: their summary metrics, the ratios to the first run, and
what differs between the profiles they stored.

Each log is summarised as ``analyze`` does (``summarize``), over the same window of deployment time
when ``--window A:B`` is given; per-joint metrics become one row per joint. Logs of different
profiles are allowed: the profile diff (every field whose resolved value differs) is part of the
result, so a table never silently compares two different set-ups.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from hilctl.analysis.profiles import profile_diff, stored_data
from hilctl.analysis.summary import summarize
from hilctl.analysis.truth import with_truth
from hilctl.recorder.reader import RunLog, read_log

#: (summary key, label) of the compared metrics; ``loop.x`` reads a nested key
METRICS = (
    ("rmse_rad", "RMS error (rad)"),
    ("steady_rmse_rad", "steady RMS error (rad)"),
    ("max_abs_error_rad", "max |error| (rad)"),
    ("max_abs_torque_nm", "max |torque| (Nm)"),
    ("time_at_limit_s", "time at limit (s)"),
    ("nn_norm_final", "final ||W||"),
    ("velocity_error_rmse_rad_s", "velocity est. RMS error (rad/s)"),
    ("loop.lateness_p99_s", "lateness p99 (s)"),
    ("loop.overruns", "overruns"),
    ("records_dropped", "records dropped"),
)


def parse_window(text: str) -> tuple[float, float]:
    """``A:B`` seconds of deployment time; either side may be empty (``2:``, ``:10``)."""
    start, sep, end = text.partition(":")
    try:
        a = float(start) if start.strip() else 0.0
        b = float(end) if end.strip() else math.inf
    except ValueError:
        raise ValueError(f"--window {text!r}: expected A:B in seconds, e.g. 2:10") from None
    if not sep or not a < b or a < 0:
        raise ValueError(f"--window {text!r}: expected A:B with 0 <= A < B, e.g. 2:10")
    return a, b


def windowed(log: RunLog, window: tuple[float, float] | None) -> RunLog:
    """The log's cycles (and events) within ``window`` seconds from its first cycle."""
    if window is None or not len(log.cycles):
        return log
    t0 = log.cycles["t_s"][0]
    t = log.cycles["t_s"] - t0
    keep = (t >= window[0]) & (t <= window[1])
    if not keep.any():
        raise ValueError(f"{log.path}: no cycle in the window {window[0]:g}:{window[1]:g} s")
    t0_ns = int(log.cycles["t_ns"][0])
    lo, hi = t0_ns + window[0] * 1e9, t0_ns + window[1] * 1e9
    events = [e for e in log.events if lo <= e.get("t_ns", t0_ns) <= hi]
    return dataclasses.replace(log, cycles=log.cycles[keep], events=events)


def _value(summary: dict[str, Any], key: str) -> Any:
    node: Any = summary
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def _ratio(value: Any, first: Any) -> float | None:
    if not isinstance(value, (int, float)) or not isinstance(first, (int, float)) or first == 0:
        return None
    return float(value) / float(first)


def metric_rows(summaries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per metric (per joint for vectors): each log's value and its ratio to the first."""
    joints = summaries[0]["joints"]
    rows = []
    for key, label in METRICS:
        values = [_value(s, key) for s in summaries]
        if all(v is None for v in values):
            continue
        if any(isinstance(v, list) for v in values):
            for i, joint in enumerate(joints):
                col = [v[i] if isinstance(v, list) and i < len(v) else None for v in values]
                rows.append({"metric": f"{key}[{joint}]", "label": f"{label} {joint}", "values": col})
        else:
            rows.append({"metric": key, "label": label, "values": values})
    for row in rows:
        row["ratios"] = [_ratio(v, row["values"][0]) for v in row["values"]]
    return rows


def label_of(log: RunLog) -> str:
    return log.metadata.get("hilctl", {}).get("deployment_id") or log.path.stem


def compare(
    paths: list[Path],
    *,
    window: tuple[float, float] | None = None,
    settle_s: float = 2.0,
    plots: Path | None = None,
) -> dict[str, Any]:
    """The comparison (JSON-ready); with ``plots`` also the overlay figures."""
    logs = [windowed(with_truth(read_log(p)), window) for p in paths]
    summaries = [summarize(log, settle_s=settle_s) for log in logs]
    labels = [label_of(log) for log in logs]
    result: dict[str, Any] = {
        "logs": [{"log": s["log"], "label": lab, "profile": s["profile"]} for s, lab in zip(summaries, labels)],
        "window_s": None if window is None else [window[0], window[1] if math.isfinite(window[1]) else None],
        "metrics": metric_rows(summaries),
        "profile_diff": profile_diff([stored_data(log) for log in logs]),
    }
    if plots is not None:
        from hilctl.analysis.plots import write_overlays

        result["plots"] = [str(p) for p in write_overlays(logs, labels, plots)]
    return result


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    text = str(value)
    return text if len(text) <= 48 else text[:45] + "..."


def format_compare(result: dict[str, Any]) -> list[str]:
    """The table: one column per log (values, then ratios to the first), and the profile diff."""
    n = len(result["logs"])
    lines = [f"[{i}] {entry['label']}  ({entry['log']})" for i, entry in enumerate(result["logs"])]
    if result["window_s"] is not None:
        lo, hi = result["window_s"]
        lines.append(f"window: {lo:g} to {'end' if hi is None else f'{hi:g}'} s")
    width = max(len(r["label"]) for r in result["metrics"]) if result["metrics"] else 10
    head = "".join(f"{f'[{i}]':>12}" for i in range(n)) + "".join(f"{f'[{i}]/[0]':>10}" for i in range(1, n))
    lines += ["", f"{'metric':<{width}}{head}"]
    for row in result["metrics"]:
        cells = "".join(f"{_cell(v):>12}" for v in row["values"])
        ratios = "".join(f"{_cell(r):>10}" for r in row["ratios"][1:])
        lines.append(f"{row['label']:<{width}}{cells}{ratios}")
    diff = result["profile_diff"]
    lines += ["", "profile differences:" if diff else "profiles: identical"]
    for key, values in diff.items():
        lines.append(f"  {key}: " + " | ".join(f"[{i}] {_cell(v)}" for i, v in enumerate(values)))
    lines += [f"plot: {p}" for p in result.get("plots", [])]
    return lines
