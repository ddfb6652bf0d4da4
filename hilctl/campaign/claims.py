"""Verdicts on the paper's claims: each check of ``claims.yaml`` against reproduce's metrics.

Per-joint values reduce to the worst joint (the largest); several runs to the worst run for the
relation (the largest for ``<``/``<=``, the smallest for ``>``/``>=``). The verdict is the sampled
reading's (the deployed stack); the continuous reading's number stands beside it, and a disagreement
between the two is said in the note.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from hilctl.campaign.cases import Check, Claim, Claims
from hilctl.campaign.points import Reading

Verdict = Literal["reproduced", "refuted", "not rerunnable"]
Metrics = dict[str, dict[str, dict[str, Any]]]  # run key -> reading -> {"windows": {...}, ...}

_RELATIONS: dict[str, Callable[[float, float], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}
PRIMARY: Reading = "sampled"


@dataclass(frozen=True)
class ClaimResult:
    claim: Claim
    verdict: Verdict
    ours: dict[str, float | None]  # reading -> our number
    reference: dict[str, float | None]  # reading -> the bound or the other run's number
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.claim.id,
            "source": self.claim.source,
            "claim": self.claim.claim,
            "verdict": self.verdict,
            "ours": self.ours,
            "reference": self.reference,
            "relation": self.claim.check.relation if self.claim.check else None,
            "note": self.note,
        }


def _window_value(metrics: Metrics, run: str, reading: str, metric: str, window: str) -> float | None:
    windows: dict[str, dict[str, Any]] = metrics.get(run, {}).get(reading, {}).get("windows", {})
    if window == "last":
        timed = [w for w in windows if w != "all"]
        window = timed[-1] if timed else "all"
    value = windows.get(window, {}).get(metric)
    if isinstance(value, list):
        finite = [v for v in value if v is not None]
        return max(finite) if finite else None
    return float(value) if value is not None else None


def _checked(check: Check, metrics: Metrics, reading: str) -> tuple[float | None, float | None]:
    """(our number, the reference) for one reading; None when a run did not produce the value."""
    values = [_window_value(metrics, r, reading, check.metric, check.window) for r in check.runs]
    if any(v is None for v in values):
        ours = None
    else:
        found = [v for v in values if v is not None]
        ours = max(found) if check.relation in ("<", "<=") else min(found)
    if check.versus is not None:
        return ours, _window_value(metrics, check.versus, reading, check.metric, check.window)
    return ours, check.bound


def evaluate(claims: Claims, metrics: Metrics, readings: tuple[str, ...]) -> list[ClaimResult]:
    out = []
    for claim in claims.claims:
        if claim.check is None:
            out.append(ClaimResult(claim, "not rerunnable", {}, {}, claim.not_rerunnable or ""))
            continue
        check = claim.check
        ours: dict[str, float | None] = {}
        ref: dict[str, float | None] = {}
        holds: dict[str, bool | None] = {}
        for reading in readings:
            ours[reading], ref[reading] = _checked(check, metrics, reading)
            o, b = ours[reading], ref[reading]
            holds[reading] = None if o is None or b is None else _RELATIONS[check.relation](o, b)
        primary = holds.get(PRIMARY)
        if primary is None:
            out.append(
                ClaimResult(claim, "not rerunnable", ours, ref, f"window {check.window} not reached: run longer")
            )
            continue
        others = [r for r, h in holds.items() if r != PRIMARY and h is not None and h != primary]
        note = f"the {', '.join(others)} reading disagrees" if others else ""
        out.append(ClaimResult(claim, "reproduced" if primary else "refuted", ours, ref, note))
    return out
