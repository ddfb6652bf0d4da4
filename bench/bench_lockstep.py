"""The arm side's cost: lock-step cycle and SYNC-to-feedback, this tree beside another, interleaved.

    python bench/bench_lockstep.py [--compare TREE] [--rounds 3] [--duration 10] [--rtt-cycles 1500]
                                   [--arm-cycles 20000]

Each round, for each tree (its own ``TREE/.venv/bin/python``), one after the other:

- ``hilctl run sim-nominal --lockstep --duration S`` with the full log: the cycle's p50 (the records'
  wall-clock steps, ``bench_daemon.sections``) in us and in bare ``mj_step``s, the yardstick (the host's
  speed swings 2-3x within an hour): the fastest of five bare ``mj_step`` loops in this process right
  after the run (a load spike in one loop would flatter the ratio);
- SYNC-to-feedback p50/p99 against the arm process on the unix bus (``bench_daemon.py``'s bus part:
  the host as the daemon's loop runs it);
- the arm's side of a lock-step cycle on its own: ``VirtualArm.handle_frames`` (a cycle's COMMANDs
  and SYNC in, the FEEDBACK out, on the in-process bus: as rows where the bus carries them, as the
  host's driver sends them, else as messages) and ``advance`` (one period of physics and firmware),
  p50 in us, the host's frames made once per cycle by the codec.

Then the medians over rounds (the cycle, its sync/collect/write sections: the host driver's, and the
rest), and this tree's over the other's per round (neighbours in time), with the load average. Prints
figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_daemon import _load_avg, bare_mujoco_step_s, bus_part, lockstep  # a sibling script

#: the cycle's sections the medians show: the host driver's (the rest are the loop's and the controller's)
SECTIONS = ("sync", "collect", "write")


def arm_part(cycles: int) -> dict[str, float]:
    """The arm's side of ``cycles`` lock-step cycles, timed in this process (the first tenth left out)."""
    import time

    from hilctl_drivers.codec import CommandEncoder, Session, SessionAction, message, sync_message
    from hilctl_drivers.inproc_bus import InProcessBus
    from hilctl_drivers.unix_bus import pack
    from hilctl_sim.virtual_arm import VirtualArm, VirtualArmConfig

    cfg = VirtualArmConfig()
    host, bus = InProcessBus.pair()
    arm = VirtualArm(cfg, bus)
    enc, clock = CommandEncoder(cfg.node_ids), time.perf_counter_ns
    rows = hasattr(host, "send_rows")  # a tree whose driver sends rows (else messages)
    rx = memoryview(bytearray(4608))
    host.send_batch([message(Session(n, 7, SessionAction.CLAIM)) for n in cfg.node_ids])
    handle, advance = [], []
    for k in range(1, cycles + 1):
        frames = [*enc.encode([0.5, -0.5], [True, True], [False, False], k), sync_message(k)]
        if rows:
            host.send_rows(pack(frames), len(frames))  # type: ignore[attr-defined]
        else:
            host.send_batch(frames)
        t0 = clock()
        arm.handle_frames()
        t1 = clock()
        arm.advance()
        handle.append(t1 - t0)
        advance.append(clock() - t1)
        if rows:
            while host.recv_rows(rx, 0.0):  # type: ignore[attr-defined]
                pass
        while host.recv(0.0) is not None:
            pass
    host.shutdown()
    bus.shutdown()
    skip = cycles // 10
    return {"handle_us": float(np.median(handle[skip:])) / 1e3, "advance_us": float(np.median(advance[skip:])) / 1e3}


def _arm_part(python: str, cycles: int) -> dict[str, float]:
    done = subprocess.run([python, __file__, "--arm-part", str(cycles)], capture_output=True, text=True, check=True)
    result: dict[str, float] = json.loads(done.stdout)
    return result


def _round(python: str, out: Path, duration_s: float, rtt_cycles: int, arm_cycles: int) -> dict[str, Any]:
    row: dict[str, Any] = {}
    if duration_s > 0:
        ls = lockstep(python, duration_s, out)
        step_s = min(bare_mujoco_step_s(4000) for _ in range(5))  # right after: the least loaded of 5
        row.update(
            mj_step_us=step_s * 1e6,
            cycle_p50_us=ls["cycle_p50_us"],
            mj_steps=ls["cycle_p50_us"] * 1e-6 / step_s,
            sections_p50_us=ls["sections_p50_us"],
            **{f"{k}_us": ls["sections_p50_us"][k] for k in SECTIONS},
        )
    if arm_cycles > 0:
        row.update(_arm_part(python, arm_cycles))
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
    if "handle_us" in r:
        parts.append(f"arm handle_frames p50 {r['handle_us']:.2f} us, advance p50 {r['advance_us']:.2f} us")
    if "rtt_p50_us" in r:
        parts.append(f"SYNC-to-feedback p50 {r['rtt_p50_us']:.0f} us p99 {r['rtt_p99_us']:.0f} us")
    return f"{name}: {'; '.join(parts)}; {r['load']}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--compare", type=Path, help="another tree with its own .venv, run interleaved with this one")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s of each lock-step run (0: none)")
    ap.add_argument("--rtt-cycles", type=int, default=1500, help="SYNCs per bus part (0: no bus part)")
    ap.add_argument("--arm-cycles", type=int, default=20000, help="cycles of the arm's own part (0: none)")
    ap.add_argument("--arm-part", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.arm_part:
        print(json.dumps(arm_part(a.arm_part)))
        return
    trees = {"this": sys.executable}
    if a.compare is not None:
        trees["compare"] = str(a.compare / ".venv" / "bin" / "python")
    got: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.rounds):
            for name, python in trees.items():
                got[name].append(_round(python, Path(tmp), a.duration, a.rtt_cycles, a.arm_cycles))
                print(f"[{i}] {_line(name, got[name][-1])}", flush=True)
    keys = ["cycle_p50_us", "mj_steps", *(f"{k}_us" for k in SECTIONS)] if a.duration > 0 else []
    keys += ["handle_us", "advance_us"] if a.arm_cycles > 0 else []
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
