"""CAN <-> Zenoh gateway: put a real arm's local bus (e.g. socketcan ``can0``) on the Zenoh bus.

    python -m hilctl_drivers.gateway --interface socketcan --channel can0 \\
        --zenoh-listen tls/HOST_IP:7447 --tls-ca ca.pem --tls-cert drives.pem --tls-key drives.key

The gateway is the bus's ``drives`` role, with the operator's own CA and certificates: mutual TLS,
and Zenoh access control lets only the peer whose certificate carries ``--tls-peer-cn`` (default
``hilctl-host``) send commands to the arm or hear its feedback. Without ``--tls-*`` it refuses to
start unless told ``--no-auth`` (then anyone who reaches the endpoint commands the arm), and it
listens on a loopback address only unless told ``--allow-remote`` (every interface: never).
Frames are forwarded both ways unchanged; neither bus echoes its own frames, so nothing loops.
Stops cleanly on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence

import can

from hilctl.exceptions import CredentialsError, DriverNotAvailableError
from hilctl.stop_signals import stop_on_signals
from hilctl_drivers.bus import open_bus
from hilctl_drivers.endpoints import add_exposure_arguments, exposure_error
from hilctl_drivers.tls import HOST_CN, add_tls_arguments, tls_from_args
from hilctl_drivers.zenoh_bus import ZenohBus


def _pump(src: can.BusABC, dst: can.BusABC, stop: threading.Event, counts: list[int], i: int, poll_s: float) -> None:
    while not stop.is_set():
        msg = src.recv(poll_s)
        if msg is not None:
            dst.send(msg)
            counts[i] += 1


def bridge(local: can.BusABC, remote: can.BusABC, stop: threading.Event, *, poll_s: float = 0.05) -> tuple[int, int]:
    """Forward frames both ways until ``stop`` is set; returns (local->remote, remote->local) counts."""
    counts = [0, 0]
    back = threading.Thread(
        target=_pump, args=(remote, local, stop, counts, 1, poll_s), name="gateway-remote-to-local", daemon=True
    )
    back.start()
    try:
        _pump(local, remote, stop, counts, 0, poll_s)
    finally:
        stop.set()
        back.join()
    return counts[0], counts[1]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hilctl_drivers.gateway", description=__doc__.split("\n")[0])
    p.add_argument("--interface", required=True, help="python-can interface of the local bus (socketcan, ...)")
    p.add_argument("--channel", required=True, help="local channel (can0, ...)")
    p.add_argument("--zenoh-channel", default="hil0", help="Zenoh bus channel (hilctl/can/<channel>/...)")
    p.add_argument("--zenoh-listen", action="append", default=[], help="endpoint to listen on (repeatable)")
    p.add_argument("--zenoh-connect", action="append", default=[], help="endpoint to connect to (repeatable)")
    add_tls_arguments(p, peer_cn=HOST_CN)
    add_exposure_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not args.zenoh_listen and not args.zenoh_connect:
        print("gateway: give --zenoh-listen and/or --zenoh-connect", file=sys.stderr)
        return 2
    if (refused := exposure_error(args.zenoh_listen, args.tls_ca is not None, args)) is not None:
        print(f"gateway: {refused}", file=sys.stderr)
        return 2
    stop = threading.Event()
    with stop_on_signals(stop):
        return _serve(args, stop)


def _serve(args: argparse.Namespace, stop: threading.Event) -> int:
    try:
        local = open_bus(args.interface, args.channel)
    except DriverNotAvailableError as e:
        print(f"gateway: {e}", file=sys.stderr)
        return 1
    try:
        tls = tls_from_args(args)
        remote = ZenohBus(
            args.zenoh_channel, listen=args.zenoh_listen, connect=args.zenoh_connect, role="drives", tls=tls
        )
    except (can.CanError, CredentialsError) as e:
        local.shutdown()
        print(f"gateway: {e}", file=sys.stderr)
        return 1
    print(f"gateway: {local.channel_info} <-> {remote.channel_info}", file=sys.stderr, flush=True)
    try:
        up, down = bridge(local, remote, stop)
    finally:
        remote.shutdown()
        local.shutdown()
    print(f"gateway: stopped ({up} frames to zenoh, {down} from zenoh)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
