"""Run the virtual arm as its own process on the Zenoh bus, paced by its own realtime clock.

    python -m hilctl_sim.arm_process --config arm.json --zenoh-listen tls/127.0.0.1:7447 \\
        --tls-ca ca.pem --tls-cert drives.pem --tls-key drives.key \\
        [--zenoh-connect ...] [--channel hil0] [--record truth.npz] [--duration S]

``--config`` is a ``VirtualArmConfig`` as JSON or YAML. Prints ``ready`` on stdout once the
bus is up; stops cleanly on SIGTERM/SIGINT (or after ``--duration``) and then writes the ground
truth to ``--record`` (or the config's ``record_path``) so a realtime run can be compared to it.
The arm is the bus's ``drives`` role: with ``--tls-*`` only the peer whose certificate carries
``--tls-peer-cn`` (the daemon, ``hilctl-host``) can command it; without them the bus is
unauthenticated (tests and benchmarks on loopback), which it says on stderr.
"""

from __future__ import annotations

import argparse
import gc
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

import can
import psutil
import yaml
from pydantic import ValidationError

from hilctl.daemon.realtime import LOOP_SWITCH_INTERVAL_S, set_timer_slack
from hilctl.exceptions import CredentialsError
from hilctl.stop_signals import stop_on_signals
from hilctl_drivers.tls import HOST_CN, add_tls_arguments, tls_from_args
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
        default=2.0,
        help="time left to the drive watchdogs after the host died (safe-hold, torque-off)",
    )
    add_tls_arguments(p, peer_cn=HOST_CN)
    return p


def _host_alive(pid: int) -> bool:
    try:
        return bool(psutil.Process(pid).status() != psutil.STATUS_ZOMBIE)
    except psutil.NoSuchProcess:  # also when it exits between the lookup and the status
        return False


def _watch_host(pid: int, linger_s: float, stop: threading.Event) -> None:
    """A killed daemon leaves the arm to its drive watchdogs; stop once they have had their time."""
    while not stop.wait(0.1):
        if not _host_alive(pid):
            print(f"arm_process: host pid {pid} is gone; drives left to their watchdogs", file=sys.stderr)
            stop.wait(linger_s)
            stop.set()


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        config = load_config(args.config, args.record)
    except (OSError, yaml.YAMLError, ValidationError) as e:
        print(f"arm_process: bad config {args.config}: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    with stop_on_signals(stop):
        return _serve(args, config, stop)


def _serve(args: argparse.Namespace, config: VirtualArmConfig, stop: threading.Event) -> int:
    try:
        tls = tls_from_args(args)
        bus = ZenohBus(args.channel, listen=args.zenoh_listen, connect=args.zenoh_connect, role="drives", tls=tls)
    except (can.CanError, CredentialsError) as e:
        print(f"arm_process: {e}", file=sys.stderr)
        return 1
    if tls is None:
        print("arm_process: warning: unauthenticated bus: anyone who reaches it commands the arm", file=sys.stderr)
    timer = threading.Timer(args.duration, stop.set) if args.duration else None
    if args.host_pid is not None:
        threading.Thread(
            target=_watch_host, args=(args.host_pid, args.orphan_linger_s, stop), name="host-watch", daemon=True
        ).start()
    arm = VirtualArm(config, bus)
    try:
        gc.freeze()  # the loop allocates little; keep collections of setup garbage out of it
        sys.setswitchinterval(LOOP_SWITCH_INTERVAL_S)  # Zenoh's callback thread gets the GIL quickly
        # firmware answers at once: the receive thread's bus polls (it inherits this) and the
        # physics sleeps wake within a microsecond, not Linux's default 50 us slack
        _, warning = set_timer_slack(1)
        if warning is not None:
            print(f"arm_process: {warning}", file=sys.stderr)
        print("ready", flush=True)
        if timer is not None:
            timer.start()
        arm.run_realtime(stop)
    finally:
        if timer is not None:
            timer.cancel()
        arm.close()
        bus.shutdown()
    print(
        f"arm_process: stopped at t={arm.arm.time_s:.3f} s after {arm.syncs} SYNCs, {arm.overruns} overruns",
        file=sys.stderr,
    )
    states = ",".join(d.state.name.lower() for d in arm.drives)
    refused = ",".join(str(d.refused_resets) for d in arm.drives)  # resets and claims without the session
    print(f"arm_process: drives {states}, refused resets {refused}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
