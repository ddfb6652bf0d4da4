"""Endings that lose the recorder: the run stops, the arm is made safe, the summary and the log survive.

Each runs the real CLI in its own process (lock-step, so the outcome does not depend on the
machine's load) and reads back what it left. The disk-full case mounts a small tmpfs (root only;
skipped with the reason otherwise).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest

from hilctl.cli import main
from hilctl.recorder.reader import read_log
from hilctl_drivers.base import DriveState
from hilctl_sim.truth import ArmTruth, TruthRecorder, load_truth

TIMEOUT_S = 300


def _start(out: Path, env: dict[str, str], duration: str = "60") -> subprocess.Popen[str]:
    argv = [
        sys.executable,
        "-m",
        "hilctl",
        "run",
        "sim-nominal",
        "--lockstep",
        "--duration",
        duration,
        "--out",
        str(out),
        "--json",
    ]
    return subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, stdin=subprocess.DEVNULL
    )


def _writer_of(proc: subprocess.Popen[str]) -> psutil.Process:
    """The recorder's writer: the run's child started through multiprocessing's spawn."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        for child in psutil.Process(proc.pid).children():
            try:
                cmdline = child.cmdline()
            except psutil.Error:  # a child that exited (or is a zombie) between the listing and the read
                continue
            if "spawn_main" in " ".join(cmdline):  # not the resource tracker
                return child
        time.sleep(0.05)
    raise AssertionError("no recorder process appeared")


def _finish(proc: subprocess.Popen[str]) -> tuple[dict[str, object], str]:
    try:
        stdout, stderr = proc.communicate(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert stdout.strip(), stderr[-2000:]
    summary = json.loads(stdout)
    assert isinstance(summary, dict)
    return summary, stderr


@pytest.fixture
def private_tmp(tmp_path: Path, hil_env: dict[str, str]) -> Path:
    """The run's TMPDIR: an ending must leave nothing in it."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    hil_env["TMPDIR"] = str(tmp)
    return tmp


def test_a_killed_recorder_is_a_fault_with_a_summary_and_a_readable_log(
    tmp_path: Path, hil_env: dict[str, str], private_tmp: Path
) -> None:
    proc = _start(tmp_path, hil_env)
    writer = _writer_of(proc)
    while sum(f.stat().st_size for f in tmp_path.glob("*.mcap")) < 200_000:  # well into the run
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.05)
    os.kill(writer.pid, signal.SIGKILL)
    summary, stderr = _finish(proc)
    assert proc.returncode == 3, stderr[-2000:]
    assert "recorder" in str(summary["exit_reason"]) and "Traceback" not in stderr
    assert "recorder_failure" in summary
    assert summary["cycles"] > 0  # what was written before the kill is in the summary
    log = read_log(str(summary["log"]))
    assert log.recovered and len(log.cycles) == summary["cycles"]
    assert abs(log.cycles["tau_applied"]).max() <= 40.0
    # nothing the run did after the kill is lost: the control process saved what the rings held,
    # so the fault and the safe state that followed it are in the log, and the last cycles too
    kinds = [(e["kind"], e.get("state"), str(e.get("cause", ""))) for e in log.events]
    fault_at = next(i for i, k in enumerate(kinds) if k[0] == "fault" and "recorder" in k[2])
    assert ("state", "safe", "") in kinds[fault_at:], kinds
    result = log.metadata["hilctl.result"]
    assert result["reason"].endswith("saved by the control process") and int(result["records_written"]) > 0
    assert list(private_tmp.iterdir()) == []


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1.5 MiB tmpfs: a lock-step run fills it within a few seconds of simulated time."""
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1536k,mode=0700", "tmpfs", str(mount)], capture_output=True, text=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip() or done.returncode}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_a_full_disk_stops_the_run_safe_and_names_the_cause(
    small_disk: Path, hil_env: dict[str, str], private_tmp: Path
) -> None:
    proc = _start(small_disk, hil_env)
    summary, stderr = _finish(proc)
    assert proc.returncode == 3, stderr[-2000:]
    assert "disk full" in str(summary["recorder_failure"])
    assert 0 < int(summary["cycles"]) < 60_000  # it stopped long before the duration
    # what fit on the disk stays readable
    log = read_log(str(summary["log"]))
    assert len(log.cycles) == summary["cycles"] and abs(log.cycles["tau_applied"]).max() <= 40.0
    assert main(["analyze", str(summary["log"]), "--json"]) == 0  # analyze reads what fit
    assert list(private_tmp.iterdir()) == [] and not list(small_disk.glob(".*.tmp"))


def test_a_truth_file_on_a_full_disk_is_whole_or_absent(small_disk: Path) -> None:
    filler = small_disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o600)
    try:  # fill the disk, then give back 16 KiB: the truth of 2000 steps (160 KB) does not fit
        with contextlib.suppress(OSError):
            while True:
                os.write(fd, bytes(65536))
        os.ftruncate(fd, os.fstat(fd).st_size - 16384)
    finally:
        os.close(fd)
    truth = TruthRecorder(2)
    state = ArmTruth(0.0, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), (DriveState.ENABLED,) * 2)
    for k in range(2000):
        truth.append(state, k)
    with pytest.raises(OSError):
        truth.save(small_disk / "run.truth.npz")
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]  # no partial file, no temp file
    filler.unlink()
    path = truth.save(small_disk / "run.truth.npz")
    assert path.stat().st_mode & 0o777 == 0o640 and len(load_truth(path)["t_s"]) == 2000
