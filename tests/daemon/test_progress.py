"""The run's progress reaches the caller from the status thread: the control loop only hands numbers over."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from hilctl.daemon import registry
from hilctl.daemon.deployment import PROGRESS_S, _StatusPublisher


def test_progress_lines_and_the_status_file_come_from_the_status_thread(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HILCTL_STATE_DIR", str(tmp_path / "state"))
    calls: list[tuple[str, int, float, float, float]] = []

    def progress(cycles: int, t_s: float, duration_s: float, worst_error_rad: float) -> None:
        calls.append((threading.current_thread().name, cycles, t_s, duration_s, worst_error_rad))

    status = registry.DeploymentStatus(id="progress-1", profile="p", state="running", pid=1, log="x.mcap")
    publisher = _StatusPublisher(status, progress, 20.0)
    publisher.start()
    try:
        publisher.update(100, 0.1, 0.002)  # what the loop does every 100 cycles: two stores
        deadline = time.monotonic() + 30 * PROGRESS_S  # a loaded machine may wake the thread late
        while not calls and time.monotonic() < deadline:
            time.sleep(PROGRESS_S / 5)
        publisher.update(200, 0.2, 0.003)
        while len(calls) < 2 and time.monotonic() < deadline:
            time.sleep(PROGRESS_S / 5)
    finally:
        publisher.finish("finished", 0, "completed")
    # one line per update, from the side thread, never the caller's (the loop's)
    assert calls == [("hilctl-status", 100, 0.1, 20.0, 0.002), ("hilctl-status", 200, 0.2, 20.0, 0.003)]
    assert registry.read_status("progress-1").cycles == 200
