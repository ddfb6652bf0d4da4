"""Per-step cost of each controller (compute + advance), reference against compiled core, of the
Kalman front end, the kernels' compile and cache-load times, and the closed-loop harness's
simulated-time / wall-time ratio. Prints figures; asserts nothing.

Run: python bench/bench_control.py [--steps N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from hilctl.control.base import Controller
from hilctl.control.compiled import warm_up
from hilctl.control.factory import build_controller
from hilctl.control.kalman import KalmanFrontEnd, make_joint_filter
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import (
    EsoRbfParams,
    KalmanParams,
    PidParams,
    RobustAdaptiveParams,
)
from hilctl.control.registry import ControllerParams
from hilctl.control.trajectory import Sinusoid
from hilctl_sim.closed_loop import Scenario, run_closed_loop

CORES = ("reference", "compiled")


def _stats(ns: list[int]) -> str:
    a = np.asarray(ns) / 1e3
    return f"median {np.median(a):6.1f} us  p99 {np.percentile(a, 99):6.1f} us"


def bench_controller(
    params: ControllerParams,
    kalman: KalmanParams,
    steps: int,
    period: float = 1e-3,
    cores: tuple[str, ...] = CORES,
) -> dict[str, list[int]]:
    """Wall time (perf_counter) per compute+advance of each core, the cores interleaved step by step
    on the same measurements so that machine load hits both alike (interleaving also evicts each
    other's caches: one core alone, as in the daemon, runs faster)."""
    ctrls: dict[str, Controller] = {
        core: build_controller(params.model_copy(update={"core": core}), TwoLinkModel(), Sinusoid(), period, kalman)
        for core in cores
    }
    rng = np.random.default_rng(0)
    q = np.array([0.5, 0.5])
    for ctrl in ctrls.values():
        ctrl.reset(0.0, q)
    traj = Sinusoid()
    out: dict[str, list[int]] = {core: [] for core in cores}
    clock = time.perf_counter_ns
    for k in range(steps):
        t = k * period
        qm = traj(t)[0] + 1e-3 * rng.standard_normal(2)
        for core, ctrl in ctrls.items():
            t0 = clock()
            tau = ctrl.compute(t, qm)
            t1 = clock()
            tau_a = np.clip(tau, -40, 40)  # the host's saturation (not timed: 2-4 us of numpy)
            t2 = clock()
            ctrl.advance(tau_a, period)
            out[core].append(t1 - t0 + clock() - t2)
    return out


def compile_times() -> tuple[float, float]:
    """(cold compile, load from cache) of every kernel, each in a fresh process with its own cache."""
    code = "from hilctl.control.compiled import warm_up; print(warm_up())"
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = [
            float(
                subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True).stdout
            )
            for _ in range(2)
        ]
    return runs[0], runs[1]


def bench_kalman(steps: int) -> tuple[list[int], list[int]]:
    kp = KalmanParams()
    fe = KalmanFrontEnd(2, 1e-3, kp)
    fe.reset([0.0, 0.0])
    filters = [make_joint_filter(kp, 1e-3) for _ in range(2)]
    rng = np.random.default_rng(0)
    ours, ref = [], []
    clock = time.perf_counter_ns
    for _ in range(steps):
        z = rng.standard_normal(2) * 1e-3
        t0 = clock()
        fe.filter(z)
        fe.advance(1e-3)
        t1 = clock()
        for i, f in enumerate(filters):
            f.update(z[i])
            f.predict()
        t2 = clock()
        ours.append(t1 - t0)
        ref.append(t2 - t1)
    return ours, ref


def calibration_us(reps: int = 2000) -> float:
    """Median time of a fixed pure-Python workload (1000 float multiply-adds): divide the figures
    above by it to compare runs on machines, or moments, of different speed."""
    clock = time.perf_counter_ns
    ts = []
    for _ in range(reps):
        t0 = clock()
        acc = 0.0
        for _i in range(1000):
            acc = acc * 0.999 + 1.0
        ts.append(clock() - t0)
    return float(np.median(ts)) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=5000)
    args = ap.parse_args()
    cold, cached = compile_times()
    print(
        f"kernels, fresh process: cold compile {cold:.2f} s, load from cache {cached:.2f} s "
        f"(this process: {warm_up():.2f} s)"
    )
    on, off = KalmanParams(), KalmanParams(enabled=False)
    cases: list[tuple[str, ControllerParams, KalmanParams, float]] = [
        ("eso-rbf + KF (1 kHz)", EsoRbfParams(), on, 1e-3),
        ("eso-rbf, no KF (1 kHz)", EsoRbfParams(), off, 1e-3),
        (
            "eso-rbf + KF, experiment l=200 (100 Hz)",
            EsoRbfParams(K1=(2, 2), K2=(6, 6), beta=9, alpha=3, l=200),
            on,
            1e-2,
        ),
        ("robust-adaptive stand-in + KF (1 kHz)", RobustAdaptiveParams(), on, 1e-3),
        ("pid + KF (1 kHz)", PidParams(), on, 1e-3),
    ]
    print(f"calibration: 1000 Python float multiply-adds take {calibration_us():.1f} us here now")
    print(f"per-step compute+advance, {args.steps} steps, cores interleaved:")
    for name, p, k, period in cases:
        res = bench_controller(p, k, args.steps, period)
        ratio = np.median(res["reference"]) / np.median(res["compiled"])
        alone = bench_controller(p, k, args.steps, period, ("compiled",))["compiled"]
        print(
            f"  {name:42s} reference {_stats(res['reference'])} | compiled {_stats(res['compiled'])}"
            f" | x{ratio:.1f} | compiled alone {_stats(alone)}"
        )
    ours, ref = bench_kalman(args.steps)
    print(f"  {'Kalman front end, 2 joints (filter+advance)':42s} {_stats(ours)}")
    print(f"  {'filterpy KalmanFilter x2 (update+predict)':42s} {_stats(ref)}")
    for name, p in (("eso-rbf", EsoRbfParams()), ("pid", PidParams())):
        for core in CORES:
            ctrl = build_controller(p.model_copy(update={"core": core}), TwoLinkModel(), Sinusoid(), 1e-3, on)
            res_ = run_closed_loop(ctrl, Scenario(duration_s=5.0))
            print(
                f"harness {name:8s} {core:9s} 5 s at 1 kHz: wall {res_.wall_s:.2f} s, "
                f"sim/wall = {5.0 / res_.wall_s:.2f}"
            )


if __name__ == "__main__":
    main()
