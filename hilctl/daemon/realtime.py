"""Best-effort realtime setup of the control process: SCHED_FIFO, mlockall, CPU affinity, GC off.

Each helper returns ``None`` on success or a warning string when the OS refuses (no privilege, no
such CPU, not Linux): a deployment on an unprivileged host still runs, it just says what it lacks.
``realtime_section`` applies what the profile asks and restores scheduling, affinity and the GC
afterwards, so tests and the CLI leave the interpreter as they found it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Protocol

_MCL_CURRENT = 1
_MCL_FUTURE = 2


class RealtimeSettings(Protocol):
    """What ``realtime_section`` reads (``hilctl.config.profile.RealtimeConfig`` satisfies it)."""

    @property
    def sched_fifo(self) -> bool: ...

    @property
    def priority(self) -> int: ...

    @property
    def mlockall(self) -> bool: ...

    @property
    def cpu_affinity(self) -> Sequence[int] | None: ...


def set_sched_fifo(priority: int) -> str | None:
    """Switch this process to SCHED_FIFO at ``priority`` (1..99)."""
    if not 1 <= priority <= 99:
        raise ValueError(f"SCHED_FIFO priority must be in 1..99, got {priority}")
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this OS; running with the default scheduler"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as e:
        return f"SCHED_FIFO priority {priority} refused ({e.strerror}); running with the default scheduler"
    return None


def lock_memory() -> str | None:
    """mlockall(MCL_CURRENT | MCL_FUTURE) through libc, so page faults stay out of the loop."""
    name = ctypes.util.find_library("c")
    if name is None:
        return "libc not found; memory not locked"
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return f"mlockall refused ({os.strerror(err)}); memory not locked"
    return None


def unlock_memory() -> None:
    """munlockall; harmless when nothing is locked."""
    name = ctypes.util.find_library("c")
    if name is not None:
        ctypes.CDLL(name).munlockall()


def set_cpu_affinity(cpus: Sequence[int]) -> str | None:
    """Pin this process to ``cpus``."""
    if not hasattr(os, "sched_setaffinity"):
        return "CPU affinity is not available on this OS; not pinned"
    try:
        os.sched_setaffinity(0, set(cpus))
    except (OSError, ValueError) as e:
        return f"CPU affinity {sorted(cpus)} refused ({e}); not pinned"
    return None


#: GIL switch interval inside the loop: a bus thread (Zenoh callback) waiting for the GIL while the
#: loop computes or spins gets it within this, not Python's default 5 ms
LOOP_SWITCH_INTERVAL_S = 100e-6


@contextmanager
def short_gil_switch(interval_s: float = LOOP_SWITCH_INTERVAL_S) -> Iterator[None]:
    """Shorten the GIL switch interval so frames received on other threads reach the loop in time."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(interval_s)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


@contextmanager
def gc_frozen() -> Iterator[None]:
    """Collect once, move every live object to the permanent generation and disable the GC.

    Inside, no collection pause can land in a control cycle; on exit the GC is restored.
    """
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


@contextmanager
def realtime_section(cfg: RealtimeSettings, enabled: bool = True) -> Iterator[list[str]]:
    """Apply ``cfg`` when ``enabled`` (and always freeze the GC); yield the warnings; restore everything
    on exit."""
    warnings: list[str] = []
    policy = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    param = os.sched_getparam(0) if hasattr(os, "sched_getparam") else None
    affinity = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None

    def applied(warning: str | None) -> bool:
        if warning is not None:
            warnings.append(warning)
        return warning is None

    fifo = enabled and cfg.sched_fifo and applied(set_sched_fifo(cfg.priority))
    locked = enabled and cfg.mlockall and applied(lock_memory())
    pinned = enabled and cfg.cpu_affinity is not None and applied(set_cpu_affinity(cfg.cpu_affinity))
    try:
        with gc_frozen(), short_gil_switch():
            yield warnings
    finally:
        if fifo and policy is not None and param is not None:
            os.sched_setscheduler(0, policy, param)
        if locked:
            unlock_memory()
        if pinned and affinity is not None:
            os.sched_setaffinity(0, affinity)
