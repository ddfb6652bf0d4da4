"""Status files of running and finished deployments, so ``status`` and ``stop`` work across processes.

One JSON file per deployment in the state folder (``$HILCTL_STATE_DIR``, else
``$XDG_STATE_HOME/hilctl``, else ``~/.local/state/hilctl``). The running daemon rewrites its own file
about once a second; a file whose pid is gone while it says "running" is reported as "dead".
"""

from __future__ import annotations

import json
import os
import secrets
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import psutil

from hilctl.exceptions import DeploymentError

LIVE_STATES = ("starting", "running", "stopping")
PID_REUSE_SLACK_S = 5.0  # a process created this long after the deployment started is another one


def state_dir() -> Path:
    if env := os.environ.get("HILCTL_STATE_DIR"):
        return Path(env)
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "hilctl"


def new_deployment_id(profile_name: str) -> str:
    """Sortable, unique and readable: ``sim-nominal-20261213-124501-3f9a``."""
    return f"{profile_name}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}"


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

    def alive(self) -> bool:
        """The deployment's process still runs (not a zombie, not a later process with its pid)."""
        if self.state not in LIVE_STATES:
            return False
        try:
            proc = psutil.Process(self.pid)
            if proc.create_time() > self.started_unix_s + PID_REUSE_SLACK_S:
                return False
            return bool(proc.status() != psutil.STATUS_ZOMBIE)
        except psutil.NoSuchProcess:
            return False


def _path(deployment_id: str) -> Path:
    return state_dir() / f"{deployment_id}.json"


def write_status(status: DeploymentStatus) -> None:
    """Atomic replace, so a reader never sees half a file."""
    folder = state_dir()
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{status.id}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(asdict(status)))
    os.replace(tmp, _path(status.id))


def create_status(status: DeploymentStatus) -> bool:
    """Write the first status of a deployment unless one exists (the daemon may have been first)."""
    folder = state_dir()
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{status.id}.{os.getpid()}.new"
    tmp.write_text(json.dumps(asdict(status)))
    try:
        os.link(tmp, _path(status.id))  # atomic create-if-absent: readers never see half a file
    except FileExistsError:
        return False
    finally:
        tmp.unlink()
    return True


def read_status(deployment_id: str) -> DeploymentStatus:
    try:
        raw = json.loads(_path(deployment_id).read_text())
    except FileNotFoundError:
        raise DeploymentError(f"no deployment with id {deployment_id!r} (looked in {state_dir()})") from None
    except json.JSONDecodeError as exc:
        raise DeploymentError(f"status file of {deployment_id!r} is unreadable: {exc}") from exc
    status = DeploymentStatus(**raw)
    if status.state in LIVE_STATES and not status.alive():
        status.state = "dead"
    return status


def list_statuses() -> list[DeploymentStatus]:
    folder = state_dir()
    if not folder.is_dir():
        return []
    return [read_status(p.stem) for p in sorted(folder.glob("*.json"))]
