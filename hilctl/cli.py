"""``hilctl``: the command line (a contract: see README "CLI").

Each command loads what it needs, calls one plain function and cleans up in ``finally``.
Exit codes: see ``hilctl.exit_codes``.
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from hilctl.analysis import commands as log_tools
from hilctl.campaign.log_modes import LOG_HELP, LOG_MODES
from hilctl.cli_support import (
    MissingExtra,
    SuggestingParser,
    err,
    import_error_hint,
    missing_extra,
    print_json,
    subparsers,
)
from hilctl.exceptions import (
    CampaignError,
    DeploymentError,
    DeploymentIdError,
    ProfileError,
    RecorderError,
    StatusFileError,
    UnknownDeploymentError,
)
from hilctl.exit_codes import EXIT_ERROR, EXIT_INPUT, EXIT_OK, help_text

DEFAULT_PROFILE = "sim-nominal"
#: commands that hand their arguments, unparsed, to a module's own parser (its --help too)
PASSTHROUGH = ("sim-arm", "gateway")
#: ``--live`` with no address: loopback only, Foxglove's usual port
DEFAULT_LIVE = ("127.0.0.1", 8765)


_print_json, _err = print_json, err


def _add_set_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override one profile field (YAML value); repeatable",
    )


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, metavar="S", help="run length in seconds (overrides the profile)")
    p.add_argument("--lockstep", action="store_true", help="simulated time, virtual arm in-process")
    p.add_argument("--out", type=Path, metavar="DIR", help="folder for the MCAP log (default: the profile's, logs/)")
    _add_set_option(p)
    p.add_argument("--json", action="store_true", help="print only the summary as one JSON object")
    p.add_argument(
        "--live",
        nargs="?",
        const=DEFAULT_LIVE,
        type=_live_address,
        metavar="HOST:PORT",
        help="serve a Foxglove WebSocket live view from the recorder process (default 127.0.0.1:8765)",
    )


def _parser() -> argparse.ArgumentParser:
    parser = SuggestingParser(
        prog="hilctl",
        description=__doc__.splitlines()[0] if __doc__ else None,
        epilog=help_text(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"hilctl {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a deployment in the foreground and print its summary")
    p.add_argument("profile", nargs="?", default=DEFAULT_PROFILE, help="shipped profile name or YAML path")
    _add_run_options(p)
    p.add_argument("--id", help=argparse.SUPPRESS)

    p = sub.add_parser("start", help="start a deployment in the background; prints its id")
    p.add_argument("profile", help="shipped profile name or YAML path")
    _add_run_options(p)

    p = sub.add_parser("status", help="list deployments (or one)")
    p.add_argument("id", nargs="?", help="one deployment id (default: all)")
    p.add_argument("--json", action="store_true", help="print the status as JSON")

    p = sub.add_parser("stop", help="stop a background deployment cleanly and finalise its log")
    p.add_argument("id", nargs="?", help="the deployment id `start` printed")
    p.add_argument("--all", action="store_true", help="stop every running deployment")
    p.add_argument("--timeout", type=float, default=30.0, help=argparse.SUPPRESS)

    p = sub.add_parser("validate", help="check profiles: schema, paper gain conditions, torque and bus budgets")
    p.add_argument("profiles", nargs="+", help="shipped profile names or YAML paths")
    _add_set_option(p)
    p.add_argument("--json", action="store_true", help="print the reports as JSON (one object, or a list)")

    p = sub.add_parser("analyze", help="summarise an MCAP log (and plot it)")
    p.add_argument("log", type=Path, help="the run's .mcap file (any segment of a rotated run)")
    p.add_argument("--json", action="store_true", help="print only the summary as one JSON object")
    p.add_argument("--plots", type=Path, metavar="DIR", help="also write the figures as PNG here (extra 'plot')")
    p.add_argument("--settle", type=float, default=2.0, metavar="S", help="steady-state metrics after S s (2)")

    sub.add_parser("profiles", help="list shipped profiles")

    log_tools.add_parsers(sub)

    p = sub.add_parser("export", help="write a log as a table (csv, parquet) or its CAN frames (candump, asc, blf)")
    p.add_argument("log", type=Path, help="the run's .mcap file")
    p.add_argument("--format", required=True, choices=["csv", "parquet", "candump", "asc", "blf"], help="output format")
    p.add_argument("--out", type=Path, metavar="PATH", help="output file (default: the log's path, new suffix)")
    p.add_argument(
        "--topics",
        nargs="+",
        metavar="TOPIC",
        help="tables: /hil/cycle (default) or /rosout; CAN: /hil/can and/or /hil/can_fd",
    )

    p = sub.add_parser("reproduce", help="rerun every paper case: metrics.json, figures, report.md of its claims")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("logs/reproduce"),
        metavar="DIR",
        help="folder for the runs' logs, metrics.json, the figures and report.md",
    )
    p.add_argument("--duration", type=float, default=30.0, metavar="S", help="simulated seconds per run")
    p.add_argument("--jobs", type=int, metavar="N", help="worker processes (default: the CPUs available)")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="override every run (repeatable)")
    p.add_argument("--seeds", type=int, default=1, metavar="N", help="seeds of noisy runs: mean and 95 %% interval")
    p.add_argument("--log", choices=LOG_MODES, default="none", help=LOG_HELP + " (default: none)")
    p.add_argument("--json", action="store_true", help="print the claims and file paths as one JSON object")

    p = sub.add_parser("sweep", help="run a campaign over profile fields and seeds: results table, maps, gain search")
    p.add_argument(
        "spec", type=Path, metavar="SWEEP.yaml", help="the campaign: base profile, axes, seeds (docs/sweeps.md)"
    )
    p.add_argument("--jobs", type=int, metavar="N", help="local worker processes (default: the CPUs available)")
    p.add_argument(
        "--cluster", metavar="ADDRESS|local", help="a Dask scheduler address, or 'local' for a loopback cluster"
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="output folder (default: logs/sweeps/NAME)")
    p.add_argument("--log", choices=LOG_MODES, default="full", help=LOG_HELP)
    p.add_argument("--json", action="store_true", help="print the outcome and file paths as one JSON object")

    # these two parse their own options (``hilctl sim-arm --help``): see ``main``
    sub.add_parser("sim-arm", add_help=False, help="run the virtual arm as its own process on the Zenoh bus")
    sub.add_parser("gateway", add_help=False, help="bridge a local python-can bus to the Zenoh bus")

    p = sub.add_parser("completion", help='print a shell completion script: eval "$(hilctl completion bash)"')
    p.add_argument("shell", choices=["bash", "zsh", "tcsh"], help="the shell to complete for")
    return parser


def _version() -> str:
    from hilctl import __version__

    return __version__


def _overrides(a: argparse.Namespace) -> list[str]:
    """The run options as ``--set`` overrides, so the log's resolved profile says what really ran."""
    from hilctl.config.profile import LOCKSTEP_OVERRIDES

    extra: list[str] = list(LOCKSTEP_OVERRIDES) if a.lockstep else []
    if a.duration is not None:
        extra.append(f"deployment.duration_s={a.duration!r}")
    if a.out is not None:
        extra.append(f"recorder.out_dir={a.out}")
    if a.live is not None:
        host, port = a.live
        extra += ["recorder.live.enabled=true", f"recorder.live.host={host}", f"recorder.live.port={port}"]
    return [*a.overrides, *extra]


def _live_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` -> (host, port). A bare word is refused: ``run --live sim-pid``
    would otherwise take the profile for a host name."""
    host, _, port = text.rpartition(":")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT or PORT (put the profile before --live)")
    return host.strip("[]") or DEFAULT_LIVE[0], int(port)


def _checked_profile(a: argparse.Namespace) -> tuple[Any, list[str]]:
    """Load and validate as ``validate`` does: errors refuse the run (exit 1, field named); warnings
    are printed to stderr."""
    from hilctl.cli_support import by_design, needs_sim_extra
    from hilctl.config.validate import check_profile

    overrides = _overrides(a)
    if a.lockstep:  # the link section --lockstep replaces is checked too: a broken profile stays broken
        from hilctl.config.loader import load_profile
        from hilctl.config.profile import LOCKSTEP_OVERRIDES

        load_profile(a.profile, tuple(o for o in overrides if o not in LOCKSTEP_OVERRIDES))
    loaded, report = check_profile(a.profile, tuple(overrides))
    if needs_sim_extra(loaded):
        raise MissingExtra
    known = by_design(loaded)
    for issue in report.warnings:
        if (issue.path, issue.message) not in known:
            _err(f"warning: {issue.path}: {issue.message}")
    if known:
        _err(f"note: {len(known)} warning(s) hold for '{loaded.name}' by design: `hilctl validate {loaded.name}`")
    return loaded, overrides


def cmd_run(a: argparse.Namespace) -> int:
    from hilctl.daemon.console import Console
    from hilctl.daemon.deployment import RunOptions, run_deployment

    if a.live is not None and missing_extra("foxglove", "--live"):
        return EXIT_INPUT
    loaded, _ = _checked_profile(a)
    console = Console(quiet=a.json)
    outcome = run_deployment(loaded, RunOptions(deployment_id=a.id), progress=console.progress)
    if a.json:
        _print_json(outcome.summary)
    else:
        console.summary(outcome.summary)
    return outcome.exit_code


def cmd_start(a: argparse.Namespace) -> int:
    from hilctl.daemon import registry

    loaded, overrides = _checked_profile(a)  # a bad profile fails here, in the foreground
    dep_id = registry.new_deployment_id(loaded.name)
    argv = [sys.executable, "-m", "hilctl", "run", str(loaded.source_path), "--id", dep_id, "--json"]
    for override in overrides:
        argv += ["--set", override]
    with os.fdopen(registry.open_output(dep_id), "wb") as out:
        proc = subprocess.Popen(
            argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True
        )
    # the child may already have written "running" (or more): never overwrite it
    registry.create_status(
        registry.DeploymentStatus(id=dep_id, profile=loaded.name, state="starting", pid=proc.pid, log="")
    )
    print(dep_id)
    return EXIT_OK


def cmd_status(a: argparse.Namespace) -> int:
    from dataclasses import asdict

    from hilctl.daemon import registry

    if a.id:
        statuses = [registry.read_status(a.id)]
    else:
        statuses, skipped = registry.scan_statuses()
        for warning in skipped:
            _err(f"warning: {warning}")
    if a.json:
        _print_json([asdict(s) for s in statuses] if not a.id else asdict(statuses[0]))
        return EXIT_OK
    if not statuses:
        print("no deployments")
    for s in statuses:
        print(f"{s.id}  {s.state:<9} pid {s.pid:<7} cycles {s.cycles:<8} {s.log}")
    return EXIT_OK


def cmd_stop(a: argparse.Namespace) -> int:
    from hilctl.daemon import registry

    if a.all == bool(a.id):
        _err("give one deployment id or --all")
        return EXIT_INPUT
    if a.all:
        listed, skipped = registry.scan_statuses()
        for warning in skipped:
            _err(f"warning: {warning}")
        targets = [s for s in listed if s.alive()]
    else:
        targets = [registry.read_status(a.id)]
    signalled = []
    for s in targets:  # only a pid verified as the deployment's own process is signalled
        if s.terminate():
            signalled.append(s)
        else:
            print(f"{s.id} is not running ({s.state})")
    targets = signalled
    deadline = time.monotonic() + a.timeout
    for s in targets:
        while registry.read_status(s.id).alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        final = registry.read_status(s.id)
        if final.alive():
            raise DeploymentError(f"{s.id} did not stop within {a.timeout:g} s (pid {s.pid})")
        print(f"{s.id} {final.state} ({final.cycles} cycles, log {final.log})")
    return EXIT_OK


def cmd_validate(a: argparse.Namespace) -> int:
    from hilctl.config.loader import load_profile
    from hilctl.config.validate import validate
    from hilctl.daemon.console import Console

    results: list[dict[str, Any]] = []
    status = EXIT_OK
    for name in a.profiles:
        try:
            report = validate(load_profile(name, a.overrides))
        except ProfileError as exc:
            errors = [{"level": "error", "path": "", "message": line} for line in str(exc).splitlines()]
            results.append(
                {"profile": name, "source": name, "valid": False, "errors": errors, "warnings": [], "margins": []}
            )
            if not a.json:
                _err(str(exc))
            status = EXIT_INPUT
            continue
        results.append({"profile": name, **report.to_dict()})
        if report.errors:
            status = EXIT_INPUT
        if not a.json:
            Console().validation(name, report)
    if a.json:
        _print_json(results if len(results) > 1 else results[0])
    return status


def cmd_analyze(a: argparse.Namespace) -> int:
    from hilctl.analysis.summary import summarize
    from hilctl.analysis.truth import with_truth
    from hilctl.daemon.console import Console
    from hilctl.recorder.reader import read_log

    if a.plots is not None and missing_extra("matplotlib", "--plots"):
        return EXIT_INPUT
    log = with_truth(read_log(a.log))
    summary = summarize(log, settle_s=a.settle)
    if a.plots is not None:
        from hilctl.analysis.plots import write_plots

        summary["plots"] = [str(p) for p in write_plots(log, a.plots)]
    if a.json:
        _print_json(summary)
    else:
        Console().summary(summary)
    return EXIT_OK


def cmd_export(a: argparse.Namespace) -> int:
    from hilctl.analysis.export import export
    from hilctl.exceptions import ExportError

    try:
        print(export(a.log, a.format, out=a.out, topics=a.topics))
    except ExportError as exc:
        _err(str(exc))
        return EXIT_INPUT
    return EXIT_OK


def cmd_profiles(a: argparse.Namespace) -> int:
    from hilctl.config.loader import list_profiles

    for name, description in list_profiles():
        print(f"{name:<22} {description}")
    return EXIT_OK


def cmd_reproduce(a: argparse.Namespace) -> int:
    if missing_extra("mujoco", "reproduce") or missing_extra("matplotlib", "reproduce"):
        return EXIT_INPUT
    from hilctl.campaign.cases import load_cases
    from hilctl.campaign.progress import progress_bar
    from hilctl.campaign.report import claims_table
    from hilctl.campaign.reproduce import READINGS, reproduce

    cases = load_cases()
    total = sum(len(cases.readings_of(k, READINGS)) for k in cases.run_keys())
    with progress_bar(total, "reproduce", enabled=not a.json) as advance:
        result = reproduce(a.out, a.duration, a.jobs, advance, a.set, a.seeds, a.log)
    if a.json:
        _print_json(result.to_dict())
    else:
        print("\n".join(claims_table(result.claims, READINGS)))
        print(f"\nreport: {result.report}")
    return EXIT_OK


def cmd_sweep(a: argparse.Namespace) -> int:
    if missing_extra("mujoco", "sweep") or missing_extra("pyarrow", "sweep"):
        return EXIT_INPUT
    from contextlib import ExitStack

    from hilctl.campaign.progress import progress_bar
    from hilctl.campaign.sweep import run_sweep
    from hilctl.campaign.sweep_spec import load_spec

    spec = load_spec(a.spec)
    out = a.out or Path("logs/sweeps") / spec.name
    with ExitStack() as stack:
        advance: list[Any] = []

        def on_plan(todo: int) -> None:
            advance.append(stack.enter_context(progress_bar(todo, f"sweep {spec.name}", enabled=not a.json)))

        result = run_sweep(spec, out, a.jobs, a.cluster, on_result=lambda r: advance[0](r), on_plan=on_plan, log=a.log)
    if a.json:
        _print_json(result.to_dict())
    else:
        print(f"{len(result.rows)} points: {result.ran} ran, {result.reused} already done, {result.skipped} skipped")
        for path in result.files.values():
            print(path)
    return EXIT_OK


def cmd_sim_arm(a: argparse.Namespace) -> int:
    from hilctl_sim import arm_process

    return int(arm_process.main(a.args) or 0)


def cmd_gateway(a: argparse.Namespace) -> int:
    from hilctl_drivers import gateway

    return int(gateway.main(a.args) or 0)


def cmd_completion(a: argparse.Namespace) -> int:
    import shtab

    from hilctl.cli_support import tag_completions
    from hilctl.config.loader import shipped_names

    parser = _parser()
    preamble = tag_completions(parser, shipped_names())
    sys.stdout.write(shtab.complete(parser, shell=a.shell, preamble=preamble))  # type: ignore[arg-type]
    return EXIT_OK


COMMANDS = {
    "run": cmd_run,
    "start": cmd_start,
    "status": cmd_status,
    "stop": cmd_stop,
    "validate": cmd_validate,
    "analyze": cmd_analyze,
    "export": cmd_export,
    "profiles": cmd_profiles,
    "reproduce": cmd_reproduce,
    "sweep": cmd_sweep,
    "sim-arm": cmd_sim_arm,
    "gateway": cmd_gateway,
    "completion": cmd_completion,
    **log_tools.COMMANDS,
}


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    a, rest = parser.parse_known_args(argv)
    if a.command in PASSTHROUGH:
        a.args = rest
    elif rest:
        subparsers(parser)[a.command].error(f"unrecognized arguments: {' '.join(rest)}")
    try:
        return COMMANDS[a.command](a)
    except ProfileError as exc:
        _err(str(exc))
        return EXIT_INPUT
    except MissingExtra:
        return EXIT_INPUT
    except ImportError as exc:  # an extra missing deeper down (a link backend, a figure)
        hint = import_error_hint(exc, f"hilctl {a.command}")
        _err(f"{type(exc).__name__}: {exc}" + (f"\n{hint}" if hint else ""))
        return EXIT_INPUT if hint else EXIT_ERROR
    except (RecorderError, FileNotFoundError, IsADirectoryError) as exc:
        _err(str(exc))
        return EXIT_INPUT if a.command in log_tools.LOG_COMMANDS else EXIT_ERROR
    except (DeploymentIdError, UnknownDeploymentError, StatusFileError, CampaignError) as exc:
        _err(str(exc))
        return EXIT_INPUT
    except DeploymentError as exc:
        _err(str(exc))
        return EXIT_ERROR
    except KeyboardInterrupt as exc:
        if str(exc):
            _err(str(exc))
        return 130
    except Exception as exc:
        _err(f"{type(exc).__name__}: {exc}")
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())


def console() -> NoReturn:
    """The ``hilctl`` command: ``main``, then exit without a last garbage collection.

    Python's shutdown collects every generation before it frees the modules: about 0.45 s after a
    run here (numba, mujoco, pydantic). Freezing the heap leaves that memory to the OS, which
    reclaims it at exit anyway; in-process callers of ``main`` (tests) keep the normal collector.
    """
    code = main()
    gc.freeze()
    sys.exit(code)
