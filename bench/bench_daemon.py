"""Daemon benchmark: where a cycle's time goes, in one run, on the unix bus and on Zenoh side by side.

    python bench/bench_daemon.py [--lockstep-s 10] [--realtime-s 20] [--rtt-cycles 3000]
                                 [--buses unix,zenoh] [--compare OTHER_TREE] [--repeat 2]
    python bench/bench_daemon.py --series 20 [--realtime-s 20] [--load 2] [--buses unix]

Prints, measured in this run:

- start-up: wall time of ``hilctl run --lockstep --duration 0.1`` beside ``python -c "import numpy,
  mujoco"`` and ``import numba`` alone, plus the controller's compile/cache-load time from the log;
- lock-step: the loop's cycle time (p50 of the records' wall-clock steps, start-up excluded) and
  x real time, beside a bare ``mj_step`` loop, with the per-section times;
- the bus: SYNC-to-feedback p50/p99 against the virtual arm in its own process, for each bus
  (``link.bus``), interleaved in rounds; the host side runs as the daemon's loop does (the
  profile's realtime settings, the loop's timer);
- realtime: a 1 kHz run of the default profile per bus, interleaved: lateness p50/p99, overruns,
  late feedback, dropped records, the natural cycle (every section's p50 summed, and the p50 of
  their sum), per-section p50/p99, the loop's wall time for its duration, how it ended.

``--probe S`` only watches S seconds for stalls (a FIFO thread pinned to each CPU and a normal one,
sleeping 1 ms at a time): per CPU, the gaps over 10 ms, how many the other CPU saw at the same time,
and each CPU's steal time (a vCPU descheduled by the VM's host).

``--series N`` runs only N consecutive realtime runs of the default profile and prints each one's
figures, the load average beside it, and how many completed without a trip; ``--load K`` keeps K
CPU-bound processes (busy Python loops) running beside them and kills them after; a run that
faulted prints its first fault and its log (kept with ``--keep DIR``).

``--compare TREE`` runs the subprocess parts with ``TREE/.venv/bin/python`` too, interleaved with
this tree's (the host's speed swings 2-3x within an hour: only ratios of neighbours mean much).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

SECTIONS = ("sync_s", "advance_s", "collect_s", "compute_s", "write_s", "record_s")
HERE = Path(__file__).resolve()


def _us(x: float) -> float:
    return round(float(x) * 1e6, 1)


def bare_mujoco_step_s(n: int = 20000) -> float:
    from hilctl_sim.plant import MujocoArm

    arm = MujocoArm()
    arm.reset(np.array([0.5, 0.5]))
    tau = np.zeros(2)
    t0 = time.perf_counter()
    for _ in range(n):
        arm.step(tau)
    return (time.perf_counter() - t0) / n


def timed(argv: list[str], ok: tuple[int, ...] = (0,)) -> tuple[float, str]:
    # run in the interpreter's tree (TREE/.venv/bin/python): ``python -m hilctl`` imports the package
    # from the working directory first, so another tree's run must not start in this one
    tree = Path(argv[0]).parents[2]
    t0 = time.perf_counter()
    out = subprocess.run(argv, capture_output=True, text=True, check=False, cwd=tree)
    wall = time.perf_counter() - t0
    if out.returncode not in ok:
        raise SystemExit(f"{argv} failed ({out.returncode}): {out.stderr[-2000:]}")
    return wall, out.stdout


def overrides(variant: str) -> list[str]:
    """A variant is a bus, optionally with profile overrides: ``unix`` or ``unix:realtime.cpu_latency_us=0``."""
    bus, *sets = variant.split(":")
    return [f"link.bus={bus}", *sets]


def run_hilctl(python: str, args: list[str], out: Path, bus: str = "unix") -> tuple[float, dict[str, Any]]:
    # a fault (exit 3, e.g. a link_loss trip on a loaded host) still reports its run
    argv = [python, "-m", "hilctl", "run", "sim-nominal", "--json", "--out", str(out)]
    for o in overrides(bus):
        argv += ["--set", o]
    wall, stdout = timed([*argv, *args], (0, 3))
    return wall, json.loads(stdout)


def sections(log: str) -> dict[str, Any]:
    """Per-section p50/p99 (us), the natural cycle and the loop's wall-clock steps from one run's records."""
    from hilctl.recorder.reader import read_log

    run = read_log(log)
    c = run.cycles
    step = np.diff(c["wall_ns"]) * 1e-9
    build = [e.get("build_s") for e in run.events if "build_s" in e]
    return {
        "cycle_p50_us": _us(np.median(step)),
        "cycle_mean_us": _us(np.mean(step)),
        # the cycle's own work, every section (the rest of the period is the timer's wait)
        "natural_p50_us": _us(np.median(sum(c[k] for k in SECTIONS))),
        "natural_p99_us": _us(np.percentile(sum(c[k] for k in SECTIONS), 99)),
        "sections_p50_us": {k[:-2]: _us(np.median(c[k])) for k in SECTIONS},
        "sections_p99_us": {k[:-2]: _us(np.percentile(c[k], 99)) for k in SECTIONS},
        "controller_build_s": build[0] if build else None,
        # first record to last, plus the last period: the loop's wall time for its duration
        "loop_wall_s": float((c["wall_ns"][-1] - c["wall_ns"][0]) * 1e-9 + np.median(step)) if len(c) > 1 else 0.0,
    }


def startup(python: str, out: Path) -> dict[str, float]:
    imports, _ = timed([python, "-c", "import numpy, mujoco"])
    numba, _ = timed([python, "-c", "import numba"])
    wall, summary = run_hilctl(python, ["--lockstep", "--duration", "0.1"], out)
    build = sections(summary["log"])["controller_build_s"]
    return {"run_0.1s_s": wall, "import_numpy_mujoco_s": imports, "import_numba_s": numba, "build_s": build}


def lockstep(python: str, duration_s: float, out: Path) -> dict[str, Any]:
    wall, summary = run_hilctl(python, ["--lockstep", "--duration", str(duration_s)], out)
    s = sections(summary["log"])
    return {**s, "wall_s": wall, "x_realtime": 1e-3 / (s["cycle_p50_us"] * 1e-6)}


def realtime(python: str, duration_s: float, out: Path, bus: str = "unix") -> dict[str, Any]:
    _, summary = run_hilctl(python, ["--duration", str(duration_s)], out, bus)
    loop = summary["loop"]
    cycles = max(summary["cycles"], 1)
    late = (summary.get("driver") or {}).get("late_feedback", 0)
    return {
        **sections(summary["log"]),
        "exit": summary["exit_reason"],
        "cycles": summary["cycles"],
        "lateness_p50_us": _us(loop["lateness_p50_s"] or 0.0),
        "lateness_p99_us": _us(loop["lateness_p99_s"] or 0.0),
        "overruns": loop["overruns"],
        "overruns_pct": 100 * loop["overruns"] / cycles,
        "late_feedback": late,
        "late_pct": 100 * late / cycles,
        "dropped": summary["records_dropped"],
        "log": summary["log"],
        "first_fault": (summary.get("faults") or [None])[0],
    }


def _load_avg() -> str:
    return "load {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def _hogs(n: int) -> list[subprocess.Popen[bytes]]:
    return [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(n)]


def _kill(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        p.kill()
        p.wait()


def _rt_line(rt: dict[str, Any], duration_s: float) -> str:
    return (
        f"{rt['exit']}, {rt['cycles']} cycles in {rt['loop_wall_s']:.2f} s "
        f"({rt['loop_wall_s'] / duration_s - 1:+.2%} of the duration), "
        f"lateness p50 {rt['lateness_p50_us']} us p99 {rt['lateness_p99_us']} us, overruns {rt['overruns']} "
        f"({rt['overruns_pct']:.2f} %), late feedback {rt['late_feedback']} ({rt['late_pct']:.2f} %), "
        f"dropped {rt['dropped']}, natural cycle p50 {rt['natural_p50_us']} us p99 {rt['natural_p99_us']} us"
    )


def series(python: str, runs: int, duration_s: float, out: Path, load: int, bus: str) -> None:
    """``runs`` consecutive realtime runs (beside ``load`` busy processes): each, then the tally."""
    hogs = _hogs(load)
    done: list[dict[str, Any]] = []
    try:
        for i in range(runs):
            rt = realtime(python, duration_s, out, bus)
            done.append(rt)
            print(f"run {i + 1}/{runs} ({bus}, {_load_avg()}): {_rt_line(rt, duration_s)}", flush=True)
            if rt["first_fault"] is not None:
                print(f"  first fault {rt['first_fault']}; log {rt['log']}", flush=True)
    finally:
        _kill(hogs)
    completed = sum(r["exit"] == "completed" for r in done)
    p99 = [r["lateness_p99_us"] for r in done]
    over = [r["overruns_pct"] for r in done]
    late = [r["late_pct"] for r in done]
    print(
        f"series on {bus}{f' beside {load} CPU-bound processes' if load else ''}: {completed}/{runs} completed; "
        f"lateness p99 median {np.median(p99):.0f} us (max {max(p99):.0f}); overruns median {np.median(over):.2f} % "
        f"(max {max(over):.2f} %); late feedback max {max(late):.2f} %; dropped {sum(r['dropped'] for r in done)}; "
        f"wall/duration max {max(r['loop_wall_s'] for r in done) / duration_s - 1:+.2%}; {_load_avg()}"
    )


# ---------------------------------------------------------------------- the bus, part run per tree


def sync_to_feedback(cycles: int, bus: str) -> dict[str, float]:
    """SYNC out to both FEEDBACK frames in, against ``python -m hilctl_sim.arm_process`` at 1 kHz, the
    host running as the daemon's loop does (its realtime settings, its timer)."""
    from hilctl.config.loader import load_profile
    from hilctl.daemon.deployment import joints_of
    from hilctl_drivers.base import DriveState
    from hilctl_drivers.can_driver import CanArmDriver
    from hilctl_drivers.link import LinkContext
    from hilctl_drivers.realtime import realtime_section
    from hilctl_sim.link import OwnProcessSimLink

    profile = load_profile("sim-nominal", overrides(bus)).profile
    with tempfile.TemporaryDirectory() as tmp:
        link = OwnProcessSimLink.open(profile, LinkContext("bench-rtt", Path(tmp)))
        try:
            driver = CanArmDriver(link.bus, joints_of(profile), feedback_timeout_s=0.0007, coalesce_commands=True)
            driver.open()
            timer, rtt, fresh, enabled = link.timer(1e-3), [], 0, 0
            with realtime_section(profile.realtime):
                # enable last, as the daemon does: the drives' watchdogs expect a command every cycle
                # from here on, and entering the realtime section (locking memory) outlasts theirs
                driver.enable()
                timer.start()
                for _ in range(cycles):
                    t0 = time.perf_counter()
                    driver.sync()
                    sample = driver.collect()
                    rtt.append(time.perf_counter() - t0)
                    fresh += int(all(sample.fresh))
                    enabled += all(s is DriveState.ENABLED for s in sample.states)
                    driver.write([0.0, 0.0])
                    timer.wait()
            driver.close()
        finally:
            link.close()
    return {
        "p50_us": _us(np.median(rtt)),
        "p99_us": _us(np.percentile(rtt, 99)),
        "fresh": fresh / cycles,
        "enabled": enabled / cycles,  # drives that fell out of ENABLED answer a different cycle
    }


def _steal_ticks() -> dict[str, int]:
    """Per-CPU steal time (USER_HZ ticks): time the VM's host ran something else on that vCPU."""
    with open("/proc/stat") as f:
        return {p[0]: int(p[8]) for p in (line.split() for line in f) if p[0][3:].isdigit()}


def probe(seconds: float) -> None:
    """How this machine stops: a thread at SCHED_FIFO 90 pinned to each CPU, and one at normal
    priority, each sleeping 1 ms at a time; a wake-up more than 10 ms after the last is a stall.
    A stall on one CPU that the other's thread does not see is that vCPU descheduled by the VM's
    host (it shows as steal time); one both see at once stops the whole machine."""
    import threading

    from hilctl_drivers.realtime import set_cpu_affinity, set_sched_fifo, set_timer_slack

    cpus = sorted(os.sched_getaffinity(0))
    gaps: dict[str, list[tuple[float, float]]] = {f"fifo cpu{c}": [] for c in cpus} | {"normal": []}
    t0 = time.monotonic()

    def watch(name: str) -> None:
        if name != "normal":
            for refused in (set_cpu_affinity([int(name[8:])]), set_sched_fifo(90)):
                if refused is not None:
                    print(f"probe {name}: {refused}")
        set_timer_slack(1)
        last = time.monotonic()
        while last < t0 + seconds:
            time.sleep(0.001)  # blocks once a millisecond: a FIFO thread that spins could freeze the host
            now = time.monotonic()
            if now - last > 0.01:
                gaps[name].append((last - t0, now - t0))
            last = now

    steal = _steal_ticks()
    threads = [threading.Thread(target=watch, args=(n,)) for n in gaps]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stolen = {cpu: n - steal.get(cpu, 0) for cpu, n in _steal_ticks().items()}
    per_cpu = [g for name, g in gaps.items() if name != "normal"]
    for name, found in gaps.items():
        sizes = [(b - a) * 1e3 for a, b in found]
        shared = sum(
            any(min(b, d) > max(a, c) for c, d in other) for a, b in found for other in per_cpu if other is not found
        )
        print(
            f"probe {name}: {len(found)} stalls over 10 ms in {seconds:g} s "
            f"(median {np.median(sizes) if sizes else 0:.0f} ms, max {max(sizes, default=0):.0f} ms), "
            f"{shared} of them seen by another CPU's thread too, "
            f"at {[round(a, 2) for a, _ in found[:12]]} s"
        )
    print(f"probe: steal time over the probe {', '.join(f'{c} {n * 10} ms' for c, n in stolen.items())}; {_load_avg()}")


def bus_part(python: str, cycles: int, bus: str) -> dict[str, Any]:
    _, out = timed([python, str(HERE), "--bus-part", str(cycles), "--buses", bus])
    result: dict[str, Any] = json.loads(out)
    return result


# ---------------------------------------------------------------------- report


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lockstep-s", type=float, default=10.0)
    ap.add_argument("--realtime-s", type=float, default=20.0)
    ap.add_argument("--rtt-cycles", type=int, default=3000)
    ap.add_argument(
        "--buses",
        default="unix,zenoh:realtime.cpu_affinity=null",  # Zenoh's runtime threads want the other CPU
        help="link.bus values to compare, interleaved (BUS[:key=value...])",
    )
    ap.add_argument("--compare", type=Path, help="another tree with its own .venv, run interleaved")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--series", type=int, default=0, help="only N consecutive realtime runs")
    ap.add_argument("--load", type=int, default=0, help="with --series: K CPU-bound processes beside the runs")
    ap.add_argument(
        "--keep", type=Path, help="with --series: write the runs' logs here (kept) instead of a temp folder"
    )
    ap.add_argument("--probe", type=float, default=0, help="only watch for stalls of each CPU for S seconds")
    ap.add_argument("--bus-part", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    buses = a.buses.split(",")
    if a.probe:
        probe(a.probe)
        return
    if a.bus_part:
        print(json.dumps(sync_to_feedback(a.bus_part, buses[0])))
        return
    if a.series:
        with tempfile.TemporaryDirectory() as tmp:
            series(sys.executable, a.series, a.realtime_s, a.keep or Path(tmp), a.load, buses[0])
        return
    trees = {"this": sys.executable}
    if a.compare is not None:
        trees["compare"] = str(a.compare / ".venv" / "bin" / "python")
    step = bare_mujoco_step_s()
    print(f"bare MuJoCo mj_step: {step * 1e6:.1f} us a step ({1e-3 / step:.0f}x real time at 1 kHz); {_load_avg()}")
    ratios: dict[str, list[float]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for rep in range(a.repeat):
            for name, py in trees.items():
                st = startup(py, out)
                ratio = st["run_0.1s_s"] / st["import_numpy_mujoco_s"]
                ratios[name].append(ratio)
                print(
                    f"[{rep}] {name} start-up: 0.1 s lock-step run {st['run_0.1s_s']:.2f} s = {ratio:.1f}x "
                    f"'import numpy, mujoco' ({st['import_numpy_mujoco_s']:.2f} s); 'import numba' "
                    f"{st['import_numba_s']:.2f} s; controller compile/cache load {st['build_s']:.2f} s"
                )
            if a.lockstep_s > 0:
                for name, py in trees.items():
                    ls = lockstep(py, a.lockstep_s, out)
                    print(
                        f"[{rep}] {name} lock-step: cycle p50 {ls['cycle_p50_us']} us (mean {ls['cycle_mean_us']}) "
                        f"= {ls['x_realtime']:.1f}x real time, {ls['cycle_p50_us'] * 1e-6 / step:.1f} mj_steps; "
                        f"whole run {ls['wall_s']:.2f} s for {a.lockstep_s:g} s; "
                        f"sections p50 us {ls['sections_p50_us']}"
                    )
            if a.rtt_cycles > 0:
                rounds = 3  # interleaved: each bus runs a third of the cycles per round
                got: dict[tuple[str, str], list[dict[str, Any]]] = {}
                for _ in range(rounds):
                    for name, py in trees.items():
                        for bus in buses:
                            got.setdefault((name, bus), []).append(bus_part(py, max(a.rtt_cycles // rounds, 1), bus))
                for (name, bus), parts in got.items():
                    print(
                        f"[{rep}] {name} bus {bus}: SYNC-to-feedback vs the arm process p50 "
                        f"{np.median([p['p50_us'] for p in parts]):.0f} us, p99 "
                        f"{np.median([p['p99_us'] for p in parts]):.0f} us (medians of {rounds} interleaved rounds: "
                        f"p50 {[p['p50_us'] for p in parts]}, p99 {[p['p99_us'] for p in parts]}; fresh "
                        f"{min(p['fresh'] for p in parts):.3f}, enabled {min(p['enabled'] for p in parts):.3f}); "
                        f"{_load_avg()}"
                    )
            if a.realtime_s > 0:
                for name, py in trees.items():
                    for bus in buses:
                        rt = realtime(py, a.realtime_s, out, bus)
                        natural = sum(rt["sections_p50_us"].values())
                        print(
                            f"[{rep}] {name} realtime {a.realtime_s:g} s at 1 kHz on {bus} ({_load_avg()}): "
                            f"{_rt_line(rt, a.realtime_s)}\n      natural cycle (sum of section p50s) "
                            f"{natural:.0f} us; sections p50 us {rt['sections_p50_us']}"
                            f"\n      sections p99 us {rt['sections_p99_us']}",
                            flush=True,
                        )
    for name, rs in ratios.items():
        # each ratio pairs a run with the import timed just before it: the median of those pairs
        print(
            f"{name} start-up over {len(rs)} runs: median {np.median(rs):.1f}x 'import numpy, mujoco' "
            f"(min {min(rs):.1f}x, max {max(rs):.1f}x)"
        )


if __name__ == "__main__":
    main()
