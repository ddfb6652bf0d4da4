"""Daemon benchmark: full-stack lockstep speed vs a bare MuJoCo loop, and a realtime run with its recorder.

    python bench/bench_daemon.py [--realtime-s 60] [--lockstep-s 20]

Prints: lockstep cycles per second of the whole stack (codec, virtual arm on the ``virtual`` bus,
driver, controller, watchdogs, recorder) and the ratio to a bare ``mj_step`` loop measured in the
same run; then a realtime 1 kHz run of the default profile with the virtual arm in its own process
over Zenoh: lateness p50/p99/max, overruns, dropped records, how it ended and the CPU of each
process.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

from hilctl.config.loader import load_profile
from hilctl.config.profile import LOCKSTEP_OVERRIDES
from hilctl.daemon.deployment import RunOptions, run_deployment
from hilctl.sim.plant import MujocoArm


def bare_mujoco_steps_per_s(n: int = 20000) -> float:
    arm = MujocoArm()
    arm.reset(np.array([0.5, 0.5]))
    tau = np.zeros(2)
    t0 = time.perf_counter()
    for _ in range(n):
        arm.step(tau)
    return n / (time.perf_counter() - t0)


def lockstep(duration_s: float, out: Path) -> dict[str, float]:
    loaded = load_profile(
        "sim-nominal", [*LOCKSTEP_OVERRIDES, f"deployment.duration_s={duration_s}", f"recorder.out_dir={out}"]
    )
    t0 = time.perf_counter()
    outcome = run_deployment(loaded, RunOptions())
    wall = time.perf_counter() - t0
    cycles = outcome.summary["cycles"]
    return {
        "cycles": cycles,
        "wall_s": wall,
        "cycles_per_s": cycles / wall,
        "x_realtime": duration_s / wall,
        "dropped": outcome.summary["records_dropped"],
    }


def realtime(duration_s: float, out: Path) -> dict[str, object]:
    """Run ``hilctl run`` as a process; CPU of it and its children = CPU seconds / seconds alive."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hilctl",
            "run",
            "sim-nominal",
            "--json",
            "--duration",
            str(duration_s),
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    cpu: dict[str, float] = {}
    stop = threading.Event()

    def sample() -> None:
        root = psutil.Process(proc.pid)
        while not stop.wait(0.5):
            try:
                for p in [root, *root.children(recursive=True)]:
                    cmd = " ".join(p.cmdline())
                    name = (
                        "arm"
                        if "arm_process" in cmd
                        else "recorder"
                        if "spawn_main" in cmd
                        else "daemon"
                        if p.pid == root.pid
                        else "other"
                    )
                    if name == "other":  # multiprocessing's resource tracker: idle
                        continue
                    t = p.cpu_times()
                    cpu[name] = 100.0 * (t.user + t.system) / max(time.time() - p.create_time(), 1e-9)
            except psutil.Error:  # a process ended between the listing and the reading
                continue

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stdout, _ = proc.communicate()
    stop.set()
    s = json.loads(stdout)
    return {
        "exit_code": proc.returncode,
        "exit_reason": s["exit_reason"],
        "cycles": s["cycles"],
        **s["loop"],
        "records_dropped": s["records_dropped"],
        "steady_rmse_rad": s["steady_rmse_rad"],
        "watchdog": {k: v for k, v in s["watchdog"].items() if v},
        "cpu_percent": {k: round(v, 1) for k, v in cpu.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lockstep-s", type=float, default=20.0)
    ap.add_argument("--realtime-s", type=float, default=60.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bare = bare_mujoco_steps_per_s()
        ls = lockstep(a.lockstep_s, Path(tmp))
        print(
            f"lockstep full stack: {ls['cycles_per_s']:.0f} cycles/s = {ls['x_realtime']:.1f}x real time "
            f"({ls['cycles']} cycles in {ls['wall_s']:.2f} s incl. start-up, {ls['dropped']} dropped)"
        )
        print(f"bare MuJoCo mj_step loop: {bare:.0f} steps/s; full stack / bare = {ls['cycles_per_s'] / bare:.3f}")
        if a.realtime_s > 0:
            rt = realtime(a.realtime_s, Path(tmp))
            us = {
                k: (None if rt[k] is None else round(float(rt[k]) * 1e6, 1))  # type: ignore[arg-type]
                for k in ("lateness_p50_s", "lateness_p99_s", "lateness_max_s")
            }
            print(
                f"realtime {a.realtime_s:g} s at 1 kHz (arm in its own process over Zenoh): exit {rt['exit_code']}, "
                f"{rt['cycles']} cycles, lateness p50 {us['lateness_p50_s']} us, p99 {us['lateness_p99_s']} us, "
                f"max {us['lateness_max_s']} us, overruns {rt['overruns']}, dropped {rt['records_dropped']}, "
                f"watchdog {rt['watchdog']}"
            )
            print(f"  ended: {rt['exit_reason']}; steady RMS error {rt['steady_rmse_rad']} rad")
            print(f"CPU % of one core per process, over its life: {rt['cpu_percent']}")


if __name__ == "__main__":
    main()
