"""Best-effort realtime setup of the control process: SCHED_FIFO, mlockall, CPU affinity, GC off.

Each helper returns ``None`` on success or a warning string when the OS refuses (no privilege, no
such CPU, not Linux): a deployment on an unprivileged host still runs, it just says what it lacks.
``realtime_section`` applies what the profile asks and restores scheduling, affinity and the GC
afterwards, so tests and the CLI leave the interpreter as they found it.

Linux schedules threads, not processes: a policy set with pid 0 reaches the calling thread only.
The loop's thread gets the profile's SCHED_FIFO priority (the feedback path: on the kernel-socket
bus a frame is read in the loop's own ``recv``). The process's other threads (the status
publisher, a Zenoh bus's runtime threads) are not on that path but share its GIL: one preempted
by the machine's other work while it holds the GIL stalls the loop for as long as it waits
(priority inversion: measured, a drive watchdog tripped in one of two 20 s runs at load 8). So
they run SCHED_FIFO at ``SIDE_PRIORITY`` (1, below every loop and arm thread, above the rest of
the machine); each blocks at once after its short work. The recorder's writer is its own
process and stays at normal priority. CPU affinity, when asked, pins every thread of the process
(``/proc/self/task``): one holding the GIL on another CPU would stall the loop when that CPU stalls.

A FIFO thread that never blocks can freeze a 2-core machine, so two guards hold: the loop blocks
once a cycle (``LoopTimer`` sleeps even after an overrun), and FIFO is refused while the kernel's
RT throttling is off (``sched_rt_runtime_us`` = -1), which this module never changes.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import struct
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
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

    @property
    def timer_slack_ns(self) -> int | None: ...

    @property
    def cpu_latency_us(self) -> int | None: ...


def threads() -> list[int]:
    """Kernel ids of this process's threads (Linux), or ``[0]`` (the caller) where they are not listed."""
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


RT_RUNTIME = Path("/proc/sys/kernel/sched_rt_runtime_us")
#: SCHED_FIFO priority of a FIFO process's other threads (they share its GIL; see the module docstring)
SIDE_PRIORITY = 1


def rt_throttling_off(path: Path = RT_RUNTIME) -> bool:
    """True when the kernel lets FIFO threads take every cycle (``sched_rt_runtime_us`` = -1)."""
    try:
        return path.read_text().strip() == "-1"
    except OSError:  # not Linux: nothing to say
        return False


def set_sched_fifo(priority: int, tid: int = 0) -> str | None:
    """Switch thread ``tid`` (0: the caller) to SCHED_FIFO at ``priority`` (1..99)."""
    if not 1 <= priority <= 99:
        raise ValueError(f"SCHED_FIFO priority must be in 1..99, got {priority}")
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this OS; running with the default scheduler"
    if rt_throttling_off():
        return "RT throttling is off (sched_rt_runtime_us = -1): SCHED_FIFO not used, it could freeze the host"
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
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


def set_cpu_affinity(cpus: Sequence[int], tid: int = 0) -> str | None:
    """Pin thread ``tid`` (0: the caller) to ``cpus``."""
    if not hasattr(os, "sched_setaffinity"):
        return "CPU affinity is not available on this OS; not pinned"
    try:
        os.sched_setaffinity(tid, set(cpus))
    except (OSError, ValueError) as e:
        return f"CPU affinity {sorted(cpus)} refused ({e}); not pinned"
    return None


_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30


def set_timer_slack(ns: int) -> tuple[int | None, str | None]:
    """Set the calling thread's timer slack (Linux ``prctl``): how late the kernel may wake a sleep
    to batch wake-ups. The default 50 us makes every timed wait (the timer's sleep, a bus's receive
    wait) up to 50 us late; at 1 ns they wake on time (``bench/bench_daemon.py``). Returns the previous
    slack (None if unknown) and a warning when it cannot be set."""
    if not ns >= 1:
        raise ValueError(f"timer slack must be >= 1 ns, got {ns}")
    name = ctypes.util.find_library("c") if sys.platform.startswith("linux") else None
    if name is None:
        return None, "timer slack is Linux-only; sleeps keep the OS default"
    libc = ctypes.CDLL(name, use_errno=True)
    previous = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
    if libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) != 0:
        return None, f"timer slack refused ({os.strerror(ctypes.get_errno())}); sleeps keep the OS default"
    return (previous if previous > 0 else None), None


CPU_LATENCY_DEVICE = Path("/dev/cpu_dma_latency")


def request_cpu_latency(us: int, device: Path = CPU_LATENCY_DEVICE) -> tuple[int | None, str | None]:
    """Ask the kernel's PM QoS to keep CPU wake-up latency within ``us`` microseconds while the
    returned descriptor stays open (closing it withdraws the request). At 0 an idle CPU polls
    instead of halting: on a VM whose idle vCPUs halt, waking one for a frame costs 50-150 us.
    Returns the descriptor (None when refused) and a warning when it cannot be had."""
    if us < 0:
        raise ValueError(f"CPU latency must be >= 0 us, got {us}")
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as e:
        return None, f"CPU latency request refused ({e.strerror}: {device}); idle CPUs may sleep deeply"
    try:
        os.write(fd, struct.pack("i", us))
    except OSError as e:
        os.close(fd)
        return None, f"CPU latency request refused ({e.strerror}); idle CPUs may sleep deeply"
    return fd, None


#: GIL switch interval inside the loop: another thread (a Zenoh callback, the arm's receive thread)
#: waiting for the GIL while the loop computes or spins gets it within this, not Python's default 5 ms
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
def gc_frozen(collect: bool = True) -> Iterator[None]:
    """Collect once (unless ``collect`` is False: a simulated run, where a warm campaign worker's
    full collection costs 0.2-0.7 s a point), move every live object to the permanent generation
    and disable the GC. Inside, no collection pause can land in a control cycle; on exit the GC is
    restored.
    """
    was_enabled = gc.isenabled()
    if collect:
        gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


def fifo_threads(priority: int, report: Callable[[str | None], bool]) -> list[int]:
    """The calling thread to SCHED_FIFO ``priority``, the process's other threads to ``SIDE_PRIORITY``;
    each refusal goes to ``report`` (once the caller's own is refused, the others are not tried).
    Returns the threads switched."""
    me = threading.get_native_id()
    if not report(set_sched_fifo(priority, me)):
        return []
    return [me, *(t for t in threads() if t != me and report(set_sched_fifo(SIDE_PRIORITY, t)))]


@contextmanager
def realtime_section(cfg: RealtimeSettings, enabled: bool = True) -> Iterator[list[str]]:
    """Apply ``cfg`` when ``enabled`` (FIFO to the calling thread, affinity to every thread) and always
    freeze the GC; yield the warnings; restore everything on exit."""
    warnings: list[str] = []
    me = threading.get_native_id()
    tids = threads() if enabled and (cfg.sched_fifo or cfg.cpu_affinity is not None) else []
    saved = {tid: _scheduling(tid) for tid in {*tids, me}}

    def applied(warning: str | None) -> bool:
        if warning is not None and warning not in warnings:
            warnings.append(warning)
        return warning is None

    fifo = fifo_threads(cfg.priority, applied) if enabled and cfg.sched_fifo else []
    locked = enabled and cfg.mlockall and applied(lock_memory())
    slack_before: int | None = None
    if enabled and cfg.timer_slack_ns is not None:  # the loop thread's: it sleeps in the timer and the bus polls
        slack_before, warning = set_timer_slack(cfg.timer_slack_ns)
        applied(warning)
    pinned = [t for t in tids if cfg.cpu_affinity is not None and applied(set_cpu_affinity(cfg.cpu_affinity, t))]
    latency_fd: int | None = None
    if enabled and cfg.cpu_latency_us is not None:
        latency_fd, warning = request_cpu_latency(cfg.cpu_latency_us)
        applied(warning)
    try:
        with gc_frozen(collect=enabled), short_gil_switch():
            yield warnings
    finally:
        for tid in fifo:
            policy, param, _ = saved[tid]
            if policy is not None and param is not None:
                with suppress(OSError):  # the thread may have ended meanwhile
                    os.sched_setscheduler(tid, policy, param)
        if latency_fd is not None:
            os.close(latency_fd)
        if locked:
            unlock_memory()
        if slack_before is not None:
            set_timer_slack(slack_before)
        for tid in pinned:
            affinity = saved[tid][2]
            if affinity is not None:
                with suppress(OSError):
                    os.sched_setaffinity(tid, affinity)


def _scheduling(tid: int) -> tuple[int | None, os.sched_param | None, set[int] | None]:
    """Policy, parameters and affinity of thread ``tid`` (None where the OS cannot say)."""
    try:
        policy = os.sched_getscheduler(tid) if hasattr(os, "sched_getscheduler") else None
        param = os.sched_getparam(tid) if hasattr(os, "sched_getparam") else None
        affinity = os.sched_getaffinity(tid) if hasattr(os, "sched_getaffinity") else None
    except OSError:  # ended since it was listed
        return None, None, None
    return policy, param, affinity
