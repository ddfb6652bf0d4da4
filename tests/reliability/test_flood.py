"""A connection flood from another user (issue 19 item 4): the deployment still starts, nothing stays.

A realtime deployment (the default: the virtual arm in its own process on the kernel-socket bus in
a 0700 folder) starts while a process running as ``nobody`` churns 2,000 connection attempts on
everything the deployment exposes: every datagram socket in its folder and every loopback TCP
listener of its processes (none by default), at most ``FLOOD_S`` long. The run must start, end
as a run ends (0, or 3 when a loaded machine stalls it past a drive watchdog; never 4 "did not
start"), and leave no process behind. Skipped when this user cannot become ``nobody``.
"""

from __future__ import annotations

import json
import os
import pwd
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from hilctl.recorder.reader import read_log

ATTEMPTS = 2000
FLOOD_S = 20

#: the flooder: imports everything first, then drops to the other user, then churns
_FLOODER = """
import errno, json, os, socket, sys, time
uid, gid, attempts, limit_s = (int(x) for x in sys.argv[1:5])
unix, tcp = json.loads(sys.argv[5]), json.loads(sys.argv[6])
os.setgroups([]); os.setgid(gid); os.setuid(uid)
counts = {"attempts": 0, "delivered": 0, "connected": 0, "refused": 0}
t0 = time.monotonic()
targets = [("unix", p) for p in unix] + [("tcp", port) for port in tcp] or [("unix", "")]
while counts["attempts"] < attempts and time.monotonic() - t0 < limit_s:
    kind, where = targets[counts["attempts"] % len(targets)]
    counts["attempts"] += 1
    try:
        if kind == "unix":
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
                s.sendto(bytes(16), where)
            counts["delivered"] += 1
        else:
            with socket.socket() as s:
                s.settimeout(0.5)
                s.connect(("127.0.0.1", where))
            counts["connected"] += 1
    except OSError:
        counts["refused"] += 1
print(json.dumps(counts))
"""


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A short TMPDIR (the bus's socket paths must fit 107 bytes) that only this test uses."""
    path = Path(tempfile.mkdtemp(prefix="hilf", dir="/tmp"))
    os.chmod(path, 0o755)  # like /tmp: the other user may look, the run's own folder is 0700
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _exposed(run: psutil.Process, folder: Path) -> tuple[list[str], list[int]]:
    """The deployment's datagram sockets (in its folder) and its processes' loopback TCP listeners."""
    unix = [str(p) for p in folder.rglob("*.sock")]
    tcp = []
    for proc in [run, *run.children(recursive=True)]:
        try:
            tcp += [c.laddr.port for c in proc.net_connections("tcp") if c.status == psutil.CONN_LISTEN]
        except psutil.Error:
            continue
    return unix, tcp


def test_a_flood_from_another_user_neither_stops_a_start_nor_leaves_a_process(tmp_path: Path, short_tmp: Path) -> None:
    if os.getuid() != 0:
        pytest.skip("becoming another user needs root")
    nobody = pwd.getpwnam("nobody")
    env = dict(os.environ, HILCTL_STATE_DIR=str(tmp_path / "state"), TMPDIR=str(short_tmp))
    env.pop("XDG_RUNTIME_DIR", None)
    out = tmp_path / "logs"
    lenient = ["--set", "watchdogs.link_loss.policy=warn", "--set", "watchdogs.overrun.policy=warn"]
    argv = [sys.executable, "-m", "hilctl", "run", "sim-nominal", "--duration", "4", "--out", str(out), "--json"]
    run = subprocess.Popen([*argv, *lenient], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    flooder: subprocess.Popen[str] | None = None
    try:
        deadline = time.monotonic() + 60
        unix: list[str] = []
        while not unix and time.monotonic() < deadline and run.poll() is None:  # the arm's bus is up
            unix, tcp = _exposed(psutil.Process(run.pid), short_tmp)
            time.sleep(0.02)
        assert unix, "the deployment's bus never appeared"
        descendants = psutil.Process(run.pid).children(recursive=True)
        flooder = subprocess.Popen(
            [
                sys.executable,
                "-c",
                _FLOODER,
                *map(str, (nobody.pw_uid, nobody.pw_gid, ATTEMPTS, FLOOD_S)),
                json.dumps(unix),
                json.dumps(tcp),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        stdout, stderr = run.communicate(timeout=180)
        flood_out, _ = flooder.communicate(timeout=FLOOD_S + 30)
    finally:
        for proc in (run, flooder):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    counts = json.loads(flood_out)
    assert counts["attempts"] == ATTEMPTS, counts  # the whole flood ran, within FLOOD_S
    assert counts["delivered"] == 0, counts  # the 0700 folder keeps every datagram out
    assert run.returncode in (0, 3), stderr[-2000:]
    summary = json.loads(stdout)
    assert summary["cycles"] > 0
    log = read_log(str(summary["log"]))
    assert any(e["kind"] == "state" and e.get("state") == "enabled" for e in log.events)
    assert not psutil.wait_procs(descendants, timeout=10)[1], "a process of the run stayed behind"
    assert list(short_tmp.iterdir()) == []
