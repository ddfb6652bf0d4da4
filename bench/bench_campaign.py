"""Campaign throughput: lock-step simulated seconds per wall second, summed over workers.

Run: python bench/bench_campaign.py [--points N] [--duration S]
Runs N points of configs/sweeps/example.yaml (fresh output folder, so nothing is resumed) on a
process pool of 1 and of 2 workers; wall time includes starting the workers (spawn, numba cache load).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hilctl.campaign.executor import execute
from hilctl.campaign.sweep import plan
from hilctl.campaign.sweep_spec import load_spec

EXAMPLE = Path(__file__).resolve().parents[1] / "configs" / "sweeps" / "example.yaml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args()
    spec = load_spec(EXAMPLE).model_copy(update={"duration_s": args.duration})
    for jobs in (1, 2):
        with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
            points = [pp.point for pp in plan(spec, Path(tmp))][: args.points]
            t0 = time.perf_counter()
            results = execute(points, tmp, jobs=jobs)
            wall = time.perf_counter() - t0
        sim = sum(r.sim_s for r in results)
        busy = sum(r.wall_s for r in results)
        print(
            f"campaign, {jobs} worker(s): {len(results)} points x {args.duration:g} s = {sim:g} simulated s "
            f"in {wall:.1f} s wall: {sim / wall:.2f} sim-s per wall-s "
            f"(per point in its worker: {sim / busy:.2f}x real time)",
            flush=True,
        )


if __name__ == "__main__":
    main()
