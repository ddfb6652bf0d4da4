"""Zenoh endpoints: which addresses a bus may bind, and who can reach it.

``check_endpoint`` refuses what is never right (every interface, multicast, broadcast); a profile
and the CLI use it alike. ``exposure_error`` is the stricter rule of the commands that bind for
the drives' side (``sim-arm``, ``gateway``): loopback only, authenticated only, unless the
operator says otherwise with ``--allow-remote`` / ``--no-auth``.
"""

from __future__ import annotations

import argparse
import ipaddress
import re
import socket
from collections.abc import Sequence

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def _numeric_host(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    """The address a numeric host means to the OS, in every spelling it accepts, else None (a name).

    ``inet_aton`` (which the resolver falls back to) reads ``0``, ``0x0``, ``0.0``, ``017.0.0.1``
    (octal) and ``127.1`` as IPv4 addresses; an IPv4-mapped IPv6 address means its IPv4 one.
    """
    try:
        addr: ipaddress.IPv4Address | ipaddress.IPv6Address = ipaddress.ip_address(host)
    except ValueError:
        if ":" in host:
            raise ValueError(f"{host!r} is not an IPv6 address") from None
        try:
            addr = ipaddress.IPv4Address(socket.inet_aton(host))
        except OSError:
            return None
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        return addr.ipv4_mapped
    return addr


def check_endpoint(endpoint: str, *, any_port: bool = False) -> str:
    """A Zenoh endpoint ``proto/host:port``; wildcard, broadcast and multicast addresses are refused.

    ``any_port``: port 0 (a listener on any free port) is allowed too."""
    m = _ENDPOINT.match(endpoint)
    if m is None:
        raise ValueError(f"{endpoint!r} is not a Zenoh endpoint like 'tcp/127.0.0.1:7447'")
    host, port = m.group(2).strip("[]"), int(m.group(3))
    if not (0 if any_port else 1) <= port <= 65535:
        raise ValueError(f"{endpoint!r}: port must be in 1..65535")
    try:
        addr = _numeric_host(host)
    except ValueError as exc:
        raise ValueError(f"{endpoint!r}: {exc}") from None
    if addr is None:
        return endpoint  # a host name: resolved by Zenoh
    if addr.is_unspecified:
        raise ValueError(
            f"{endpoint!r} binds every interface ({addr}); name an explicit address (127.0.0.1 by default)"
        )
    if addr.is_multicast or addr == ipaddress.IPv4Address("255.255.255.255"):
        raise ValueError(
            f"{endpoint!r} is a multicast or broadcast address ({addr}); hilctl never enables Zenoh multicast"
        )
    return endpoint


#: host names that always mean this machine
LOOPBACK_HOSTS = ("localhost",)


def is_loopback(endpoint: str) -> bool:
    """The endpoint's host is a loopback address (or ``localhost``): nobody off this machine reaches it."""
    m = _ENDPOINT.match(check_endpoint(endpoint, any_port=True))
    assert m is not None
    host = m.group(2).strip("[]")
    if host in LOOPBACK_HOSTS:
        return True
    addr = _numeric_host(host)
    return addr is not None and addr.is_loopback


def add_exposure_arguments(parser: argparse.ArgumentParser) -> None:
    """``--allow-remote`` and ``--no-auth``: the two doors a drives-side command keeps shut by default."""
    g = parser.add_argument_group("exposure (shut unless asked)")
    g.add_argument(
        "--allow-remote", action="store_true", help="listen on a non-loopback address (other machines can reach it)"
    )
    g.add_argument(
        "--no-auth", action="store_true", help="run without TLS: anyone who reaches the bus commands the arm"
    )


def exposure_error(listen: Sequence[str], authenticated: bool, args: argparse.Namespace) -> str | None:
    """Why these listen endpoints and this authentication are refused, or None when they are allowed."""
    for endpoint in listen:
        try:
            loopback = is_loopback(endpoint)
        except ValueError as exc:
            return str(exc)
        if not loopback and not args.allow_remote:
            return f"{endpoint!r} is reachable from other machines; bind 127.0.0.1, or pass --allow-remote"
    if not authenticated and not args.no_auth:
        return "give --tls-ca, --tls-cert and --tls-key (or --no-auth for an open bus anyone who reaches can command)"
    return None
