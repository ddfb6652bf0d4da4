"""State and inputs (issue 19 item 8): what the state folder, a second run and a profile can do.

Real ``hilctl`` processes (lock-step runs: their outcome does not depend on the machine's load).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from hilctl.cli import main
from tests.daemon.conftest import hilctl


def _run(out: Path, env: dict[str, str], *extra: str, duration: str = "600") -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "hilctl", "run", "sim-nominal", "--lockstep", "--duration", duration]
    return subprocess.Popen(
        [*argv, "--out", str(out), "--json", *extra],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
    )


def _running(env: dict[str, str], timeout_s: float = 120) -> dict[str, object]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        proc = hilctl("status", "--json", env=env)
        live = [s for s in json.loads(proc.stdout or "[]") if s["state"] == "running"]
        if live:
            return dict(live[0])
        time.sleep(0.2)
    raise AssertionError("no run reached running")


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.communicate(timeout=60)


def test_folders_and_fifos_named_like_status_files_are_skipped(hil_env: dict[str, str]) -> None:
    state = Path(hil_env["HILCTL_STATE_DIR"])
    state.mkdir(mode=0o700)
    (state / "X.json").mkdir()
    os.mkfifo(state / "fifo.json")
    for argv in (["status"], ["stop", "--all"]):
        done = hilctl(*argv, env=hil_env, timeout=60)
        assert done.returncode == 0, done.stderr
        assert "skipped X.json: not a regular file" in done.stderr and "skipped fifo.json" in done.stderr
    done = hilctl("stop", "X", env=hil_env, timeout=60)
    assert done.returncode == 1 and "not a regular file" in done.stderr


def test_a_planted_status_file_cannot_stop_a_foreground_run(tmp_path: Path, hil_env: dict[str, str]) -> None:
    run = _run(tmp_path, hil_env)  # no --id on its command line
    try:
        real = _running(hil_env)
        pid = int(str(real["pid"]))
        planted = dict(real, id="planted", pid_create_time=psutil.Process(pid).create_time())
        (Path(hil_env["HILCTL_STATE_DIR"]) / "planted.json").write_text(json.dumps(planted))
        os.chmod(Path(hil_env["HILCTL_STATE_DIR"]) / "planted.json", 0o600)
        done = hilctl("stop", "planted", env=hil_env, timeout=60)
        assert done.returncode == 0 and "is not running" in done.stdout, done.stdout + done.stderr
        time.sleep(0.5)
        assert run.poll() is None, "the planted file stopped the run"
        # its own status names it: the run holds its id's lock, which proves it
        done = hilctl("stop", str(real["id"]), env=hil_env, timeout=120)
        assert done.returncode == 0 and "stopped" in done.stdout, done.stdout + done.stderr
        assert run.wait(60) == 0
    finally:
        _stop(run)


def test_two_runs_cannot_share_an_id_or_a_log(tmp_path: Path, hil_env: dict[str, str]) -> None:
    first = _run(tmp_path, hil_env, "--id", "same-1")
    try:
        _running(hil_env)
        second = _run(tmp_path, hil_env, "--id", "same-1", duration="1")
        _, err = second.communicate(timeout=120)
        assert second.returncode == 1 and "in use" in err, err[-2000:]
        assert first.poll() is None
    finally:
        _stop(first)
    # the id is free again, but its log is not overwritten
    again = _run(tmp_path, hil_env, "--id", "same-1", duration="1")
    _, err = again.communicate(timeout=120)
    assert again.returncode == 1 and "exists" in err, err[-2000:]


def test_lockstep_validates_the_link_it_replaces(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc = main(["run", "sim-nominal", "--lockstep", "--out", str(tmp_path), "--set", "link.listen=[tcp/0.0.0.0:7447]"])
    assert rc == 1 and "link.listen" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("arm.model.m2_kg=5.0e-324", "arm.model.m2_kg"),
        ("arm.model.l1_m=1e-308", "arm.model.l1_m"),
        ("arm.model.m1_kg=5e-324", "arm.model.m1_kg"),
        ("arm.model.g_m_s2=-9.8", "arm.model.g_m_s2"),
        ("sim.mass_scale=1e-300", "sim.mass_scale"),
        ("sim.length_scale=0", "sim.length_scale"),
        ("sim.timestep_s=1e-300", "sim.timestep_s"),
        ("sim.true_model={m2_kg: 1e-9}", "sim.true_model.m2_kg"),
        ("deployment.rate_hz=" + "9" * 5000, "deployment.rate_hz"),
        ("sim.seed=" + "9" * 5000, "sim.seed"),
    ],
)
def test_every_numeric_input_error_exits_1_naming_its_field(
    override: str, field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["validate", "sim-nominal", "--set", override]) == 1
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err
