"""What every process of a run does so that no ending, kill -9 included, leaves something behind.

- ``raise_open_file_limit``: the soft ``RLIMIT_NOFILE`` up to the hard limit, so a flood of
  connections on a listener meets the transport's own bounds before the process runs out of files.
- ``die_with_parent`` / ``watch_process``: a child that outlives its parent notices at once (the
  kernel's ``PR_SET_PDEATHSIG``, or a pidfd that becomes readable when the process exits): no
  polling of ``/proc``, which can itself fail with "too many open files".
- ``private_dir``: a run's credentials and temporary files go in a fresh 0700 folder inside this
  user's runtime folder; each new run removes the folders whose creating process is gone, so a
  run killed with -9 leaves nothing there for long, and the folder itself goes once it is empty.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import resource
import select
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

import psutil

_PR_SET_PDEATHSIG = 1
#: private folders are named ``<pid>-<start time in centiseconds>-<random>``: short, because a
#: socket inside one must fit ``sun_path`` (107 bytes)
_SEP = "-"


def raise_open_file_limit() -> int:
    """Raise the soft open-file limit to the hard one (never above it); the limit now in force."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = hard if hard != resource.RLIM_INFINITY else max(soft, 1 << 20)
    if soft == resource.RLIM_INFINITY or soft >= target:
        return soft
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        return target
    return soft


def die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> None:
    """Have the kernel send ``sig`` to this process when its parent exits (Linux ``PR_SET_PDEATHSIG``).

    If the parent is already gone (it died before this call), ``sig`` is sent at once.
    """
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), sig)


def watch_process(pid: int, on_exit: Callable[[], None], name: str = "process-watch") -> None:
    """Call ``on_exit`` from a daemon thread the moment process ``pid`` exits (at once if it is gone).

    One pidfd, opened now and waited on with ``poll``: nothing is opened while watching.
    """
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        on_exit()
        return

    def _wait() -> None:
        try:
            poller = select.poll()
            poller.register(fd, select.POLLIN)
            while not poller.poll():
                pass
        finally:
            os.close(fd)
        on_exit()

    threading.Thread(target=_wait, name=name, daemon=True).start()


def runtime_root() -> Path:
    """This user's folder for run-time files: ``$XDG_RUNTIME_DIR/hilctl`` or ``$TMPDIR/hilctl-<uid>``."""
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isdir(xdg) and os.stat(xdg).st_uid == os.getuid():
        return Path(xdg) / "hilctl"
    return Path(tempfile.gettempdir()) / f"hilctl-{os.getuid()}"


def _own_root(root: Path) -> None:
    """``root`` exists, is a real folder of ours and 0700 (refused otherwise: someone planted it)."""
    with contextlib.suppress(FileExistsError):
        root.mkdir(mode=0o700)
    st = root.lstat()
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        raise PermissionError(f"{root} is not a folder of this user: refusing to keep credentials there")
    if st.st_mode & 0o077:
        os.chmod(root, 0o700)


def _creator_alive(name: str) -> bool:
    """The process that made the folder ``name`` still runs (same pid and start time)."""
    pid, _, rest = name.partition(_SEP)
    started, _, _ = rest.partition(_SEP)
    if not (pid.isdigit() and started.isdigit()):
        return True  # not one of ours: left alone
    try:
        return round(psutil.Process(int(pid)).create_time() * 100) == int(started)
    except psutil.Error:
        return False


def sweep_stale(root: Path | None = None) -> list[Path]:
    """Remove the private folders in ``root`` whose creating process is gone; those removed."""
    root = runtime_root() if root is None else root
    removed = []
    with contextlib.suppress(FileNotFoundError):
        for entry in os.scandir(root):
            if entry.is_dir(follow_symlinks=False) and not _creator_alive(entry.name):
                shutil.rmtree(entry.path, ignore_errors=True)
                removed.append(Path(entry.path))
    return removed


def private_dir() -> Path:
    """A fresh, empty 0700 folder for one run's credentials and temporary files (stale ones swept first)."""
    root = runtime_root()
    for _ in range(3):  # another run may remove the empty root between our mkdir and mkdtemp
        _own_root(root)
        sweep_stale(root)
        started = round(psutil.Process().create_time() * 100)
        try:
            return Path(tempfile.mkdtemp(prefix=f"{os.getpid()}{_SEP}{started}{_SEP}", dir=root))
        except FileNotFoundError:
            continue
    raise FileNotFoundError(f"cannot create a private folder in {root}")


def remove_private_dir(path: Path) -> None:
    """Remove one run's private folder, and the runtime folder once nothing else is in it."""
    shutil.rmtree(path, ignore_errors=True)
    with contextlib.suppress(OSError):
        path.parent.rmdir()  # only when empty: another run's folder keeps it
