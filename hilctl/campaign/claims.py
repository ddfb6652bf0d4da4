"""Verdicts on the paper's claims: each check of ``claims.yaml`` against reproduce's metrics.

Per-joint values reduce to the worst joint (the largest); several runs to the worst run for the
relation (the largest for ``<``/``<=``, the smallest for ``>``/``>=``). The verdict is the reading the
claim names (``check.reading``); the other readings' numbers stand beside it, with their ratio when
it exceeds ``RATIO_SHOWN``. A claim is judged under each convention it lists (the disturbance's
sign, X-hat1(0)), and the verdict says both. No verdict is given where none can stand:

- ``ill-posed``: the claim cannot pass or its case is infeasible (``ill_posed`` says why);
- ``invalid``: a run it rests on had an invalid measurement (a sensor out of range, q off the
  truth); a number from such a run in any reading is marked invalid too;
- ``n/a``: the reading does not apply to a run (a sampled filter has no continuous form), or the
  run did not reach the window.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from hilctl.campaign.cases import Check, Claim, Claims

Verdict = Literal["reproduced", "refuted", "ill-posed", "invalid", "n/a", "not rerunnable"]
Metrics = dict[str, dict[str, dict[str, Any]]]  # run key -> reading -> {"summary", "windows", "ci95"}

_RELATIONS: dict[str, Callable[[float, float], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}
#: readings whose numbers differ by more than this factor get a ratio in the report
RATIO_SHOWN = 1.5


@dataclass(frozen=True)
class Judged:
    """One convention's verdict, its numbers per reading and why (when no verdict)."""

    verdict: Verdict
    ours: dict[str, float | None]
    reference: dict[str, float | None]
    note: str = ""
    ci95: dict[str, tuple[float, float] | None] = field(default_factory=dict)
    invalid: tuple[str, ...] = ()  # readings whose number comes from a run with an invalid measurement

    def to_dict(self) -> dict[str, Any]:
        return {
            "invalid_readings": list(self.invalid),
            "verdict": self.verdict,
            "ours": self.ours,
            "reference": self.reference,
            "note": self.note,
            "ci95": {k: list(v) if v else None for k, v in self.ci95.items()},
        }


@dataclass(frozen=True)
class ClaimResult:
    claim: Claim
    verdict: Verdict
    ours: dict[str, float | None]  # reading -> our number (the default convention)
    reference: dict[str, float | None]  # reading -> the bound or the other run's number
    note: str = ""
    conventions: dict[str, Judged] = field(default_factory=dict)  # name -> the verdict under it
    ratio: float | None = None  # largest / smallest reading's number, when > RATIO_SHOWN
    ci95: dict[str, tuple[float, float] | None] = field(default_factory=dict)
    invalid: tuple[str, ...] = ()  # readings whose number comes from a run with an invalid measurement

    @property
    def reading(self) -> str | None:
        return self.claim.check.reading if self.claim.check else None

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.claim.id,
            "source": self.claim.source,
            "claim": self.claim.claim,
            "reading": self.reading,
            "verdict": self.verdict,
            "ours": self.ours,
            "reference": self.reference,
            "relation": self.claim.check.relation if self.claim.check else None,
            "versus": self.claim.check.versus if self.claim.check else None,
            "note": self.note,
            "ratio_between_readings": self.ratio,
            "ci95": {k: list(v) if v else None for k, v in self.ci95.items()},
            "invalid_readings": list(self.invalid),
            "conventions": {k: v.to_dict() for k, v in self.conventions.items()},
        }


def _reduce(value: Any) -> float | None:
    if isinstance(value, list):
        finite = [v for v in value if v is not None]
        return max(finite) if len(finite) == len(value) and finite else None
    return float(value) if value is not None else None


def _window(metrics: Metrics, run: str, reading: str, window: str, part: str = "windows") -> dict[str, Any]:
    windows: dict[str, dict[str, Any]] = metrics.get(run, {}).get(reading, {}).get(part) or {}
    if window == "last":
        timed = [w for w in windows if w not in ("all", "conditions")]
        window = timed[-1] if timed else "all"
    return windows.get(window, {})


def _value(metrics: Metrics, run: str, reading: str, metric: str, window: str) -> float | None:
    return _reduce(_window(metrics, run, reading, window).get(metric))


def _interval(metrics: Metrics, runs: tuple[str, ...], reading: str, c: Check) -> tuple[float, float] | None:
    """The 95 % interval over seeds of a one-run check's number (None: one seed, or several runs)."""
    if len(runs) != 1:
        return None
    ci = _window(metrics, runs[0], reading, c.window, "ci95").get(c.metric)
    if not ci:
        return None
    lo, hi = ci
    return (_reduce(lo) or 0.0, _reduce(hi) or 0.0) if isinstance(lo, list) else (float(lo), float(hi))


def _numbers(check: Check, metrics: Metrics, reading: str) -> tuple[float | None, float | None]:
    """(our number, the reference) in one reading; None when a run did not produce the value."""
    values = [_value(metrics, r, reading, check.metric, check.window) for r in check.runs]
    ours = None
    if values and all(v is not None for v in values):
        found = [v for v in values if v is not None]
        ours = max(found) if check.relation in ("<", "<=") else min(found)
    if check.versus is not None:
        return ours, _value(metrics, check.versus, reading, check.metric, check.window)
    return ours, check.bound


def _runs(check: Check) -> tuple[str, ...]:
    return (*check.runs, *([check.versus] if check.versus else []))


def _invalid(check: Check, metrics: Metrics, reading: str) -> str | None:
    """Why a run of the check had an invalid measurement in this reading (None: all valid)."""
    for run in _runs(check):
        summary = metrics.get(run, {}).get(reading, {}).get("summary") or {}
        if summary.get("measurement_valid") is False:
            return f"{run} ({reading}): {summary.get('measurement_invalid_reason')}"
    return None


def _why_not(check: Check, metrics: Metrics) -> tuple[Verdict, str] | None:
    """A reading that does not apply to a run of the check."""
    for run in _runs(check):
        summary = metrics.get(run, {}).get(check.reading, {}).get("summary")
        if summary is None:
            return "n/a", f"{run} is not run in the {check.reading} reading"
        if summary.get("applicable") is False:
            return "n/a", f"{run}: {summary.get('exit_reason')}"
    return None


def judge(claim: Claim, check: Check, metrics: Metrics, readings: tuple[str, ...]) -> Judged:
    ours: dict[str, float | None] = {}
    ref: dict[str, float | None] = {}
    ci: dict[str, tuple[float, float] | None] = {}
    for reading in readings:
        ours[reading], ref[reading] = _numbers(check, metrics, reading)
        ci[reading] = _interval(metrics, check.runs, reading, check)
    invalid = tuple(r for r in readings if _invalid(check, metrics, r) is not None)
    if (why_invalid := _invalid(check, metrics, check.reading)) is not None:
        also = f"; and {claim.ill_posed}" if claim.ill_posed else ""
        return Judged("invalid", ours, ref, f"invalid measurement: {why_invalid}{also}", ci, invalid)
    if claim.ill_posed:
        return Judged("ill-posed", ours, ref, claim.ill_posed, ci, invalid)
    if (why := _why_not(check, metrics)) is not None:
        return Judged(why[0], ours, ref, why[1], ci, invalid)
    o, b = ours.get(check.reading), ref.get(check.reading)
    if o is None or b is None:
        why_none = f"window {check.window} not reached: run longer"
        return Judged("n/a", ours, ref, why_none, ci, invalid)
    holds = _RELATIONS[check.relation](o, b)
    return Judged("reproduced" if holds else "refuted", ours, ref, "", ci, invalid)


def reading_ratio(ours: dict[str, float | None]) -> float | None:
    """Largest over smallest |number| across readings, when it exceeds RATIO_SHOWN."""
    vals = [abs(v) for v in ours.values() if v is not None and v != 0.0]
    if len(vals) < 2:
        return None
    ratio = max(vals) / min(vals)
    return ratio if ratio > RATIO_SHOWN else None


def evaluate(claims: Claims, metrics: Metrics, readings: tuple[str, ...]) -> list[ClaimResult]:
    out = []
    for claim in claims.claims:
        if claim.check is None:
            out.append(ClaimResult(claim, "not rerunnable", {}, {}, claim.not_rerunnable or ""))
            continue
        judged = {name: judge(claim, check, metrics, readings) for name, check in claim.checks().items()}
        main = judged.pop("")
        out.append(
            ClaimResult(
                claim,
                main.verdict,
                main.ours,
                main.reference,
                main.note,
                judged,
                reading_ratio(main.ours),
                main.ci95,
                main.invalid,
            )
        )
    return out
