"""p99 lateness of realtime runs with and without ``--live`` (a client connected), back to back.

    python bench/bench_live.py [--pairs 4] [--duration 10] [--set KEY=VALUE ...]

Runs sim-nominal (1 kHz realtime, the arm in its own process) alternately without and with the
live view, a Foxglove WebSocket client (tests/daemon/test_live.py's) subscribed to every channel.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.daemon.test_live import Client, free_port


def one(out: Path, live: bool, duration: float, overrides: list[str]) -> tuple[float | None, str]:
    """One run: its p99 lateness (None when it ended early) and a line about it."""
    args = [sys.executable, "-m", "hilctl", "run", "--json", "--duration", str(duration), "--out", str(out)]
    for override in overrides:
        args += ["--set", override]
    client = None
    if live:
        client = Client(free_port())
        client.start()
        args += ["--live", str(client.port)]
    proc = subprocess.run(args, capture_output=True, text=True, stdin=subprocess.DEVNULL, check=False)
    s = json.loads(proc.stdout)
    note = f"exit {proc.returncode} ({s.get('exit_reason')}), {s['cycles']} cycles, {s['records_dropped']} dropped"
    if client is not None:
        note += f", {sum(client.counts.values())} live messages received"
    p99 = s["loop"]["lateness_p99_s"] if proc.returncode == 0 else None
    return p99, note


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=4, help="plain/live pairs")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per run")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="profile override for every run")
    a = ap.parse_args()
    results: dict[str, list[float]] = {"plain": [], "live": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.pairs):
            for mode in ("plain", "live"):
                p99, note = one(Path(tmp), mode == "live", a.duration, a.overrides)
                if p99 is not None:
                    results[mode].append(p99)
                shown = "  -   " if p99 is None else f"{p99 * 1e3:6.3f}"
                print(f"pair {i + 1} {mode:5s} p99 {shown} ms  {note}", flush=True)
    for mode, values in results.items():
        if values:
            ms = [v * 1e3 for v in values]
            print(f"{mode:5s} p99 ms: {', '.join(f'{v:.3f}' for v in ms)} (median {statistics.median(ms):.3f})")


if __name__ == "__main__":
    main()
