"""Campaign speed and the readings' agreement with an independent reference (issue 16's targets).

Run: python bench/bench_campaign.py [--points N] [--duration S] [--reference-s S] [--reproduce]

1. Per-point overhead: N lock-step points of configs/sweeps/example.yaml (fresh folder, nothing
   resumed) on pools of 1 and 2 workers. Overhead per point = the point's wall time in its warm
   worker minus its simulation (its log's first-to-last cycle wall clock); the workers' start
   (spawn, imports, numba cache) and idle time is printed apart, once per pool.
2. Readings against the independent reference (tests/sim/paper_reference.py) on the paper-literal
   nominal case, per window: continuous (target 5 %) and sampled (10 % where the delay is not what
   the window measures) ratios of max|e|, max|tau|, RMS velocity-estimate error and mean J.
3. The continuous reading's numba kernel against its pure-Python loop (the definition), run
   interleaved on the paper-literal nominal case: wall time of each and their ratio.
4. ``--reproduce``: the wall time of ``hilctl reproduce --duration 30`` (fresh folder).
Every section prints the load average beside its figures.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hilctl.campaign.executor import execute
from hilctl.campaign.metrics import WINDOWS_S
from hilctl.campaign.points import Point, run_point
from hilctl.campaign.sweep import plan
from hilctl.campaign.sweep_spec import load_spec
from hilctl.recorder.reader import read_log

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "configs" / "sweeps" / "example.yaml"


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def overhead(n_points: int, duration_s: float) -> None:
    spec = load_spec(EXAMPLE).model_copy(update={"duration_s": duration_s})
    for jobs in (1, 2):
        with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
            points = [pp.point for pp in plan(spec, Path(tmp))][:n_points]
            t0 = time.perf_counter()
            results = execute(points, tmp, jobs=jobs)
            wall = time.perf_counter() - t0
            loops = []
            for r in results:
                wall_ns = read_log(Path(r.summary["log"])).cycles["wall_ns"]
                loops.append((int(wall_ns[-1]) - int(wall_ns[0])) / 1e9)
        sim = sum(r.sim_s for r in results)
        in_worker = float(np.median([r.wall_s - loop for r, loop in zip(results, loops)]))
        start = wall * jobs - sum(r.wall_s for r in results)
        print(
            f"campaign, {jobs} worker(s): {len(results)} points x {duration_s:g} s in {wall:.2f} s wall "
            f"({sim / wall:.2f} sim-s per wall-s); per-point overhead in a warm worker {in_worker:.3f} s (median) "
            f"(target <= 0.3 s; loop {np.mean(loops):.3f} s a point); worker start and idle "
            f"{start:.2f} worker-s in all; {load()}",
            flush=True,
        )


def _reference_module() -> Any:
    path = ROOT / "tests" / "sim" / "paper_reference.py"
    spec = importlib.util.spec_from_file_location("paper_reference", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _windows(t: np.ndarray, e: np.ndarray, tau: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
    out = {}
    for lo, hi in WINDOWS_S:
        sel = (t >= lo - 1e-9) & (t < hi - 1e-9)
        if not sel.any():
            continue
        cost = np.sqrt(0.5 * (e[sel] ** 2).sum(axis=1)).mean()
        out[f"{lo:g}-{hi:g}"] = np.concatenate(
            [np.abs(e[sel]).max(0), np.abs(tau[sel]).max(0), np.sqrt((v[sel] ** 2).mean(0)), [cost]]
        )
    return out


def readings(duration_s: float) -> None:
    t0 = time.perf_counter()
    ref = _reference_module().PaperLoop("zero").run(duration_s)
    theirs = _windows(ref["t"], ref["e"], ref["tau"], ref["v"])
    print(f"reference: {duration_s:g} s in {time.perf_counter() - t0:.1f} s; {load()}", flush=True)
    names = "max|e| j1 j2, max|tau| j1 j2, rms v-err j1 j2, mean J"
    with tempfile.TemporaryDirectory(prefix="bench-readings-") as tmp:
        for reading in ("continuous", "zoh", "sampled"):
            point = Point(
                reading, "sim-nominal-paper", (f"deployment.duration_s={duration_s}",), reading, keep_series=True
            )
            t1 = time.perf_counter()
            s = run_point(point, tmp).series
            assert s is not None
            wall = time.perf_counter() - t1
            mine = _windows(s.t_s, s.e_rad, s.tau_cmd_nm, s.velocity_error_rad_s)
            worst = 0.0
            for w, ref_w in theirs.items():
                ratio = mine[w] / ref_w
                worst = max(worst, float(np.abs(ratio - 1).max()))
                print(f"  {reading:10s} {w:>7s}: " + " ".join(f"{x:.3f}" for x in ratio), flush=True)
            print(f"{reading}: worst |ratio - 1| {worst:.3%} over {names}; {wall:.1f} s wall; {load()}", flush=True)


def kernel(duration_s: float, rounds: int = 3) -> None:
    from hilctl.control.eso_rbf import EsoRbfController
    from hilctl.control.model import TwoLinkModel
    from hilctl.control.params import EsoRbfParams, KalmanParams
    from hilctl.control.trajectory import Sinusoid
    from hilctl_sim.closed_loop import Scenario
    from hilctl_sim.continuous import run_continuous

    params, off = EsoRbfParams(observer_init="zero", core="reference"), KalmanParams(enabled=False)
    scenario = Scenario(duration_s=duration_s)
    run_continuous(EsoRbfController(params, TwoLinkModel(), Sinusoid(), 1e-3, off), Scenario(duration_s=0.01))
    walls: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(rounds):
        for compiled in (False, True):
            ctrl = EsoRbfController(params, TwoLinkModel(), Sinusoid(), 1e-3, off)
            walls[compiled].append(run_continuous(ctrl, scenario, compiled=compiled).wall_s)
    py, nb = float(np.median(walls[False])), float(np.median(walls[True]))
    print(
        f"continuous {duration_s:g} s, interleaved x{rounds}: pure Python {py:.2f} s, kernel {nb:.3f} s "
        f"(medians; {py / nb:.0f}x); {load()}",
        flush=True,
    )


def reproduce_time() -> None:
    with tempfile.TemporaryDirectory(prefix="bench-reproduce-") as tmp:
        before = load()
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "hilctl", "reproduce", "--out", tmp, "--duration", "30", "--json"]
        subprocess.run(cmd, check=True, capture_output=True)
        print(
            f"reproduce --duration 30: {time.perf_counter() - t0:.1f} s wall (target 90 s); "
            f"before {before}, after {load()}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--points", type=int, default=6)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--reference-s", type=float, default=30.0)
    ap.add_argument("--reproduce", action="store_true")
    args = ap.parse_args()
    overhead(args.points, args.duration)
    readings(args.reference_s)
    kernel(args.duration * 5)
    if args.reproduce:
        reproduce_time()


if __name__ == "__main__":
    main()
