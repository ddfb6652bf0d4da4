"""The CLI's log tools: ``info``, ``compare`` and ``identify`` (parsers and command functions).

``hilctl.cli`` adds these parsers and dispatches to these functions; heavy imports wait until a
command runs, so ``hilctl --help`` and completion stay fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hilctl.cli_support import err as _err
from hilctl.cli_support import missing_extra
from hilctl.cli_support import print_json as _print_json
from hilctl.exit_codes import EXIT_INPUT, EXIT_OK

#: the commands that read logs: a missing or unreadable log is bad input (exit 1)
LOG_COMMANDS = ("analyze", "export", "info", "compare", "identify")


def add_parsers(sub: Any) -> None:
    """Add ``info``, ``compare`` and ``identify`` to the CLI's sub-parsers."""
    p = sub.add_parser("info", help="what a log holds, like `ros2 bag info` (summary section only: fast)")
    p.add_argument("log", type=Path, help="the run's .mcap file (any segment of a rotated run)")
    p.add_argument("--json", action="store_true", help="print the info as one JSON object")

    p = sub.add_parser("compare", help="runs side by side: summary metrics, ratios to the first, profile diff")
    p.add_argument(
        "logs", type=Path, nargs="+", metavar="LOG", help="the runs' .mcap files; the first is the reference"
    )
    p.add_argument("--plots", type=Path, metavar="DIR", help="also write overlay figures here (extra 'plot')")
    p.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    p.add_argument("--window", metavar="A:B", help="compare seconds A to B of each run (either side may be empty)")
    p.add_argument("--settle", type=float, default=2.0, metavar="S", help="steady-state metrics after S s (2)")

    p = sub.add_parser("identify", help="the arm's model parameters from a run, with 95 %% intervals")
    p.add_argument("log", type=Path, help="the run's .mcap file")
    p.add_argument("--out", type=Path, metavar="FILE", help="write the identified arm.model section as YAML")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument(
        "--estimate-lengths",
        action="store_true",
        help="estimate the link lengths too (default: the log's arm.model lengths are known)",
    )
    p.add_argument(
        "--window", metavar="A:B", help="fit on seconds A to B of the run (default 1: after the start-up transient)"
    )
    p.add_argument(
        "--filter-window", type=float, default=0.25, metavar="S", help="Savitzky-Golay window in seconds (0.25)"
    )


def cmd_info(a: argparse.Namespace) -> int:
    from hilctl.analysis.info import format_info, log_info

    info = log_info(a.log)
    if a.json:
        _print_json(info)
    else:
        print("\n".join(format_info(info)))
    return EXIT_OK


def cmd_compare(a: argparse.Namespace) -> int:
    from hilctl.analysis.compare import compare, format_compare, parse_window

    if a.plots is not None and missing_extra("matplotlib", "--plots"):
        return EXIT_INPUT
    try:
        window = parse_window(a.window) if a.window else None
        result = compare(a.logs, window=window, settle_s=a.settle, plots=a.plots)
    except ValueError as exc:
        _err(str(exc))
        return EXIT_INPUT
    if a.json:
        _print_json(result)
    else:
        print("\n".join(format_compare(result)))
    return EXIT_OK


def cmd_identify(a: argparse.Namespace) -> int:
    from hilctl.analysis.compare import parse_window
    from hilctl.analysis.identify import format_report, identify, model_yaml
    from hilctl.recorder.reader import read_log

    try:
        span = parse_window(a.window) if a.window else None
        report = identify(read_log(a.log), window_s=a.filter_window, estimate_lengths=a.estimate_lengths, span=span)
    except ValueError as exc:
        _err(str(exc))
        return EXIT_INPUT
    if a.out is not None:
        a.out.write_text(model_yaml(report))
        report["out"] = str(a.out)
    if a.json:
        _print_json(report)
    else:
        print("\n".join(format_report(report)))
        if a.out is not None:
            print(f"arm.model written to {a.out}")
    for warning in report["warnings"]:
        _err(f"warning: {warning}")
    return EXIT_OK


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "info": cmd_info,
    "compare": cmd_compare,
    "identify": cmd_identify,
}
