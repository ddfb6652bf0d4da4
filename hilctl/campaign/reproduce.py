"""``hilctl reproduce``: every case of the paper in three readings, metrics, figures and claim verdicts.

Writes into the output folder: ``metrics.json`` (per run and reading: the summary, the windowed
metrics and, over seeds, their 95 % intervals; the claims' verdicts), the paper's figures,
``report.md``, and with ``log="full"`` or ``"decimated"`` each sampled run's MCAP (the default
``"none"`` keeps none: the figures and metrics read the kept series, taken from every cycle).
Every finished point is kept in ``points/`` (its summary and series, named by the content hash of
what it computes), so a rerun of the same settings resumes: only points not done yet run.
``--seeds N`` runs every point the noise touches (torque disturbance, sensor noise) with
``sim.seed`` 0..N-1; its numbers are the mean over seeds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hilctl.campaign.cases import Cases, load_cases, load_claims
from hilctl.campaign.claims import ClaimResult, evaluate
from hilctl.campaign.executor import OnResult, execute
from hilctl.campaign.figures import figure_name, overlay, readings_figure
from hilctl.campaign.log_modes import log_mode
from hilctl.campaign.metrics import windowed
from hilctl.campaign.points import (
    SIM_TIME_METRICS,
    Point,
    PointResult,
    Reading,
    content_hash,
    is_done,
    load_point,
)
from hilctl.campaign.report import write_report
from hilctl.campaign.series import Series, load_series, save_series
from hilctl.control.conditions import gain_conditions, model_bounds, torque_budget
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import EsoRbfParams

READINGS: tuple[Reading, ...] = ("sampled", "zoh", "continuous")
READINGS_RUN = "nominal/proposed-x0"  # the run whose readings share one figure
SUMMARY_KEYS = (
    "log",
    "joints",
    "exit_reason",
    "applicable",
    "measurement_valid",
    "measurement_invalid_reason",
    *SIM_TIME_METRICS,
    "watchdog",
)


@dataclass(frozen=True)
class Reproduction:
    out_dir: Path
    metrics: dict[str, Any]
    claims: list[ClaimResult]
    figures: list[Path]
    report: Path
    ran: int = 0
    reused: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": str(self.out_dir),
            "metrics": str(self.out_dir / "metrics.json"),
            "report": str(self.report),
            "figures": [str(p) for p in self.figures],
            "ran": self.ran,
            "reused": self.reused,
            "claims": [c.to_dict() for c in self.claims],
        }


@dataclass(frozen=True)
class _Planned:
    run: str  # case/run
    reading: Reading
    seed: int
    point: Point


def _noisy(point: Point, out_dir: Path) -> tuple[bool, str]:
    """(whether a seed changes the point, the content hash naming it)."""
    loaded = load_point(point, out_dir, check=False)
    sim = loaded.profile.sim
    noisy = sim is not None and (
        (sim.disturbance is not None and sim.disturbance.active) or sim.sensor_noise.position_std_rad > 0
    )
    return noisy, content_hash(loaded, point.reading)


def plan(cases: Cases, out_dir: Path, duration_s: float, extra: tuple[str, ...], seeds: int) -> list[_Planned]:
    """Every point, seeds only where noise makes them differ; keys are content hashes (resume)."""
    out: list[_Planned] = []
    for seed in range(seeds):
        for run, p in cases.points(duration_s, READINGS, extra, seed if seeds > 1 else None):
            noisy, digest = _noisy(p, out_dir)
            if seed > 0 and not noisy:
                continue
            stem = f"{p.key}-{digest[:12]}"
            out.append(_Planned(run, p.reading, seed, Point(stem, p.profile, p.overrides, p.reading, keep_series=True)))
    return out


def reproduce(
    out_dir: Path,
    duration_s: float = 30.0,
    jobs: int | None = None,
    on_result: OnResult | None = None,
    overrides: Sequence[str] = (),
    seeds: int = 1,
    log: str = "none",
) -> Reproduction:
    """Run (or resume) every point, then judge the claims and draw the figures."""
    if seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    cases = load_cases()
    claims = load_claims(cases)
    out_dir.mkdir(parents=True, exist_ok=True)
    done_dir = out_dir / "points"
    done_dir.mkdir(exist_ok=True)
    planned = plan(cases, out_dir, duration_s, tuple(overrides), seeds)
    points = [replace(pp.point, log=log_mode(log)) for pp in planned]
    todo = [p for p in points if not is_done(p, out_dir, done_dir / f"{p.key}.json")]

    def save(result: PointResult) -> None:
        summary = {k: result.summary.get(k) for k in SUMMARY_KEYS if k in result.summary}
        if result.series is not None:
            save_series(result.series, done_dir / f"{result.key}.npz")
        (done_dir / f"{result.key}.json").write_text(json.dumps(summary, allow_nan=False), encoding="utf-8")
        if on_result is not None:
            on_result(result)

    execute(todo, str(out_dir), jobs, None, save)
    results: dict[tuple[str, str], list[tuple[dict[str, Any], Series | None]]] = {}
    for pp in planned:
        summary = json.loads((done_dir / f"{pp.point.key}.json").read_text(encoding="utf-8"))
        npz = done_dir / f"{pp.point.key}.npz"
        results.setdefault((pp.run, pp.reading), []).append((summary, load_series(npz) if npz.is_file() else None))
    runs = _metrics(cases, results, out_dir, tuple(overrides))
    verdicts = evaluate(claims, runs, READINGS)
    figures = _figures(out_dir, cases, results)
    metrics = {
        "duration_s": duration_s,
        "readings": list(READINGS),
        "seeds": seeds,
        "overrides": list(overrides),
        "runs": runs,
        "claims": [v.to_dict() for v in verdicts],
    }
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1, allow_nan=False), encoding="utf-8")
    report = write_report(out_dir / "report.md", duration_s, cases, runs, verdicts, figures, READINGS, seeds)
    return Reproduction(
        out_dir, metrics, verdicts, [p for p, _ in figures], report, len(todo), len(planned) - len(todo)
    )


def _metrics(
    cases: Cases,
    results: dict[tuple[str, str], list[tuple[dict[str, Any], Series | None]]],
    out_dir: Path,
    extra: tuple[str, ...],
) -> dict[str, dict[str, Any]]:
    """run -> reading -> summary (first seed), windows (mean over seeds), ci95 (when seeds > 1)."""
    runs: dict[str, dict[str, Any]] = {}
    cache: dict[Any, Any] = {}
    for key in cases.run_keys():
        runs[key] = {}
        conditions = _conditions(cases, key, out_dir, extra, cache)
        for reading in cases.readings_of(key, READINGS):
            got = results.get((key, reading), [])
            if not got:
                continue
            per_seed = [windowed(s) if s is not None else {} for _, s in got]
            windows = _mean(per_seed)
            if conditions:
                windows["conditions"] = conditions
            entry: dict[str, Any] = {"summary": got[0][0], "windows": windows}
            if len(per_seed) > 1:
                entry["ci95"] = _ci95(per_seed)
            runs[key][reading] = entry
    return runs


def _conditions(
    cases: Cases, key: str, out_dir: Path, extra: tuple[str, ...], cache: dict[Any, Any]
) -> dict[str, float]:
    """Conditions (33)-(37) of a run's gains as 1/0 (the Theorem 3 and Lemma 1 rows); {} for others."""
    case, run = key.split("/")
    loaded = load_point(Point("probe", cases.run(key).profile, (*cases.overrides(case, run), *extra)), out_dir, False)
    p = loaded.profile
    if not isinstance(p.controller, EsoRbfParams):
        return {}
    nominal = p.nominal_params()
    if nominal not in cache:
        cache[nominal] = model_bounds(TwoLinkModel(nominal))
    traj = p.trajectory.sinusoid()
    gains = gain_conditions(p.controller, traj, cache[nominal])
    oks = [m.ok for m in gains.items] + [torque_budget(p.controller, traj, cache[nominal]).ok]
    return {name: float(ok) for name, ok in zip(("cond_33", "cond_34", "cond_35", "cond_36", "cond_37"), oks)}


def _combine(values: list[Any], how: str) -> Any:
    """Element-wise over seeds: the mean, or the 95 % interval of the mean (normal, 1.96 sd/sqrt(n))."""
    if all(isinstance(v, list) for v in values):
        return [_combine(list(col), how) for col in zip(*values)]
    nums = [float(v) for v in values if isinstance(v, (int, float)) and v is not None and math.isfinite(v)]
    if len(nums) != len(values) or not nums:
        return None
    mean = float(np.mean(nums))
    if how == "mean":
        return mean
    half = 1.96 * float(np.std(nums, ddof=1)) / math.sqrt(len(nums)) if len(nums) > 1 else 0.0
    return [mean - half, mean + half]


def _mean(per_seed: list[dict[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    return _over_seeds(per_seed, "mean")


def _ci95(per_seed: list[dict[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """{window: {metric: [lo, hi]}} (per-joint metrics: [[lo per joint], [hi per joint]])."""
    out = _over_seeds(per_seed, "ci")
    for metrics in out.values():
        for name, v in metrics.items():
            if isinstance(v, list) and v and isinstance(v[0], list):
                metrics[name] = [[x[0] for x in v], [x[1] for x in v]]
    return out


def _over_seeds(per_seed: list[dict[str, dict[str, Any]]], how: str) -> dict[str, dict[str, Any]]:
    first = per_seed[0]
    return {
        w: {m: _combine([s.get(w, {}).get(m) for s in per_seed], how) for m in first[w]}
        for w in first
        if all(w in s for s in per_seed)
    }


def _figures(
    out_dir: Path, cases: Cases, results: dict[tuple[str, str], list[tuple[dict[str, Any], Series | None]]]
) -> list[tuple[Path, str]]:
    """The paper's figures (continuous reading where it applies, else sampled) and the readings figure."""

    def curves_of(run_key: str) -> tuple[str, list[Series]] | None:
        for reading in ("continuous", "sampled", "zoh"):
            got = [s for _, s in results.get((run_key, reading), []) if s is not None]
            if got:
                return reading, got
        return None

    joints = _joint_names(results)
    out: list[tuple[Path, str]] = []
    for name, case in cases.cases.items():
        for spec in case.figures:
            curves = []
            used = set()
            for r, run in case.runs.items():
                if spec.runs is not None and r not in spec.runs:
                    continue
                found = curves_of(f"{name}/{r}")
                if found is not None:
                    used.add(found[0])
                    curves.append((f"{run.label} [{found[0]}]", found[1]))
            path = overlay(out_dir / figure_name(name, spec), case.title, spec.quantity, curves, joints)
            paper = f"the paper's Fig. {spec.number}" if spec.number else "no paper figure"
            out.append((path, f"{name}, {spec.quantity} ({paper}); {' and '.join(sorted(used))} reading"))
    label = cases.run(READINGS_RUN).label
    for quantity in ("error", "torque"):
        curves = [
            (f"{label}, {r}", [s for _, s in results[(READINGS_RUN, r)] if s is not None])
            for r in READINGS
            if (READINGS_RUN, r) in results
        ]
        path = readings_figure(out_dir / f"readings_nominal_{quantity}.png", quantity, curves, joints)
        out.append((path, f"{READINGS_RUN}, {quantity}: the three readings overlaid"))
    return out


def _joint_names(results: dict[tuple[str, str], list[tuple[dict[str, Any], Series | None]]]) -> list[str]:
    for got in results.values():
        for summary, _ in got:
            if names := summary.get("joints"):
                return [str(n) for n in names]
    return ["joint1", "joint2"]
