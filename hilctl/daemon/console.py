"""What a person sees on ``run`` and ``analyze``: a live progress line and a summary table.

Everything goes to stderr except the summary, so ``--json`` keeps stdout to one JSON object.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from rich.console import Console as RichConsole
from rich.table import Table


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
        loop = s.get("loop", {})
        fired = {k: v for k, v in s.get("watchdog", {}).items() if v}
        lines = [
            f"cycles {s.get('cycles')}  duration {s.get('duration_s', 0):.2f} s  rate {s.get('rate_hz')} Hz  "
            f"torque limit {s.get('torque_limit_nm')} Nm",
            f"lateness p50 {_us(loop.get('lateness_p50_s'))}  p99 {_us(loop.get('lateness_p99_s'))}  "
            f"max {_us(loop.get('lateness_max_s'))}  overruns {loop.get('overruns')}",
            f"records dropped {s.get('records_dropped')}  recovered {s.get('recovered')}  watchdog {fired or 'quiet'}",
        ]
        if s.get("exit_reason"):
            lines.append(f"exit: {s['exit_reason']}")
        for fault in s.get("faults", []):
            lines.append(f"[red]fault[/]: {fault}")
        for line in lines:
            self._out.print(line, highlight=False)


def _us(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e6:.0f} us"
