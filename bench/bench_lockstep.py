"""The arm side's cost: lock-step cycle and SYNC-to-feedback, this tree beside another, interleaved.

    python bench/bench_lockstep.py [--compare TREE] [--rounds 3] [--duration 10] [--rtt-cycles 1500]

Each round, for each tree (its own ``TREE/.venv/bin/python``), one after the other:

- ``hilctl run sim-nominal --lockstep --duration S`` with the full log: the cycle's p50 (the records'
  wall-clock steps, ``bench_daemon.sections``) in us and in bare ``mj_step``s, the yardstick (the host's
  speed swings 2-3x within an hour): the fastest of five bare ``mj_step`` loops in this process right
  after the run (a load spike in one loop would flatter the ratio);
- SYNC-to-feedback p50/p99 against the arm process on the unix bus (``bench_daemon.py``'s bus part:
  the host as the daemon's loop runs it).

Then the medians over rounds, and this tree's over the other's per round (neighbours in time), with the
load average. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_daemon import _load_avg, bare_mujoco_step_s, bus_part, lockstep  # a sibling script


def _round(python: str, out: Path, duration_s: float, rtt_cycles: int) -> dict[str, Any]:
    row: dict[str, Any] = {}
    if duration_s > 0:
        ls = lockstep(python, duration_s, out)
        step_s = min(bare_mujoco_step_s(4000) for _ in range(5))  # right after: the least loaded of 5
        row.update(
            mj_step_us=step_s * 1e6,
            cycle_p50_us=ls["cycle_p50_us"],
            mj_steps=ls["cycle_p50_us"] * 1e-6 / step_s,
            sections_p50_us=ls["sections_p50_us"],
        )
    row["load"] = _load_avg()
    if rtt_cycles > 0:
        rtt = bus_part(python, rtt_cycles, "unix")
        row.update(rtt_p50_us=rtt["p50_us"], rtt_p99_us=rtt["p99_us"], fresh=rtt["fresh"])
    return row


def _line(name: str, r: dict[str, Any]) -> str:
    parts = []
    if "cycle_p50_us" in r:
        parts.append(
            f"lock-step cycle p50 {r['cycle_p50_us']:.1f} us = {r['mj_steps']:.1f} bare mj_steps "
            f"({r['mj_step_us']:.1f} us), sections p50 us {r['sections_p50_us']}"
        )
    if "rtt_p50_us" in r:
        parts.append(f"SYNC-to-feedback p50 {r['rtt_p50_us']:.0f} us p99 {r['rtt_p99_us']:.0f} us")
    return f"{name}: {'; '.join(parts)}; {r['load']}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--compare", type=Path, help="another tree with its own .venv, run interleaved with this one")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s of each lock-step run (0: none)")
    ap.add_argument("--rtt-cycles", type=int, default=1500, help="SYNCs per bus part (0: no bus part)")
    a = ap.parse_args()
    trees = {"this": sys.executable}
    if a.compare is not None:
        trees["compare"] = str(a.compare / ".venv" / "bin" / "python")
    got: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.rounds):
            for name, python in trees.items():
                got[name].append(_round(python, Path(tmp), a.duration, a.rtt_cycles))
                print(f"[{i}] {_line(name, got[name][-1])}", flush=True)
    keys = ["cycle_p50_us", "mj_steps"] if a.duration > 0 else []
    keys += ["rtt_p50_us", "rtt_p99_us"] if a.rtt_cycles > 0 else []
    for name, rows in got.items():
        medians = {k: round(float(np.median([r[k] for r in rows])), 1) for k in keys}
        print(f"{name} medians of {a.rounds} rounds: {medians}")
    if a.compare is not None:
        for k in keys:
            ratios = [t[k] / c[k] for t, c in zip(got["this"], got["compare"])]
            print(f"this / compare {k}: {[round(x, 2) for x in ratios]} (median {np.median(ratios):.2f})")
    print(f"end: {_load_avg()}")


if __name__ == "__main__":
    main()
