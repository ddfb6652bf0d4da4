"""``hilctl reproduce``: every case of the paper in both readings, metrics, figures and claim verdicts.

Writes into the output folder: each sampled run's MCAP, ``metrics.json`` (per run and reading: the
summary and the windowed metrics; the claims' verdicts), the paper's figures as overlays across
controllers from the sampled reading, one figure overlaying the two readings of the nominal case,
and ``report.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilctl.campaign.cases import Cases, load_cases, load_claims, point_key
from hilctl.campaign.claims import ClaimResult, evaluate
from hilctl.campaign.executor import OnResult, execute
from hilctl.campaign.figures import figure_name, overlay
from hilctl.campaign.metrics import windowed
from hilctl.campaign.points import SIM_TIME_METRICS, PointResult, Reading
from hilctl.campaign.report import write_report
from hilctl.campaign.series import Series

READINGS: tuple[Reading, ...] = ("sampled", "continuous")
READINGS_RUN = "nominal/proposed-x0"  # the run whose two readings share one figure
SUMMARY_KEYS = ("log", "exit_reason", *SIM_TIME_METRICS, "watchdog")


@dataclass(frozen=True)
class Reproduction:
    out_dir: Path
    metrics: dict[str, Any]
    claims: list[ClaimResult]
    figures: list[Path]
    report: Path

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": str(self.out_dir),
            "metrics": str(self.out_dir / "metrics.json"),
            "report": str(self.report),
            "figures": [str(p) for p in self.figures],
            "claims": [c.to_dict() for c in self.claims],
        }


def reproduce(
    out_dir: Path, duration_s: float = 30.0, jobs: int | None = None, on_result: OnResult | None = None
) -> Reproduction:
    cases = load_cases()
    claims = load_claims(cases)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = {r.key: r for r in execute(cases.points(duration_s, READINGS), str(out_dir), jobs, None, on_result)}
    runs: dict[str, dict[str, Any]] = {}
    for key in cases.run_keys():
        runs[key] = {}
        for reading in READINGS:
            r = results[point_key(key, reading)]
            assert r.series is not None  # reproduce's points keep their series
            runs[key][reading] = {
                "summary": {k: r.summary.get(k) for k in SUMMARY_KEYS if k in r.summary},
                "windows": windowed(r.series),
            }
    verdicts = evaluate(claims, runs, READINGS)
    figures = _figures(out_dir, cases, results)
    metrics = {
        "duration_s": duration_s,
        "readings": list(READINGS),
        "runs": runs,
        "claims": [v.to_dict() for v in verdicts],
    }
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1, allow_nan=False), encoding="utf-8")
    report = write_report(out_dir / "report.md", duration_s, cases, runs, verdicts, figures, READINGS)
    return Reproduction(out_dir, metrics, verdicts, [p for p, _ in figures], report)


def _figures(out_dir: Path, cases: Cases, results: dict[str, PointResult]) -> list[tuple[Path, str]]:
    """The paper's figures (sampled reading) and the readings figure; (path, what it shows)."""

    def series(run_key: str, reading: Reading) -> Series:
        s = results[point_key(run_key, reading)].series
        assert s is not None
        return s

    joints = _joint_names(results)
    out: list[tuple[Path, str]] = []
    for name, case in cases.cases.items():
        for spec in case.figures:
            curves = [(run.label, series(f"{name}/{r}", "sampled")) for r, run in case.runs.items()]
            path = overlay(out_dir / figure_name(name, spec), case.title, spec.quantity, curves, joints)
            paper = f"the paper's Fig. {spec.number}" if spec.number else "no paper figure"
            out.append((path, f"{name}, {spec.quantity} ({paper}); sampled reading"))
    case_name, run_name = READINGS_RUN.split("/")
    label = cases.cases[case_name].runs[run_name].label
    for quantity in ("error", "torque"):
        curves = [(f"{label}, {r}", series(READINGS_RUN, r)) for r in READINGS]
        name = f"readings_{case_name}_{quantity}.png"
        path = overlay(out_dir / name, "sampled vs continuous", quantity, curves, joints)
        out.append((path, f"{READINGS_RUN}, {quantity}: the sampled and the continuous reading overlaid"))
    return out


def _joint_names(results: dict[str, PointResult]) -> list[str]:
    for r in results.values():
        if names := r.summary.get("joints"):
            return [str(n) for n in names]
    return ["joint1", "joint2"]
