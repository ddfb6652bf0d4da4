"""The state folder trusts nothing: planted, malformed and symlinked files, ids with paths, modes."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from hilctl.cli import main
from hilctl.daemon import registry
from hilctl.exceptions import DeploymentIdError, UnknownDeploymentError
from hilctl.exit_codes import EXIT_INPUT, EXIT_OK


@pytest.fixture
def state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "state"
    monkeypatch.setenv("HILCTL_STATE_DIR", str(folder))
    return folder


@pytest.fixture
def bystander() -> Iterator[subprocess.Popen[bytes]]:
    """An unrelated process of ours that nothing in hilctl may signal."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield proc
    proc.kill()
    proc.wait()


def _plant(folder: Path, dep_id: str, **fields: object) -> Path:
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    body = {"id": dep_id, "profile": "p", "state": "running", "pid": 1, "log": "", **fields}
    path = folder / f"{dep_id}.json"
    path.write_text(json.dumps(body))
    path.chmod(0o600)
    return path


def test_planted_status_never_signals_an_unrelated_process(
    state: Path, bystander: subprocess.Popen[bytes], capsys: pytest.CaptureFixture[str]
) -> None:
    created = psutil.Process(bystander.pid).create_time()
    # every field an attacker can know, the start time included: the command line still tells
    _plant(state, "evil-1", pid=bystander.pid, started_unix_s=created, pid_create_time=created)
    _plant(state, "evil-2", pid=bystander.pid, started_unix_s=time.time())  # old-style file, no start time
    assert main(["stop", "--all", "--timeout", "1"]) == EXIT_OK
    assert main(["stop", "evil-1", "--timeout", "1"]) == EXIT_OK
    time.sleep(0.2)
    assert bystander.poll() is None, "stop signalled a process that is not a deployment"
    assert main(["status", "--json"]) == EXIT_OK
    out = capsys.readouterr().out
    assert {s["state"] for s in json.loads(out[out.rindex("[\n") :])} == {"dead"}


def test_a_reused_pid_is_not_the_deployment(state: Path) -> None:
    me = psutil.Process()
    good = registry.DeploymentStatus(id="me-1", profile="p", state="running", pid=me.pid, log="")
    registry.write_status(good)
    assert registry.read_status("me-1").state == "running"  # our own process, start time recorded
    _plant(state, "me-2", pid=me.pid, pid_create_time=me.create_time() - 100)
    assert registry.read_status("me-2").state == "dead"


@pytest.mark.parametrize(
    "cmdline, ok",
    [
        (["/usr/bin/python3", "-m", "hilctl", "run", "p.yaml", "--id", "d-1", "--json"], True),
        (["/usr/bin/python3", "-m", "hilctl", "run", "p.yaml", "--id", "d-2"], False),
        (["/venv/bin/python", "/venv/bin/hilctl", "run"], True),
        (["/venv/bin/hilctl", "status"], False),
        (["/usr/bin/sleep", "hilctl", "run"], False),
        (["python3", "-c", "hilctl run --id d-1"], False),
    ],
)
def test_command_line_must_be_this_deployments_run(cmdline: list[str], ok: bool) -> None:
    assert registry._is_hilctl_run(cmdline, "d-1") is ok


@pytest.mark.parametrize("bad", ["../evil", "a/b", "/etc/passwd", "..", ".hidden", "", "a\x00b", "x" * 200])
def test_ids_with_paths_are_refused_with_exit_1(state: Path, bad: str, tmp_path: Path) -> None:
    with pytest.raises(DeploymentIdError):
        registry.read_status(bad)
    if bad and "\x00" not in bad:
        assert main(["stop", bad, "--timeout", "1"]) == EXIT_INPUT
        assert main(["status", bad]) == EXIT_INPUT


def test_stop_outside_the_folder_is_not_followed(state: Path, bystander: subprocess.Popen[bytes]) -> None:
    created = psutil.Process(bystander.pid).create_time()
    _plant(state.parent, "evil", pid=bystander.pid, pid_create_time=created)  # next to the folder
    state.mkdir(mode=0o700)
    assert main(["stop", "../evil", "--timeout", "1"]) == EXIT_INPUT
    assert bystander.poll() is None


def test_unknown_id_exits_1(state: Path) -> None:
    assert main(["stop", "nosuchid"]) == EXIT_INPUT
    assert main(["status", "nosuchid"]) == EXIT_INPUT
    with pytest.raises(UnknownDeploymentError):
        registry.read_status("nosuchid")
    assert main(["stop"]) == EXIT_INPUT


def test_symlinks_at_temp_and_status_names_are_not_followed(state: Path, tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_text("precious")
    state.mkdir(mode=0o700)
    dep_id = "sym-1"
    # the names the old code wrote through, and the status file itself
    for name in (f".{dep_id}.{os.getpid()}.tmp", f".{dep_id}.{os.getpid()}.new"):
        (state / name).symlink_to(victim)
    status = registry.DeploymentStatus(id=dep_id, profile="p", state="running", pid=os.getpid(), log="")
    registry.write_status(status)
    assert victim.read_text() == "precious"
    (state / "sym-2.json").symlink_to(victim)
    assert (
        registry.create_status(
            registry.DeploymentStatus(id="sym-2", profile="p", state="starting", pid=os.getpid(), log="")
        )
        is False
    )
    registry.write_status(registry.DeploymentStatus(id="sym-2", profile="p", state="running", pid=os.getpid(), log=""))
    assert victim.read_text() == "precious"
    assert not (state / "sym-2.json").is_symlink()


def test_a_symlinked_status_file_is_skipped(state: Path, tmp_path: Path) -> None:
    target = _plant(tmp_path, "elsewhere", state="finished")
    state.mkdir(mode=0o700)
    (state / "elsewhere.json").symlink_to(target)
    statuses, skipped = registry.scan_statuses()
    assert statuses == [] and len(skipped) == 1 and "symlink" in skipped[0]


@pytest.mark.parametrize(
    "body",
    [
        "{not json",
        "[]",
        '{"id": "bad-1"}',
        json.dumps({"id": "bad-1", "profile": "p", "state": "running", "pid": "12", "log": ""}),
        json.dumps({"id": "bad-1", "profile": "p", "state": "running", "pid": 12, "log": "", "extra": 1}),
        json.dumps({"id": "other", "profile": "p", "state": "running", "pid": 12, "log": ""}),
        json.dumps({"id": "bad-1", "profile": "p", "state": "running", "pid": -1, "log": ""}),
        json.dumps({"id": "bad-1", "profile": "p", "state": "exploded", "pid": 12, "log": ""}),
        "x" * (registry.STATUS_MAX_BYTES + 10),
    ],
)
def test_one_malformed_file_is_skipped_not_fatal(state: Path, body: str, capsys: pytest.CaptureFixture[str]) -> None:
    registry.write_status(registry.DeploymentStatus(id="good-1", profile="p", state="finished", pid=1, log=""))
    (state / "bad-1.json").write_text(body)
    (state / "bad-1.json").chmod(0o600)
    assert main(["status", "--json"]) == EXIT_OK
    captured = capsys.readouterr()
    assert [s["id"] for s in json.loads(captured.out)] == ["good-1"]
    assert "skipped bad-1.json" in captured.err
    assert main(["stop", "--all"]) == EXIT_OK


def test_modes_are_private(state: Path, tmp_path: Path) -> None:
    state.mkdir(mode=0o755)
    state.chmod(0o755)  # as an older hilctl (or a umask) left it
    registry.write_status(registry.DeploymentStatus(id="m-1", profile="p", state="finished", pid=1, log=""))
    assert stat.S_IMODE(state.stat().st_mode) == 0o700
    assert stat.S_IMODE((state / "m-1.json").stat().st_mode) == 0o600
    fd = registry.open_output("m-1")
    os.close(fd)
    assert stat.S_IMODE((state / "m-1.out").stat().st_mode) == 0o600
    with pytest.raises(FileExistsError):
        registry.open_output("m-1")  # O_EXCL: never reuses (or follows) an existing name
    assert [p.name for p in state.iterdir() if p.name.endswith(".tmp")] == []


def test_group_writable_status_file_is_refused(state: Path) -> None:
    path = _plant(state, "gw-1", state="finished")
    path.chmod(0o666)
    statuses, skipped = registry.scan_statuses()
    assert statuses == [] and "writable by others" in skipped[0]


def test_new_ids_are_safe_from_odd_profile_names() -> None:
    for name in ("my profile", "../x", ".hidden", "ü", ""):
        registry.check_id(registry.new_deployment_id(name))


def test_a_long_end_reason_is_cut_not_fatal(state: Path) -> None:
    status = registry.DeploymentStatus(
        id="long-1", profile="p", state="error", pid=1, log="", reason="error: " + "x" * 10_000
    )
    registry.write_status(status)
    assert len(registry.read_status("long-1").reason) == registry.REASON_MAX_CHARS
