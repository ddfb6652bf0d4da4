"""Status files of running and finished deployments, so ``status`` and ``stop`` work across processes.

One JSON file per deployment in the state folder (``$HILCTL_STATE_DIR``, else
``$XDG_STATE_HOME/hilctl``, else ``~/.local/state/hilctl``). The running daemon rewrites its own file
about once a second; a file whose pid is gone while it says "running" is reported as "dead".

The folder is trusted for nothing (``stop`` sends signals on what it reads, and a root daemon writes
into it):

- ids are checked against ``ID_PATTERN`` before any path is built (no separators, no leading dot);
- the folder is ours and 0700 (tightened when we own it, refused when we do not); files are 0600;
- writes go to a fresh ``mkstemp`` file (O_EXCL, never a planted symlink) and are renamed into place;
- reads refuse symlinks, non-regular and foreign files and parse strictly (pydantic); a listing skips
  a bad file with a warning instead of failing for every deployment;
- a pid counts as the deployment's only when the process has the recorded start time, our uid, a
  ``hilctl run`` command line, and either names this id (``--id``) or holds this id's lock file
  open (``claim``: only the run itself can), so a planted status file cannot aim ``stop`` at a
  foreground run of another id;
- one run per id: ``claim`` takes an exclusive ``flock`` on ``ID.lock`` for the run's lifetime.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import math
import os
import re
import secrets
import stat
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import psutil
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hilctl.exceptions import (
    DeploymentError,
    DeploymentIdError,
    StatusFileError,
    UnknownDeploymentError,
)

LIVE_STATES = ("starting", "running", "stopping")
ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
"""A deployment id: a file-name stem with no separator and no leading dot (so no ``..``)."""
STATUS_MAX_BYTES = 64 * 1024  # a status file is a few hundred bytes; anything bigger is not ours
REASON_MAX_CHARS = 4096  # an end reason longer than this is cut when written
CREATE_TIME_TOLERANCE_S = 1.0  # psutil's start time is boot time + clock ticks: stable to 10 ms
_NAME_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")

State = Literal["starting", "running", "stopping", "stopped", "finished", "fault", "error", "dead"]


def state_dir() -> Path:
    if env := os.environ.get("HILCTL_STATE_DIR"):
        return Path(env)
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "hilctl"


def check_id(deployment_id: str) -> str:
    """``deployment_id`` unchanged, or ``DeploymentIdError`` (before any path is built from it)."""
    if not ID_PATTERN.fullmatch(deployment_id):
        raise DeploymentIdError(
            f"{deployment_id!r} is not a deployment id (letters, digits, '_', '.', '-'; "
            "no path separators, no leading dot, at most 128 characters)"
        )
    return deployment_id


def new_deployment_id(profile_name: str) -> str:
    """Sortable, unique and readable: ``sim-nominal-20261213-124501-3f9a`` (unsafe characters -> '-')."""
    stem = _NAME_UNSAFE.sub("-", profile_name).strip("-.")[:80] or "deployment"
    return check_id(f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}")


def _is_hilctl_run(cmdline: list[str], deployment_id: str) -> bool:
    """``hilctl run ...`` (the console script, or ``python -m hilctl``), naming this id if it has ``--id``."""
    if not cmdline:
        return False
    args: list[str] | None = None
    if os.path.basename(cmdline[0]) == "hilctl":
        args = cmdline[1:]
    elif os.path.basename(cmdline[0]).startswith("python") and len(cmdline) >= 2:
        if os.path.basename(cmdline[1]) == "hilctl":
            args = cmdline[2:]
        elif cmdline[1] == "-m" and len(cmdline) >= 3 and cmdline[2] in ("hilctl", "hilctl.cli", "hilctl.__main__"):
            args = cmdline[3:]
    if not args or args[0] != "run":
        return False
    if "--id" in args:
        at = args.index("--id")
        return at + 1 < len(args) and args[at + 1] == deployment_id
    return True


def _names_id(cmdline: list[str], deployment_id: str) -> bool:
    """The command line carries ``--id deployment_id`` (``start`` always passes it)."""
    return any(a == "--id" and b == deployment_id for a, b in itertools.pairwise(cmdline))


def _lock_path(deployment_id: str) -> Path:
    return state_dir() / f"{check_id(deployment_id)}.lock"


def _holds_lock(proc: psutil.Process, deployment_id: str) -> bool:
    """The process has this id's lock file open: a file only the run itself keeps open."""
    lock = str(_lock_path(deployment_id))
    return any(f.path == lock for f in proc.open_files())


def claim(deployment_id: str) -> int:
    """This id's lock for the whole run (a descriptor to keep open): ``DeploymentIdError`` when
    another live run holds it. Also what proves a foreground run's identity to ``stop``."""
    path = _lock_path(deployment_id)
    _own_dir(path.parent, create=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DeploymentIdError(
                f"deployment id {deployment_id!r} is in use by a running deployment; choose another --id"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path, follow_symlinks=False).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # a run that ended removed the file between our open and our lock: again


def release(deployment_id: str, fd: int) -> None:
    """Give up the id (``claim``'s descriptor): the lock file goes, then the lock."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(_lock_path(deployment_id))
    os.close(fd)


@dataclass
class DeploymentStatus:
    """What ``hilctl status --json`` prints for one deployment."""

    id: str
    profile: str
    state: str
    pid: int
    log: str
    cycles: int = 0
    started_unix_s: float = field(default_factory=time.time)
    exit_code: int | None = None
    reason: str = ""
    # the pid's process start time (psutil), filled on the first write: tells a reused pid apart
    pid_create_time: float | None = None

    def process(self) -> psutil.Process | None:
        """The pid's process when it verifiably is this deployment (start time, uid, command line)."""
        if self.pid_create_time is None or self.pid <= 0:
            return None
        try:
            proc = psutil.Process(self.pid)
            with proc.oneshot():
                if abs(proc.create_time() - self.pid_create_time) > CREATE_TIME_TOLERANCE_S:
                    return None
                if proc.uids().real != os.getuid() or proc.status() == psutil.STATUS_ZOMBIE:
                    return None
                cmdline = proc.cmdline()
                if self.pid != os.getpid() and not (
                    _is_hilctl_run(cmdline, self.id) and (_names_id(cmdline, self.id) or _holds_lock(proc, self.id))
                ):
                    return None
            return proc
        except (psutil.Error, OSError):  # gone, or not ours to inspect
            return None

    def alive(self) -> bool:
        """The deployment's process still runs (not a zombie, not another process with its pid)."""
        return self.state in LIVE_STATES and self.process() is not None

    def terminate(self) -> bool:
        """SIGTERM the deployment (a clean stop) if its pid is verifiably it; False when it is not running.

        psutil re-checks the process identity at the signal, so a pid reused since the check is spared.
        """
        proc = self.process() if self.state in LIVE_STATES else None
        if proc is None or proc.pid == os.getpid():
            return False
        try:
            proc.terminate()
        except psutil.NoSuchProcess:
            return False
        return True


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be finite")
    return v


class _StatusFile(BaseModel):
    """The on-disk schema: strict types, no unknown keys, bounded strings."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    id: Annotated[str, Field(pattern=ID_PATTERN.pattern)]
    profile: Annotated[str, Field(max_length=256)]
    state: State
    pid: Annotated[int, Field(ge=1, le=2**22)]  # Linux pid_max is at most 2^22
    log: Annotated[str, Field(max_length=4096)]
    cycles: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    started_unix_s: Annotated[float, Field(ge=0, le=1e11, allow_inf_nan=False)] = 0.0
    exit_code: Annotated[int, Field(ge=-255, le=255)] | None = None
    reason: Annotated[str, Field(max_length=REASON_MAX_CHARS)] = ""
    pid_create_time: Annotated[float, Field(ge=0, le=1e11, allow_inf_nan=False)] | None = None


def _own_dir(folder: Path, create: bool) -> bool:
    """The state folder exists (created when asked), is ours and 0700; False when absent."""
    if create:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        return False
    if not stat.S_ISDIR(st.st_mode):
        raise DeploymentError(f"state folder {folder} is not a directory")
    if st.st_uid != os.getuid():
        raise DeploymentError(f"state folder {folder} belongs to uid {st.st_uid}, not to this user: refused")
    if st.st_mode & 0o077:
        os.chmod(folder, 0o700)  # ours, made by an older hilctl or a umask: tighten it
    return True


def _path(deployment_id: str) -> Path:
    return state_dir() / f"{check_id(deployment_id)}.json"


def _fill_create_time(status: DeploymentStatus) -> None:
    if status.pid_create_time is None:
        with contextlib.suppress(psutil.Error):  # already gone: the file will read as dead
            status.pid_create_time = psutil.Process(status.pid).create_time()


def _write_temp(folder: Path, status: DeploymentStatus) -> str:
    """A fresh 0600 file (O_EXCL, random name) holding the status; its path."""
    _fill_create_time(status)
    fields = asdict(status)
    fields["reason"] = fields["reason"][:REASON_MAX_CHARS]  # a long error text must not fail the write
    text = _StatusFile.model_validate(fields).model_dump_json()
    fd, tmp = tempfile.mkstemp(prefix=f".{status.id}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def write_status(status: DeploymentStatus) -> None:
    """Atomic replace, so a reader never sees half a file (and a planted symlink is replaced, not followed)."""
    final = _path(status.id)
    _own_dir(final.parent, create=True)
    tmp = _write_temp(final.parent, status)
    try:
        os.replace(tmp, final)
    except BaseException:
        os.unlink(tmp)
        raise


def create_status(status: DeploymentStatus) -> bool:
    """Write the first status of a deployment unless one exists (the daemon may have been first)."""
    final = _path(status.id)
    _own_dir(final.parent, create=True)
    tmp = _write_temp(final.parent, status)
    try:
        os.link(tmp, final)  # atomic create-if-absent: readers never see half a file
    except FileExistsError:
        return False
    finally:
        os.unlink(tmp)
    return True


def open_output(deployment_id: str) -> int:
    """A new 0600 file ``ID.out`` for a background run's console (O_EXCL|O_NOFOLLOW); its descriptor."""
    path = _path(deployment_id).with_suffix(".out")
    _own_dir(path.parent, create=True)
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)


def _read_file(path: Path) -> bytes:
    """The bytes of a regular file of ours, without following a symlink or blocking on a FIFO."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise StatusFileError(f"{path}: cannot open ({exc.strerror}; a symlink is refused)") from exc
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):  # before fdopen: a folder named X.json must not raise IsADirectoryError
        os.close(fd)
        raise StatusFileError(f"{path}: not a regular file")
    with os.fdopen(fd, "rb") as f:
        if st.st_uid != os.getuid():
            raise StatusFileError(f"{path}: belongs to uid {st.st_uid}, not to this user")
        if st.st_mode & 0o022:
            raise StatusFileError(f"{path}: writable by others (mode {stat.S_IMODE(st.st_mode):o})")
        data = f.read(STATUS_MAX_BYTES + 1)
    if len(data) > STATUS_MAX_BYTES:
        raise StatusFileError(f"{path}: larger than {STATUS_MAX_BYTES} bytes")
    return data


def read_status(deployment_id: str) -> DeploymentStatus:
    """The status of one deployment; ``UnknownDeploymentError`` when none has that id."""
    path = _path(deployment_id)
    try:
        if not _own_dir(path.parent, create=False):
            raise FileNotFoundError(path)
        raw = _read_file(path)
    except FileNotFoundError:
        raise UnknownDeploymentError(f"no deployment with id {deployment_id!r} (looked in {state_dir()})") from None
    try:
        parsed = _StatusFile.model_validate_json(raw)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        where = ".".join(str(x) for x in first["loc"]) or "file"
        raise StatusFileError(f"{path}: malformed status file: {where}: {first['msg']}") from exc
    if parsed.id != deployment_id:
        raise StatusFileError(f"{path}: says id {parsed.id!r}, not {deployment_id!r}")
    status = DeploymentStatus(**parsed.model_dump())
    if status.state in LIVE_STATES and not status.alive():
        status.state = "dead"
    return status


def scan_statuses() -> tuple[list[DeploymentStatus], list[str]]:
    """Every readable status, and one warning per file skipped (malformed, foreign, not an id)."""
    folder = state_dir()
    if not _own_dir(folder, create=False):
        return [], []
    statuses: list[DeploymentStatus] = []
    skipped: list[str] = []
    for p in sorted(folder.glob("*.json")):
        if p.is_symlink() or not p.is_file():  # a folder, FIFO or link named X.json: never opened
            skipped.append(f"skipped {p.name}: " + ("a symlink" if p.is_symlink() else "not a regular file"))
            continue
        try:
            statuses.append(read_status(p.stem))
        except UnknownDeploymentError:
            continue  # removed while listing
        except DeploymentError as exc:
            skipped.append(f"skipped {p.name}: {exc}")
    return statuses, skipped


def list_statuses() -> list[DeploymentStatus]:
    """Every readable status (bad files are left out; ``scan_statuses`` says which)."""
    return scan_statuses()[0]
