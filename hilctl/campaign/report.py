"""``report.md`` of a reproduction: the claims table, both readings of every run, the figures."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hilctl.campaign.cases import Cases
from hilctl.campaign.claims import ClaimResult

READING_TEXT = {
    "sampled": "lock-step deployment through the whole stack (CAN codec, drives, host watchdogs, "
    "recorder); the torque computed at a SYNC acts one period later; its error is the true one",
    "zoh": "zero-order hold: the closed-loop harness (hilctl_sim/closed_loop.py) at the profile's rate; "
    "measure, compute, hold the torque over the sample, no CAN delay",
    "continuous": "the paper's loop: controller evaluated inside the plant's ODE at every RK4 stage "
    "(hilctl_sim/continuous.py, 0.5 ms; halving it moves no metric by 1 %); matches an independent "
    "reference of the paper's equations (tests/sim/paper_reference.py) in every window",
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


def _number(
    r: ClaimResult,
    reading: str,
    ours: dict[str, Any],
    ref: dict[str, Any],
    ci: dict[str, Any],
    invalid: tuple[str, ...] = (),
) -> str:
    o = ours.get(reading)
    versus = r.claim.check is not None and r.claim.check.versus is not None
    text = fmt(o)
    if (interval := ci.get(reading)) and interval[1] > interval[0]:
        text += f" [{fmt(interval[0])}, {fmt(interval[1])}]"
    if versus and o is not None:
        text += f" vs {fmt(ref.get(reading))}"
    if reading in invalid:
        text += " (INVALID)"
    return text


def _verdicts(r: ClaimResult) -> str:
    """The verdict under the default convention, and under each other one the claim lists."""
    out = f"**{r.verdict}**"
    for name, j in r.conventions.items():
        out += f"; {name}: **{j.verdict}**"
    return out


def claims_table(results: Sequence[ClaimResult], readings: Sequence[str]) -> list[str]:
    head = ["claim", "source", "check", "rests on", *(f"ours ({r})" for r in readings), "ratio", "verdict", "note"]
    lines = [_row(head), "|" + "---|" * len(head)]
    for r in results:
        ours = [_number(r, reading, r.ours, r.reference, r.ci95, r.invalid) for reading in readings]
        notes = [r.note] if r.note else []
        for name, j in r.conventions.items():
            numbers = ", ".join(
                f"{k} {_number(r, k, j.ours, j.reference, j.ci95)}" for k in readings if j.ours.get(k) is not None
            )
            notes.append(f"{name}: {numbers}" + (f" ({j.note})" if j.note and j.note != r.note else ""))
        ratio = f"{r.ratio:.2g}x" if r.ratio is not None else ""
        row = [r.claim.claim, r.claim.source, _check_text(r), r.reading or "-", *ours, ratio, _verdicts(r)]
        lines.append(_row([*row, "; ".join(notes)]))
    return lines


def _runs_table(cases: Cases, metrics: dict[str, Any], readings: Sequence[str]) -> list[str]:
    head = ["case / run", "reading", "end", "steady RMS e (rad)", "max abs e (rad)", "max abs tau cmd (Nm)"]
    lines = [_row(head), "|" + "---|" * len(head)]
    for key in cases.run_keys():
        for reading in readings:
            if reading not in metrics[key]:
                continue
            s = metrics[key][reading]["summary"]
            end = "finished" if s.get("exit_code") == 0 else str(s.get("exit_reason"))
            if s.get("measurement_valid") is False:
                end = f"INVALID measurement: {s.get('measurement_invalid_reason')}"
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
    seeds: int = 1,
) -> Path:
    kinds = ("reproduced", "refuted", "ill-posed", "invalid", "n/a", "not rerunnable")
    counts = {v: sum(r.verdict == v for r in results) for v in kinds}
    spread = f" Over {seeds} seeds: numbers the noise touches are means, with their 95 % interval." if seeds > 1 else ""
    lines = [
        "# Reproducing the paper",
        "",
        f"`hilctl reproduce --duration {duration_s:g}`: every case of the paper, every controller the paper "
        "compares there, in three readings. Each verdict rests on the reading its row names; the ratio column "
        "gives the largest over the smallest reading's number where it exceeds 1.5. A claim judged under a "
        "convention the paper leaves open shows each verdict. "
        + ", ".join(f"{n} {v}" for v, n in counts.items() if n)
        + "."
        + spread,
        "",
        *(f"- **{r}**: {READING_TEXT[r]}." for r in readings),
        "",
        "## The paper's claims",
        "",
        *claims_table(results, readings),
        "",
        "## Runs in every reading",
        "",
        "Per joint `j1 / j2`; steady = after 2 s. Windowed metrics (0-0.5, 0.5-2, 2-10, 10-15, 15-30 s) "
        "are in `metrics.json`. A run whose measurement was invalid (a sensor out of range) says so; every "
        "claim resting on it is marked invalid.",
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
