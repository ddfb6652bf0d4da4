"""``report.md`` of a reproduction: the claims table, both readings of every run, the figures."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hilctl.campaign.cases import Cases
from hilctl.campaign.claims import ClaimResult

READING_TEXT = {
    "sampled": "lock-step deployment through the whole stack (CAN codec, drives, host watchdogs, "
    "recorder); the torque computed at a SYNC acts one period later",
    "continuous": "closed-loop harness (sim/closed_loop.py): measurement and torque at the same "
    "instant, no CAN delay, the paper's idealised loop",
}


def fmt(v: Any) -> str:
    """A number (or a per-joint list) in 3 significant digits; '-' for none."""
    if v is None:
        return "-"
    if isinstance(v, list):
        return " / ".join(fmt(x) for x in v)
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, float)):
        return f"{v:.3g}"
    return str(v)


def _row(cells: Sequence[str]) -> str:
    """A markdown table row; a "|" inside a cell (||W||, |e|) is escaped."""
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def _check_text(r: ClaimResult) -> str:
    c = r.claim.check
    if c is None:
        return "-"
    ref = c.versus if c.versus is not None else fmt(c.bound)
    return f"{c.metric} [{c.window}] {c.relation} {ref}"


def claims_table(results: Sequence[ClaimResult], readings: Sequence[str]) -> list[str]:
    head = ["claim", "source", "check", *(f"ours ({r})" for r in readings), "verdict", "note"]
    lines = [_row(head), "|" + "---|" * len(head)]
    for r in results:
        ours = []
        for reading in readings:
            o, ref = r.ours.get(reading), r.reference.get(reading)
            versus = r.claim.check is not None and r.claim.check.versus is not None
            ours.append(fmt(o) + (f" vs {fmt(ref)}" if versus and o is not None else ""))
        verdict = f"**{r.verdict}**"
        row = [r.claim.claim, r.claim.source, _check_text(r), *ours, verdict, r.note]
        lines.append(_row(row))
    return lines


def _runs_table(cases: Cases, metrics: dict[str, Any], readings: Sequence[str]) -> list[str]:
    head = ["case / run", "reading", "end", "steady RMS e (rad)", "max abs e (rad)", "max abs tau cmd (Nm)"]
    lines = [_row(head), "|" + "---|" * len(head)]
    for key in cases.run_keys():
        for reading in readings:
            s = metrics[key][reading]["summary"]
            end = "finished" if s.get("exit_code") == 0 else str(s.get("exit_reason"))
            row = [key, reading, end, fmt(s.get("steady_rmse_rad")), fmt(s.get("max_abs_error_rad"))]
            row.append(fmt(s.get("max_abs_torque_nm")))
            lines.append(_row(row))
    return lines


def write_report(
    path: Path,
    duration_s: float,
    cases: Cases,
    metrics: dict[str, Any],
    results: Sequence[ClaimResult],
    figures: Sequence[tuple[Path, str]],
    readings: Sequence[str],
) -> Path:
    counts = {v: sum(r.verdict == v for r in results) for v in ("reproduced", "refuted", "not rerunnable")}
    lines = [
        "# Reproducing the paper",
        "",
        f"`hilctl reproduce --duration {duration_s:g}`: every case of the paper, every controller the paper "
        "compares there, in two readings. Verdicts are the sampled reading's. "
        + ", ".join(f"{n} {v}" for v, n in counts.items())
        + ".",
        "",
        *(f"- **{r}**: {READING_TEXT[r]}." for r in readings),
        "",
        "## The paper's claims",
        "",
        *claims_table(results, readings),
        "",
        "## Runs in both readings",
        "",
        "Per joint `j1 / j2`; steady = after 2 s. Windowed metrics (0-0.5, 0.5-2, 2-10, 10-15, 15-30 s) "
        "are in `metrics.json`.",
        "",
        *_runs_table(cases, metrics, readings),
        "",
        "## Figures",
        "",
        *(f"- `{p.name}`: {what}" for p, what in figures),
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
