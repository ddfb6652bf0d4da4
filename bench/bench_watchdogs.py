"""Per-cycle cost of the host watchdogs (``Watchdogs.check``): the tree's against another
revision's on the same inputs, alternating in blocks of 250 cycles so machine load hits both alike.

Two input sets: a quiet cycle (nothing fires: the common case) and the scripted fault scenario of
``tests/watchdogs/scenario.py`` (trips, clamps, warns, link events). The revision's
``hilctl/watchdogs.py`` is read with ``git show`` and run against this tree's profile models.
Prints figures; asserts nothing.

Run: PYTHONPATH=. python bench/bench_watchdogs.py [--against REV] [--rounds N] [--joints 1..7]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import Any

import numpy as np

from hilctl.config.profile import JointConfig, WatchdogsConfig
from hilctl.watchdogs import Watchdogs
from hilctl_drivers.base import DriveState
from tests.watchdogs import scenario

ROOT = Path(__file__).resolve().parents[1]
CHUNK = 250  # cycles timed on one side before the other takes its turn


def _revision(rev: str) -> Any:
    """The ``Watchdogs`` class of ``hilctl/watchdogs.py`` at ``rev``."""
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:hilctl/watchdogs.py"], check=True, capture_output=True, text=True
    ).stdout
    module = types.ModuleType(f"watchdogs_at_{rev}")
    sys.modules[module.__name__] = module  # dataclasses look their module up
    exec(compile(source, f"{rev}:hilctl/watchdogs.py", "exec"), module.__dict__)
    return module.Watchdogs


def _joints(n: int) -> tuple[JointConfig, ...]:
    """``n`` joints with the scenario's unequal limits, repeated."""
    base = scenario.JOINTS
    return tuple(base[i % len(base)].model_copy(update={"name": f"j{i}", "node_id": i + 1}) for i in range(n))


def _inputs(quiet: bool, n: int, joints: int) -> list[scenario.Inputs]:
    rng = np.random.default_rng(3)
    out = []
    tau = [0.0] * joints
    while len(out) < n:
        x = scenario.Inputs(rng, joints, tau)
        tau = [min(max(t, -30.0), 30.0) if np.isfinite(t) else 0.0 for t in x.tau.tolist()]
        if quiet:
            x.q, x.qdot, x.error, x.tau = x.q * 0.1, x.qdot * 0.1, x.error * 0.1, x.tau * 0.1
            x.sample.events.clear()
            x.sample.states = (DriveState.ENABLED,) * joints
            x.overruns = 0
        out.append(x)
    return out


def _time(dogs: Any, xs: list[scenario.Inputs]) -> list[int]:
    ns = []
    clock = time.perf_counter_ns
    for x in xs:
        t0 = clock()
        v = dogs.check(
            q=x.q, tau_cmd=x.tau, qdot_est=x.qdot, error=x.error, sample=x.sample, overruns_in_a_row=x.overruns
        )
        ns.append(clock() - t0)
        if v.tripped:
            dogs.reset()
    return ns


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", default="main", help="git revision to compare with (default main)")
    ap.add_argument("--rounds", type=int, default=6, help="interleaved rounds per input set")
    ap.add_argument("--cycles", type=int, default=5000, help="cycles per round")
    ap.add_argument("--joints", type=int, default=3, choices=range(1, 8), help="joints of the arm (1..7)")
    args = ap.parse_args()
    impls = {"tree": Watchdogs, args.against: _revision(args.against)}
    cfg = WatchdogsConfig.model_validate(scenario.POLICIES["warn"])
    joints = _joints(args.joints)
    print(f"load average {os.getloadavg()[0]:.1f}; {args.joints} joints; {args.cycles} cycles a round")
    for label, quiet in (("quiet cycle", True), ("fault scenario (warn)", False)):
        xs = _inputs(quiet, args.cycles, args.joints)
        ns: dict[str, list[int]] = {k: [] for k in impls}
        for r in range(args.rounds):
            dogs = {name: cls(cfg, joints, scenario.PERIOD_S) for name, cls in impls.items()}
            order = list(dogs) if r % 2 == 0 else list(dogs)[::-1]
            for at in range(0, len(xs), CHUNK):  # alternate in short blocks: a load burst hits both
                for name in order:
                    ns[name].extend(_time(dogs[name], xs[at : at + CHUNK]))
        med = {k: float(np.median(v)) / 1e3 for k, v in ns.items()}
        p99 = {k: float(np.percentile(v, 99)) / 1e3 for k, v in ns.items()}
        cells = "  ".join(f"{k}: median {med[k]:.2f} us p99 {p99[k]:.2f} us" for k in impls)
        print(f"{label:24s} {cells}  ratio tree/{args.against} {med['tree'] / med[args.against]:.3f}")


if __name__ == "__main__":
    main()
