"""Run the virtual arm as its own process on a cross-process bus, paced by its own realtime clock.

    python -m hilctl_sim.arm_process --config arm.json --unix-channel DIR [--host-pid PID] \\
        [--sched-fifo PRIORITY] [--record truth.npz] [--duration S]
    python -m hilctl_sim.arm_process --config arm.json --zenoh-listen tls/127.0.0.1:7447 \\
        --tls-ca ca.pem --tls-cert drives.pem --tls-key drives.key [--zenoh-connect ...] [--channel hil0]

``--config`` is a ``VirtualArmConfig`` as JSON or YAML. Prints ``ready`` on stdout once the
bus is up; stops cleanly on SIGTERM/SIGINT (or after ``--duration``) and then writes the ground
truth to ``--record`` (or the config's ``record_path``) so a realtime run can be compared to it.
On the kernel-socket bus (``--unix-channel``, ``hilctl_drivers.unix_bus``) the arm binds its
socket in that 0700 directory; with ``--host-pid`` only that process may send to it (its
credentials are checked on every datagram). On the Zenoh bus the arm is the ``drives`` role: with
``--tls-*`` only the peer whose certificate carries ``--tls-peer-cn`` (the daemon,
``hilctl-host``) can command it; without them it refuses to start unless told ``--no-auth`` (tests
and benchmarks on loopback). It listens on loopback only unless told ``--allow-remote``; an
address of every interface is always refused.

The arm stands for drive firmware: one thread steps the physics and answers every frame (a SYNC
with its COMMANDs is one compiled call, ``hilctl_sim.firmware``; no hand-off between threads on
the feedback path). With ``--sched-fifo`` that thread runs SCHED_FIFO at that priority (the daemon
asks for one above its loop's; the process's other threads, which only wait, get
``hilctl_drivers.realtime.SIDE_PRIORITY``), memory is locked and the timer slack is 1 ns; refused
settings are said once on stderr and the arm runs on. The firmware kernels are compiled (or loaded
from numba's cache) before ``ready``.
"""

from __future__ import annotations

import argparse
import gc
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

import can
import yaml
from pydantic import ValidationError

from hilctl.exceptions import CredentialsError
from hilctl.lifetime import raise_open_file_limit, remove_private_dir, watch_process
from hilctl.stop_signals import stop_on_signals
from hilctl_drivers.endpoints import add_exposure_arguments, exposure_error
from hilctl_drivers.realtime import fifo_threads, lock_memory, set_cpu_affinity, set_timer_slack, threads
from hilctl_drivers.tls import HOST_CN, add_tls_arguments, tls_from_args
from hilctl_drivers.unix_bus import UnixCanBus
from hilctl_drivers.zenoh_bus import ZenohBus
from hilctl_sim.virtual_arm import VirtualArm, VirtualArmConfig


def load_config(path: Path, record: str | None) -> VirtualArmConfig:
    """Read a JSON/YAML ``VirtualArmConfig``; ``record`` overrides its ``record_path``."""
    raw = yaml.safe_load(path.read_text()) or {}  # JSON is YAML
    if record is not None:
        raw["record_path"] = record
    return VirtualArmConfig.model_validate(raw)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hilctl_sim.arm_process", description=__doc__.split("\n")[0])
    p.add_argument("--config", type=Path, required=True, help="VirtualArmConfig as JSON or YAML")
    p.add_argument("--unix-channel", type=Path, default=None, help="the kernel-socket bus's directory (0700)")
    p.add_argument("--channel", default="hil0", help="Zenoh bus channel")
    p.add_argument("--zenoh-listen", action="append", default=[], help="endpoint to listen on (repeatable)")
    p.add_argument("--zenoh-connect", action="append", default=[], help="endpoint to connect to (repeatable)")
    p.add_argument("--record", default=None, help="write the ground truth (.npz) here at exit")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument(
        "--host-pid",
        type=int,
        default=None,
        help="the daemon's pid: once it is gone, keep running --orphan-linger-s, then stop",
    )
    p.add_argument(
        "--orphan-linger-s",
        type=float,
        default=1.0,
        help="time left to the drive watchdogs after the host died (safe-hold, torque-off)",
    )
    p.add_argument("--private-dir", type=Path, default=None, help="the run's credentials folder: removed at exit")
    p.add_argument(
        "--sched-fifo",
        type=int,
        default=None,
        metavar="PRIORITY",
        help="SCHED_FIFO priority of the firmware thread (physics and every frame; 1..99)",
    )
    p.add_argument(
        "--cpu-affinity",
        type=lambda v: [int(c) for c in v.split(",")],
        default=None,
        metavar="CPUS",
        help="pin every thread to these CPUs (comma-separated): the daemon's loop's, so a stalled CPU stops both",
    )
    add_tls_arguments(p, peer_cn=HOST_CN)
    add_exposure_arguments(p)
    return p


def _watch_host(pid: int, linger_s: float, stop: threading.Event) -> None:
    """A killed daemon leaves the arm to its drive watchdogs; stop once they have had their time."""

    def _orphaned() -> None:
        print(f"arm_process: host pid {pid} is gone; drives left to their watchdogs", file=sys.stderr)
        stop.wait(linger_s)
        stop.set()

    watch_process(pid, _orphaned, name="host-watch")


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        config = load_config(args.config, args.record)
    except (OSError, yaml.YAMLError, ValidationError) as e:
        print(f"arm_process: bad config {args.config}: {e}", file=sys.stderr)
        return 2
    if (
        refused := exposure_error(args.zenoh_listen, args.tls_ca is not None or args.unix_channel is not None, args)
    ) is not None:
        print(f"arm_process: {refused}", file=sys.stderr)
        return 2
    stop = threading.Event()
    raise_open_file_limit()  # a connection flood meets the bus's bounds, not the file limit
    try:
        with stop_on_signals(stop):
            return _serve(args, config, stop)
    finally:
        if args.private_dir is not None:  # also when the daemon was killed and cannot
            remove_private_dir(args.private_dir)


def _open_bus(args: argparse.Namespace) -> can.BusABC:
    """The kernel-socket bus when ``--unix-channel`` names one, else the Zenoh bus (warned when open)."""
    if args.unix_channel is not None:
        members = None if args.host_pid is None else [args.host_pid]
        return UnixCanBus(str(args.unix_channel), members=members)
    tls = tls_from_args(args)
    bus = ZenohBus(args.channel, listen=args.zenoh_listen, connect=args.zenoh_connect, role="drives", tls=tls)
    if tls is None:
        print("arm_process: warning: unauthenticated bus: anyone who reaches it commands the arm", file=sys.stderr)
    return bus


def _firmware_priority(fifo_priority: int | None, cpus: list[int] | None = None) -> list[str]:
    """Drive firmware answers at once: FIFO for this thread, the one that steps and answers (the host
    watch and the duration timer get ``SIDE_PRIORITY``), locked memory and 1 ns timer slack
    (receive waits wake on time, not Linux's default 50 us late); every thread on ``cpus`` when
    given (the daemon's loop's: a stalled CPU then stops both)."""
    warnings: list[str | None] = [set_cpu_affinity(cpus, t) for t in threads()] if cpus is not None else []

    def report(warning: str | None) -> bool:
        warnings.append(warning)
        return warning is None

    if fifo_priority is not None:
        fifo_threads(fifo_priority, report)
        warnings.append(lock_memory())
    warnings.append(set_timer_slack(1)[1])
    return [w for w in warnings if w is not None]


def _serve(args: argparse.Namespace, config: VirtualArmConfig, stop: threading.Event) -> int:
    if args.sched_fifo is not None and not 1 <= args.sched_fifo <= 99:
        print(f"arm_process: --sched-fifo must be in 1..99, got {args.sched_fifo}", file=sys.stderr)
        return 2
    if args.unix_channel is not None and (args.zenoh_listen or args.zenoh_connect):
        print("arm_process: --unix-channel and --zenoh-* name two buses; give one", file=sys.stderr)
        return 2
    try:
        bus = _open_bus(args)
    except (can.CanError, CredentialsError) as e:
        print(f"arm_process: {e}", file=sys.stderr)
        return 1
    timer = threading.Timer(args.duration, stop.set) if args.duration else None
    if args.host_pid is not None:
        _watch_host(args.host_pid, args.orphan_linger_s, stop)
    arm = VirtualArm(config, bus)
    if arm.firmware_warm_up_s > 1.0:  # a cold numba cache: compiled once, loaded in 0.03-0.5 s after
        print(f"arm_process: firmware kernels compiled in {arm.firmware_warm_up_s:.1f} s", file=sys.stderr)
    try:
        gc.freeze()  # the loop allocates little; keep collections of setup garbage out of it
        if timer is not None:
            timer.start()
        # after the host watch and the duration timer started (they get the side priority)
        for warning in _firmware_priority(args.sched_fifo, args.cpu_affinity):
            print(f"arm_process: {warning}", file=sys.stderr)
        print("ready", flush=True)
        arm.run_realtime(stop)
    finally:
        if timer is not None:
            timer.cancel()
        arm.close()
        bus.shutdown()
    refused = getattr(bus, "foreign_dropped", 0)  # the kernel-socket bus reports refused senders
    print(
        f"arm_process: stopped at t={arm.arm.time_s:.3f} s after {arm.syncs} SYNCs, {arm.overruns} overruns, "
        f"{refused} datagrams refused for their sender",
        file=sys.stderr,
    )
    states = ",".join(d.state.name.lower() for d in arm.drives)
    refused = ",".join(str(d.refused_resets) for d in arm.drives)  # resets and claims without the session
    print(f"arm_process: drives {states}, refused resets {refused}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
