"""Per-step cost of each controller (compute + advance) and of the Kalman front end, and the
closed-loop harness's simulated-time / wall-time ratio. Prints figures; asserts nothing.

Run: python bench/bench_control.py [--steps N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hilctl.control.factory import build_controller
from hilctl.control.kalman import KalmanFrontEnd, make_joint_filter
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import (
    ControllerParams, EsoRbfParams, KalmanParams, PidParams, RobustAdaptiveParams,
)
from hilctl.control.trajectory import Sinusoid
from hilctl.sim.closed_loop import Scenario, run_closed_loop


def _stats(ns: list[int], cpu_ns: list[int] | None = None) -> str:
    a = np.asarray(ns) / 1e3
    out = f"median {np.median(a):7.1f} us   p99 {np.percentile(a, 99):7.1f} us"
    if cpu_ns:
        out += f"   (CPU time: median {np.median(np.asarray(cpu_ns)) / 1e3:6.1f} us)"
    return out


def bench_controller(
    params: ControllerParams, kalman: KalmanParams, steps: int, period: float = 1e-3
) -> tuple[list[int], list[int]]:
    """Wall (perf_counter) and thread-CPU time per compute+advance; CPU time ignores preemption."""
    ctrl = build_controller(params, TwoLinkModel(), Sinusoid(), period, kalman)
    rng = np.random.default_rng(0)
    q = np.array([0.5, 0.5])
    ctrl.reset(0.0, q)
    traj = Sinusoid()
    out, cpu = [], []
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    for k in range(steps):
        t = k * period
        qm = traj(t)[0] + 1e-3 * rng.standard_normal(2)
        c0 = cpu_clock()
        t0 = clock()
        tau = ctrl.compute(t, qm)
        ctrl.advance(np.clip(tau, -40, 40), period)
        t1 = clock()
        cpu.append(cpu_clock() - c0)
        out.append(t1 - t0)
    return out, cpu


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
        for i in range(1000):
            acc = acc * 0.999 + 1.0
        ts.append(clock() - t0)
    return float(np.median(ts)) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=5000)
    args = ap.parse_args()
    on, off = KalmanParams(), KalmanParams(enabled=False)
    cases = [
        ("eso-rbf + KF (1 kHz)", EsoRbfParams(), on, 1e-3),
        ("eso-rbf, no KF (1 kHz)", EsoRbfParams(), off, 1e-3),
        ("eso-rbf + KF, experiment l=200 (100 Hz)",
         EsoRbfParams(K1=(2, 2), K2=(6, 6), beta=9, alpha=3, l=200), on, 1e-2),
        ("robust-adaptive stand-in + KF (1 kHz)", RobustAdaptiveParams(), on, 1e-3),
        ("pid + KF (1 kHz)", PidParams(), on, 1e-3),
    ]
    print(f"calibration: 1000 Python float multiply-adds take {calibration_us():.1f} us here now")
    print(f"per-step compute+advance, {args.steps} steps:")
    for name, p, k, period in cases:
        print(f"  {name:44s} {_stats(*bench_controller(p, k, args.steps, period))}")
    ours, ref = bench_kalman(args.steps)
    print(f"  {'Kalman front end, 2 joints (filter+advance)':44s} {_stats(ours)}")
    print(f"  {'filterpy KalmanFilter x2 (update+predict)':44s} {_stats(ref)}")
    for name, p in (("eso-rbf", EsoRbfParams()), ("pid", PidParams())):
        ctrl = build_controller(p, TwoLinkModel(), Sinusoid(), 1e-3, on)
        res = run_closed_loop(ctrl, Scenario(duration_s=5.0))
        print(f"harness {name:8s} 5 s at 1 kHz: wall {res.wall_s:.2f} s, sim/wall = {5.0 / res.wall_s:.2f}")


if __name__ == "__main__":
    main()
