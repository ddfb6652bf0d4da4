"""No ending leaves a process, a credential or a temporary folder behind (issue 19 item 4).

A realtime deployment (the virtual arm in its own process) is killed with -9 while it runs: the
arm and the recorder's writer notice within a bound, the arm leaves its drives to their watchdogs
(safe-hold, torque-off) and ends, and the run's private folder goes with it. The helpers of
``hilctl.lifetime`` are tested on their own with real processes.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest

from hilctl import lifetime
from hilctl.recorder.reader import read_log
from hilctl_drivers.base import DriveState

LENIENT = ["--set", "watchdogs.link_loss.policy=warn", "--set", "watchdogs.overrun.policy=warn"]
#: the arm's linger (1 s for the drive watchdogs) plus process exit, on a loaded machine
ORPHAN_BOUND_S = 10.0


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A temporary folder with a short path: the bus's sockets inside must fit sun_path (107 bytes)."""
    path = Path(tempfile.mkdtemp(prefix="hilo", dir="/tmp"))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _env(tmp_path: Path, tmp: Path) -> dict[str, str]:
    """A private state folder and temporary folder: what the run leaves there is what we check."""
    env = dict(os.environ, HILCTL_STATE_DIR=str(tmp_path / "state"), TMPDIR=str(tmp))
    env.pop("XDG_RUNTIME_DIR", None)
    return env


def _wait_gone(procs: list[psutil.Process], timeout_s: float) -> list[psutil.Process]:
    _, alive = psutil.wait_procs(procs, timeout=timeout_s)
    return alive


def test_kill_9_of_the_daemon_leaves_no_process_and_no_folder(tmp_path: Path, short_tmp: Path) -> None:
    env = _env(tmp_path, short_tmp)
    out = tmp_path / "logs"
    argv = [sys.executable, "-m", "hilctl", "run", "sim-nominal", "--duration", "60", "--out", str(out), "--json"]
    proc = subprocess.Popen([*argv, *LENIENT], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while sum(p.stat().st_size for p in out.glob("*.mcap")) < 100_000:  # the arm runs, the log grows
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "the deployment did not start"
            time.sleep(0.1)
        children = psutil.Process(proc.pid).children(recursive=True)
        runtime = list(short_tmp.iterdir())
        assert runtime and all(p.stat().st_mode & 0o777 == 0o700 for p in runtime)  # the credentials' folder
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        t0 = time.monotonic()
        alive = _wait_gone(children, ORPHAN_BOUND_S)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not alive, f"left running {took:.1f} s after the kill: {[p.cmdline()[:4] for p in alive]}"
    assert list(short_tmp.iterdir()) == [], "the run's folders stayed behind"
    (truth,) = out.glob("*.truth.npz")
    assert truth.stat().st_mode & 0o777 == 0o640
    states = np.load(truth)["states"]
    assert (states[-1] == DriveState.TORQUE_OFF).all()  # the drives' watchdogs had their time
    (log_path,) = out.glob("*.mcap")
    log = read_log(log_path)
    assert len(log.cycles) > 0 and abs(log.cycles["tau_applied"]).max() <= 40.0
    assert "died" in log.metadata.get("hilctl.result", {}).get("reason", "died")


def test_a_watched_process_is_seen_gone_within_half_a_second() -> None:
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    seen = threading.Event()
    lifetime.watch_process(child.pid, seen.set)
    time.sleep(0.2)
    assert not seen.is_set()
    child.kill()
    t0 = time.monotonic()
    child.wait()
    assert seen.wait(5.0)
    assert time.monotonic() - t0 < 0.5
    gone = threading.Event()
    lifetime.watch_process(child.pid, gone.set)  # already reaped: at once
    assert gone.is_set()


_ORPHAN = """
import os, sys, time
from hilctl.lifetime import die_with_parent
parent = os.getppid()
die_with_parent(parent)
print("armed", flush=True)
time.sleep(60)
"""


def test_die_with_parent_ends_an_orphan_at_once(tmp_path: Path) -> None:
    # a middle process starts the child and is killed: the child gets SIGTERM from the kernel
    middle = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', {_ORPHAN!r}]); time.sleep(60)",
        ],
    )
    try:
        deadline = time.monotonic() + 30
        kids: list[psutil.Process] = []
        while not kids and time.monotonic() < deadline:
            kids = psutil.Process(middle.pid).children()
            time.sleep(0.05)
        time.sleep(1.0)  # the child has armed its death signal (its interpreter started)
        middle.kill()
        middle.wait()
        assert not _wait_gone(kids, 5.0), "the orphan lived on"
    finally:
        if middle.poll() is None:
            middle.kill()


def test_private_folders_of_dead_runs_are_swept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.setattr("tempfile.tempdir", None)
    mine = lifetime.private_dir()
    assert mine.stat().st_mode & 0o777 == 0o700 and mine.parent.stat().st_mode & 0o777 == 0o700
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = mine.parent / f"{dead.stdout.strip()}-123-x"
    stale.mkdir()
    (stale / "host.key").write_text("secret")
    other = mine.parent / "not-ours"
    other.mkdir()
    assert lifetime.sweep_stale(mine.parent) == [stale]
    assert mine.exists() and other.exists() and not stale.exists()
    lifetime.remove_private_dir(mine)
    assert not mine.exists() and mine.parent.exists()  # "not-ours" keeps the runtime folder
    other.rmdir()
    lifetime.remove_private_dir(lifetime.private_dir())
    assert not mine.parent.exists()


def test_a_planted_runtime_folder_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.setattr("tempfile.tempdir", None)
    target = tmp_path / "elsewhere"
    target.mkdir()
    lifetime.runtime_root().symlink_to(target)
    with pytest.raises(PermissionError, match="not a folder of this user"):
        lifetime.private_dir()


def test_the_open_file_limit_is_raised_within_the_hard_limit() -> None:
    soft, hard = (int(x) for x in subprocess.run(
        [sys.executable, "-c", "import resource; from hilctl.lifetime import raise_open_file_limit as r; "
         "r(); print(*resource.getrlimit(resource.RLIMIT_NOFILE))"],
        capture_output=True, text=True, check=True,
        preexec_fn=lambda: __import__("resource").setrlimit(__import__("resource").RLIMIT_NOFILE, (256, 4096)),
    ).stdout.split())  # fmt: skip
    assert (soft, hard) == (4096, 4096)
