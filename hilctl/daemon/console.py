"""What a person sees on ``run`` and ``analyze``: a live progress line and a summary table.

Everything goes to stderr except the summary, so ``--json`` keeps stdout to one JSON object.
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Any

from rich.console import Console as RichConsole
from rich.table import Table

if TYPE_CHECKING:
    from hilctl.config.validate import ValidationReport


class Console:
    """Progress at most 4 times a second, only when stderr is a terminal and not quiet."""

    def __init__(self, quiet: bool = False) -> None:
        self._err = RichConsole(stderr=True)
        self._out = RichConsole()
        self._live = not quiet and sys.stderr.isatty()
        self._next = 0.0

    def progress(self, cycles: int, t_s: float, duration_s: float, worst_error_rad: float) -> None:
        if not self._live or (now := time.monotonic()) < self._next:
            return
        self._next = now + 0.25
        self._err.print(
            f"[bold]{t_s:7.2f}[/] / {duration_s:.1f} s  cycles {cycles:>8}  |e|max {worst_error_rad:.2e} rad",
            end="\r",
            highlight=False,
        )

    def summary(self, s: dict[str, Any]) -> None:
        if self._live:
            self._err.print()
        table = Table(title=f"hilctl run summary: {s.get('log', '')}", show_header=True)
        table.add_column("quantity")
        for name in s.get("joints", []):
            table.add_column(str(name), justify="right")

        def row(label: str, values: list[Any] | None, fmt: str = "{:.3e}") -> None:
            if values is not None:
                table.add_row(label, *(("-" if v is None else fmt.format(v)) for v in values))

        row("RMS error (rad)", s.get("rmse_rad"))
        row(f"steady RMS error, after {s.get('settle_s', 2)} s (rad)", s.get("steady_rmse_rad"))
        row("max |error| (rad)", s.get("max_abs_error_rad"))
        row("max |tau| commanded (Nm)", s.get("max_abs_torque_nm"), "{:.2f}")
        row("max |tau| applied (Nm)", s.get("max_abs_applied_torque_nm"), "{:.2f}")
        self._out.print(table)
        self._out.print(_pairs("run", _run_rows(s)))
        fired = {k: v for k, v in s.get("watchdog", {}).items() if v}
        if fired:
            self._out.print(_pairs("watchdog: cycles fired", [(k, str(v)) for k, v in fired.items()]))
        for fault in s.get("faults", []):
            self._out.print(f"[red]fault[/]: {fault}", highlight=False)

    def validation(self, name: str, report: ValidationReport) -> None:
        """One profile's report: verdict, its issues and every checked margin, as tables."""
        verdict = "[green]valid[/]" if report.ok else "[red]INVALID[/]"
        self._out.print(f"[bold]{name}[/] ({report.source}): {verdict}", highlight=False)
        issues = report.errors + report.warnings
        if issues:
            table = Table("level", "field", "problem", title="issues", title_justify="left")
            for issue in issues:
                style = "red" if issue.level == "error" else "yellow"
                table.add_row(f"[{style}]{issue.level}[/]", issue.path, issue.message)
            self._out.print(table)
        if report.margins:
            table = Table("check", "value", "", "bound", "margin", "", title="margins", title_justify="left")
            for m in report.margins:
                mark = "[green]ok[/]" if m.ok else ("[red]FAIL[/]" if m.level == "error" else "[yellow]warn[/]")
                table.add_row(m.name, f"{m.value:.4g}", m.relation, f"{m.bound:.4g}", f"{m.margin:+.4g}", mark)
            self._out.print(table)


def _run_rows(s: dict[str, Any]) -> list[tuple[str, str]]:
    loop = s.get("loop", {})
    rows = [
        ("cycles", str(s.get("cycles"))),
        ("duration", f"{s.get('duration_s', 0):.2f} s"),
        ("rate", f"{s.get('rate_hz')} Hz"),
        ("torque limit", f"{s.get('torque_limit_nm')} Nm"),
        (
            "lateness p50 / p99 / max",
            " / ".join(_us(loop.get(f"lateness_{q}_s")) for q in ("p50", "p99", "max")),
        ),
        ("overruns", str(loop.get("overruns"))),
        ("records dropped", str(s.get("records_dropped"))),
        ("recovered", str(s.get("recovered"))),
    ]
    if not any(s.get("watchdog", {}).values()):
        rows.append(("watchdog", "quiet"))
    if s.get("exit_reason"):
        rows.append(("exit", str(s["exit_reason"])))
    return rows


def _pairs(title: str, rows: list[tuple[str, str]]) -> Table:
    table = Table(title=title, title_justify="left", show_header=False, min_width=len(title) + 4)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key, value in rows:
        table.add_row(key, value)
    return table


def _us(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e6:.0f} us"
