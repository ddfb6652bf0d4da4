"""A pool sweep stopped by a real SIGINT / SIGTERM: it ends at once, keeps finished points, a rerun resumes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

SPEC = {
    "name": "stop",
    "profile": "sim-nominal",
    "reading": "sampled",
    "duration_s": 2.0,
    "grid": {"sim.mass_scale": [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]},
}


def _sweep(spec: Path, out: Path) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "hilctl", "sweep", str(spec), "--out", str(out), "--jobs", "2", "--json"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_pool_sweep_keeping_finished_points(tmp_path: Path, sig: signal.Signals) -> None:
    spec = tmp_path / "stop.yaml"
    spec.write_text(yaml.safe_dump(SPEC), encoding="utf-8")
    out = tmp_path / "out"
    proc = _sweep(spec, out)
    try:
        deadline = time.monotonic() + 240.0
        while not list((out / "points").glob("*.json")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before a point finished"
        kept_before = len(list((out / "points").glob("*.json")))
        assert kept_before >= 1, "no point finished in 240 s"
        t0 = time.monotonic()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err[-2000:]
    assert "stopped by a signal" in err
    kept = len(list((out / "points").glob("*.json")))
    assert 1 <= kept < len(SPEC["grid"]["sim.mass_scale"])  # type: ignore[index]
    # a 2-core machine shared by other sessions: the target is 2 s (bench); here, bounded and reported
    assert took < 6.0, f"took {took:.2f} s to stop"
    if sig is signal.SIGTERM:  # the rerun resumes from the kept points and runs only the rest
        rerun = _sweep(spec, out)
        stdout, err = rerun.communicate(timeout=300)
        assert rerun.returncode == 0, err[-2000:]
        outcome = json.loads(stdout)
        assert (outcome["reused"], outcome["ran"]) == (kept, 6 - kept)
