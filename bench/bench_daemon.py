"""Daemon benchmark: where a cycle's time goes, in one run.

    python bench/bench_daemon.py [--lockstep-s 10] [--realtime-s 20] [--rtt-cycles 3000]
                                 [--compare OTHER_TREE] [--repeat 2]
    python bench/bench_daemon.py --series 20 [--realtime-s 20] [--load]

Prints, measured in this run:

- start-up: wall time of ``hilctl run --lockstep --duration 0.1`` beside ``python -c "import numpy,
  mujoco"`` and ``import numba`` alone, plus the controller's compile/cache-load time from the log;
- lock-step: the loop's cycle time (p50 of the records' wall-clock steps, start-up excluded) and
  x real time, beside a bare ``mj_step`` loop, with the per-section times;
- the bus: SYNC-to-feedback p50/p99 against the virtual arm in its own process, and a Zenoh round
  trip with a partner that answers at once (``--echo-partner``, a process of this script);
- realtime: a 1 kHz run of the default profile; per-section p50/p99 from the records' ``*_s``
  fields, lateness p50/p99, overruns, dropped records, how it ended.

``--series N`` runs only N consecutive realtime runs of the default profile and prints each one's
figures and how many completed without a trip; ``--load`` keeps one CPU-bound process (a busy
Python loop) running beside them, the "one background process" figure.

``--compare TREE`` runs the subprocess parts with ``TREE/.venv/bin/python`` too, interleaved with
this tree's (the host's speed swings 2-3x within an hour: only ratios of neighbours mean much).
"""

from __future__ import annotations

import argparse
import json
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


def run_hilctl(python: str, args: list[str], out: Path) -> tuple[float, dict[str, Any]]:
    # a fault (exit 3, e.g. a link_loss trip on a loaded host) still reports its run
    wall, stdout = timed([python, "-m", "hilctl", "run", "sim-nominal", "--json", "--out", str(out), *args], (0, 3))
    return wall, json.loads(stdout)


def sections(log: str) -> dict[str, Any]:
    """Per-section p50/p99 (us) and the loop's wall-clock step per cycle from one run's records."""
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
        "sections_p50_us": {k[:-2]: _us(np.median(c[k])) for k in SECTIONS},
        "sections_p99_us": {k[:-2]: _us(np.percentile(c[k], 99)) for k in SECTIONS},
        "controller_build_s": build[0] if build else None,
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


def realtime(python: str, duration_s: float, out: Path) -> dict[str, Any]:
    _, summary = run_hilctl(python, ["--duration", str(duration_s)], out)
    loop = summary["loop"]
    return {
        **sections(summary["log"]),
        "exit": summary["exit_reason"],
        "cycles": summary["cycles"],
        "lateness_p50_us": _us(loop["lateness_p50_s"] or 0.0),
        "lateness_p99_us": _us(loop["lateness_p99_s"] or 0.0),
        "overruns": loop["overruns"],
        "dropped": summary["records_dropped"],
    }


def series(python: str, runs: int, duration_s: float, out: Path, load: bool) -> None:
    """``runs`` consecutive realtime runs (optionally beside one busy process): each, then the tally."""
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if load else None
    done: list[dict[str, Any]] = []
    try:
        for i in range(runs):
            rt = realtime(python, duration_s, out)
            done.append(rt)
            print(
                f"run {i + 1}/{runs}: {rt['exit']}, {rt['cycles']} cycles, lateness p99 {rt['lateness_p99_us']} us, "
                f"overruns {rt['overruns']} ({100 * rt['overruns'] / max(rt['cycles'], 1):.2f} %), "
                f"dropped {rt['dropped']}, natural cycle p50 {rt['natural_p50_us']} us",
                flush=True,
            )
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    completed = sum(r["exit"] == "completed" for r in done)
    p99 = [r["lateness_p99_us"] for r in done]
    over = [100 * r["overruns"] / max(r["cycles"], 1) for r in done]
    print(
        f"series{' with one busy process' if load else ''}: {completed}/{runs} completed; lateness p99 median "
        f"{np.median(p99):.0f} us (max {max(p99):.0f}); overruns median {np.median(over):.2f} % "
        f"(max {max(over):.2f} %); dropped {sum(r['dropped'] for r in done)}"
    )


# ---------------------------------------------------------------------- the bus, part run per tree


def sync_to_feedback(cycles: int) -> dict[str, float]:
    """SYNC out to both FEEDBACK frames in, against ``python -m hilctl_sim.arm_process`` at 1 kHz."""
    from hilctl.config.loader import load_profile
    from hilctl.daemon.deployment import joints_of
    from hilctl_drivers.can_driver import CanArmDriver
    from hilctl_drivers.link import LinkContext
    from hilctl_drivers.timer import LoopTimer
    from hilctl_sim.link import OwnProcessSimLink

    profile = load_profile("sim-nominal", []).profile
    with tempfile.TemporaryDirectory() as tmp:
        link = OwnProcessSimLink.open(profile, LinkContext("bench-rtt", Path(tmp)))
        try:
            driver = CanArmDriver(link.bus, joints_of(profile), feedback_timeout_s=0.0007)
            driver.open()
            driver.enable()
            timer, rtt, fresh = LoopTimer(1e-3), [], 0
            timer.start()
            for _ in range(cycles):
                t0 = time.perf_counter()
                driver.sync()
                sample = driver.collect()
                rtt.append(time.perf_counter() - t0)
                fresh += int(all(sample.fresh))
                driver.write([0.0, 0.0])
                timer.wait()
            driver.close()
        finally:
            link.close()
    return {"p50_us": _us(np.median(rtt)), "p99_us": _us(np.percentile(rtt, 99)), "fresh": fresh / cycles}


def echo_partner(endpoint: str) -> None:
    """Answer every SYNC at once with two FEEDBACK frames (the partner a prompt arm would be)."""
    import can

    from hilctl_drivers.bus import open_bus, send_all

    bus = open_bus("zenoh", "bench", listen=[endpoint], role="drives")  # answers the host role
    fb = [can.Message(arbitration_id=0x180 + n, data=bytes(8), is_extended_id=False) for n in (1, 2)]
    print("ready", flush=True)
    while True:
        msg = bus.recv(1.0)
        if msg is not None and msg.arbitration_id == 0x080:
            send_all(bus, fb)


def zenoh_rtt(cycles: int) -> dict[str, float]:
    import can

    from hilctl_drivers.bus import open_bus
    from hilctl_drivers.zenoh_bus import free_loopback_endpoint

    endpoint = free_loopback_endpoint()
    proc = subprocess.Popen([sys.executable, str(HERE), "--echo-partner", endpoint], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        bus = open_bus("zenoh", "bench", connect=[endpoint])
        sync = can.Message(arbitration_id=0x080, data=b"\x00", is_extended_id=False)
        rtt: list[float] = []
        for k in range(cycles + 200):
            t0 = time.perf_counter()
            bus.send(sync)
            got = 0
            while got < 2 and bus.recv(0.05) is not None:
                got += 1
            if k >= 200 and got == 2:  # the first exchanges wait for the connection
                rtt.append(time.perf_counter() - t0)
            time.sleep(0.0005)
        bus.shutdown()
    finally:
        proc.kill()
        proc.wait()
    return {"p50_us": _us(np.median(rtt)), "p99_us": _us(np.percentile(rtt, 99)), "answered": len(rtt) / cycles}


def bus_part(python: str, cycles: int) -> dict[str, Any]:
    _, out = timed([python, str(HERE), "--bus-part", str(cycles)])
    result: dict[str, Any] = json.loads(out)
    return result


# ---------------------------------------------------------------------- report


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lockstep-s", type=float, default=10.0)
    ap.add_argument("--realtime-s", type=float, default=20.0)
    ap.add_argument("--rtt-cycles", type=int, default=3000)
    ap.add_argument("--compare", type=Path, help="another tree with its own .venv, run interleaved")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--series", type=int, default=0, help="only N consecutive realtime runs")
    ap.add_argument("--load", action="store_true", help="with --series: one CPU-bound process beside the runs")
    ap.add_argument("--bus-part", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--echo-partner", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.echo_partner:
        echo_partner(a.echo_partner)
        return
    if a.bus_part:
        print(json.dumps({"sync_to_feedback": sync_to_feedback(a.bus_part), "zenoh_rtt": zenoh_rtt(a.bus_part)}))
        return
    if a.series:
        with tempfile.TemporaryDirectory() as tmp:
            series(sys.executable, a.series, a.realtime_s, Path(tmp), a.load)
        return
    trees = {"this": sys.executable}
    if a.compare is not None:
        trees["compare"] = str(a.compare / ".venv" / "bin" / "python")
    step = bare_mujoco_step_s()
    print(f"bare MuJoCo mj_step: {step * 1e6:.1f} us a step ({1e-3 / step:.0f}x real time at 1 kHz)")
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
                for name, py in trees.items():
                    b = bus_part(py, a.rtt_cycles)
                    s, z = b["sync_to_feedback"], b["zenoh_rtt"]
                    print(
                        f"[{rep}] {name} bus: SYNC-to-feedback vs the arm process p50 {s['p50_us']} us, "
                        f"p99 {s['p99_us']} us (fresh {s['fresh']:.3f}); Zenoh round trip vs an at-once "
                        f"partner p50 {z['p50_us']} us, p99 {z['p99_us']} us"
                    )
            if a.realtime_s > 0:
                for name, py in trees.items():
                    rt = realtime(py, a.realtime_s, out)
                    print(
                        f"[{rep}] {name} realtime {a.realtime_s:g} s at 1 kHz: {rt['exit']}, {rt['cycles']} cycles, "
                        f"lateness p50 {rt['lateness_p50_us']} us p99 {rt['lateness_p99_us']} us, overruns "
                        f"{rt['overruns']}, dropped {rt['dropped']}\n      sections p50 us {rt['sections_p50_us']}"
                        f"\n      sections p99 us {rt['sections_p99_us']}"
                    )
    for name, rs in ratios.items():
        # each ratio pairs a run with the import timed just before it: the median of those pairs
        print(
            f"{name} start-up over {len(rs)} runs: median {np.median(rs):.1f}x 'import numpy, mujoco' "
            f"(min {min(rs):.1f}x, max {max(rs):.1f}x)"
        )


if __name__ == "__main__":
    main()
