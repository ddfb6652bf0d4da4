"""``hilctl sweep``: run a campaign's points, gather the results table, draw its maps, keep the gains.

Each point is a lock-step deployment (or a harness run) with its own MCAP in ``OUT/``, named after
the content hash of its resolved profile and reading; its row is saved as ``OUT/points/KEY.json``
the moment it finishes, so a rerun of the same spec skips every point already done (resume).
The table (``results.parquet``, ``results.csv``) holds the point's parameters and the
``analyze --json`` metrics that depend on simulated time only (no wall-clock figures), one column per
joint and a ``.max`` column of the worst joint: pool, cluster or rerun give identical tables.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from hilctl.campaign.executor import execute
from hilctl.campaign.figures import heatmap, interval_plot
from hilctl.campaign.log_modes import log_mode
from hilctl.campaign.points import SIM_TIME_METRICS, Point, PointResult, content_hash, is_done, load_point
from hilctl.campaign.sweep_spec import SweepSpec, cell
from hilctl.config.loader import LoadedProfile
from hilctl.control.conditions import gain_conditions, model_bounds, torque_budget
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams


@dataclass(frozen=True)
class PlannedPoint:
    point: Point
    params: dict[str, Any]
    seed: int
    conditions: dict[str, bool | None]


@dataclass
class SweepResult:
    out_dir: Path
    rows: list[dict[str, Any]]
    ran: int
    reused: int
    skipped: int
    files: dict[str, Path] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": str(self.out_dir),
            "points": len(self.rows),
            "ran": self.ran,
            "reused": self.reused,
            "skipped": self.skipped,
            "files": {k: str(v) for k, v in self.files.items()},
        }


def plan(spec: SweepSpec, out_dir: Path) -> list[PlannedPoint]:
    """Every point of the spec, resolved (so a bad override fails before anything runs) and hashed."""
    out: list[PlannedPoint] = []
    bounds_cache: dict[Any, Any] = {}
    for params in spec.combinations():
        for seed in spec.seeds:
            overrides = spec.overrides(params, seed)
            probe = Point("probe", spec.profile, overrides, spec.reading, spec.settle_s)
            loaded = load_point(probe, out_dir)
            key = f"{spec.name}-{content_hash(loaded, spec.reading)[:16]}"
            point = Point(key, spec.profile, overrides, spec.reading, spec.settle_s)
            conditions = _conditions(loaded, bounds_cache) if spec.search is not None else {}
            out.append(PlannedPoint(point, params, seed, conditions))
    return out


def _conditions(loaded: LoadedProfile, cache: dict[Any, Any]) -> dict[str, bool | None]:
    """Conditions (33)-(37) of the point's gains (None for a controller they do not apply to)."""
    p = loaded.profile
    c = p.controller
    names = ("cond_33", "cond_34", "cond_35", "cond_36", "cond_37")
    if not isinstance(c, EsoRbfParams):
        return dict.fromkeys((*names, "conditions_ok"))
    nominal = p.nominal_params()
    if nominal not in cache:
        cache[nominal] = model_bounds(TwoLinkModel(nominal))
    traj = p.trajectory.sinusoid()
    gains = gain_conditions(c, traj, cache[nominal])
    budget = torque_budget(c, traj, cache[nominal])
    oks = [m.ok for m in gains.items] + [budget.ok]
    return {**dict(zip(names, oks)), "conditions_ok": all(oks)}


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    jobs: int | None = None,
    cluster: str | None = None,
    on_result: Callable[[PointResult], None] | None = None,
    on_plan: Callable[[int], None] | None = None,
    log: str = "full",
) -> SweepResult:
    """Run the points not done yet, then write the table, maps and search results of all of them."""
    out_dir.mkdir(parents=True, exist_ok=True)
    done_dir = out_dir / "points"
    done_dir.mkdir(exist_ok=True)
    planned = plan(spec, out_dir)
    runnable = [
        pp
        for pp in planned
        if not (spec.search and spec.search.skip_failing and pp.conditions.get("conditions_ok") is False)
    ]
    mode = log_mode(log)
    todo = [
        pp for pp in runnable if not is_done(replace(pp.point, log=mode), out_dir, done_dir / f"{pp.point.key}.json")
    ]
    by_key = {pp.point.key: pp for pp in planned}
    if on_plan is not None:
        on_plan(len(todo))

    def save(result: PointResult) -> None:
        row = _row(by_key[result.key], result.summary)
        (done_dir / f"{result.key}.json").write_text(json.dumps(row, allow_nan=False), encoding="utf-8")
        if on_result is not None:
            on_result(result)

    points = [replace(pp.point, log=mode) for pp in todo]
    execute(points, str(out_dir), jobs, cluster, save)
    ran_keys = {pp.point.key for pp in runnable}
    rows = [
        json.loads((done_dir / f"{pp.point.key}.json").read_text(encoding="utf-8"))
        if pp.point.key in ran_keys
        else _row(pp, None)
        for pp in planned
    ]
    result = SweepResult(out_dir, rows, len(todo), len(runnable) - len(todo), len(planned) - len(runnable))
    result.files.update(_write_table(rows, out_dir, "results"))
    for m in spec.maps:
        path = out_dir / f"map_{_stem(m.metric)}_{_stem(m.x)}_{_stem(m.y)}.png"
        result.files[f"map:{m.metric}:{m.x}:{m.y}"] = heatmap(path, rows, m.x, m.y, f"{m.metric}.max", spec.name)
    for b in spec.bands:
        path = out_dir / f"band_{_stem(b.metric)}_{_stem(b.x)}.png"
        result.files[f"band:{b.metric}:{b.x}"] = interval_plot(path, rows, b, f"{b.metric}.max", spec.name)
    if spec.search is not None:
        kept = _search(rows, spec)
        result.files.update(_write_table(kept, out_dir, "search"))
    return result


def _row(pp: PlannedPoint, summary: dict[str, Any] | None) -> dict[str, Any]:
    row: dict[str, Any] = {"point": pp.point.key, "reading": pp.point.reading, "seed": pp.seed}
    row.update({path: cell(v) for path, v in pp.params.items()})
    row.update(pp.conditions)
    row["ran"] = summary is not None
    s = summary or {}
    joints = [str(j) for j in s.get("joints") or []]
    for name in SIM_TIME_METRICS:
        value = s.get(name)
        if isinstance(value, list):
            for i, v in enumerate(value):
                row[f"{name}.{joints[i] if i < len(joints) else i + 1}"] = v
            finite = [v for v in value if v is not None]
            row[f"{name}.max"] = max(finite) if finite else None
        else:
            row[name] = value
    row["watchdog_events"] = sum((s.get("watchdog") or {}).values()) if summary else None
    row["faults"] = len(s.get("faults") or []) if summary else None
    row["log"] = Path(s["log"]).name if s.get("log") else None
    return row


def _search(rows: list[dict[str, Any]], spec: SweepSpec) -> list[dict[str, Any]]:
    """Rows whose gains satisfy (33)-(37) and that track (metric <= max), best first."""
    assert spec.search is not None
    col, bound = f"{spec.search.metric}.max", spec.search.max
    kept = [r for r in rows if r.get("conditions_ok") and r.get(col) is not None and r[col] <= bound]
    return sorted(kept, key=lambda r: float(r[col]))


def _write_table(rows: list[dict[str, Any]], out_dir: Path, stem: str) -> dict[str, Path]:
    """Parquet and CSV of the rows (columns: the union, in first-seen order)."""
    columns: dict[str, None] = {}
    for r in rows:
        columns.update(dict.fromkeys(r))
    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows]) if rows else pa.table({})
    parquet, csv = out_dir / f"{stem}.parquet", out_dir / f"{stem}.csv"
    pq.write_table(table, parquet)
    pa_csv.write_csv(table, csv)
    return {f"{stem}.parquet": parquet, f"{stem}.csv": csv}


def _stem(path: str) -> str:
    return path.replace(".", "-")
