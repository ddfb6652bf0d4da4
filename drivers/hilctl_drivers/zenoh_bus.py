"""``ZenohBus``: a python-can bus whose frames travel on Zenoh key expressions, one per direction.

Registered through the ``can.interface`` entry point, so ``can.Bus(interface="zenoh",
channel="hil0", role="drives", listen=["tls/127.0.0.1:7447"], tls=...)`` works; the daemon, the
virtual arm and a CAN gateway can then live in different processes (or hosts, if a profile says so
explicitly).

- A bus has a ``role``: ``host`` (the daemon: publishes commands) or ``drives`` (the arm or a
  gateway to one: publishes feedback). Frames a role sends travel on ``hilctl/can/<channel>/<role>``
  and it hears the other role's key, so access control can tell commands from feedback by key.
  One Zenoh sample carries one or more frames (``send_batch`` packs a whole cycle into one sample),
  each ``<u32 id><u8 flags><u8 len><data>``.
- With ``tls`` (``hilctl_drivers.tls.TlsFiles``) the session speaks only mutual TLS: the peer must
  present a certificate of the same CA, and Zenoh access control (default deny) lets only the
  peer whose certificate carries ``tls.peer_cn`` publish on the other role's key or subscribe to
  ours. Without ``tls`` the bus is open to anyone who reaches its endpoints (tests, loopback).
- Peer mode, only the endpoints given (``listen`` and/or ``connect``), multicast scouting and
  gossip off: nothing is discovered or announced behind the caller's back.
- Own frames are never heard: a role sends on its own key and listens on the other's.
- Receive path: a ``RingChannel`` the Zenoh thread fills without the GIL; ``recv(timeout)`` takes
  from it in the caller's thread (no callback in Python, no ``queue.Queue`` and no second GIL
  hand-off per sample). zenoh-python 1.10 has no timed ``recv`` on a channel, so a wait is
  ``try_recv`` between sleeps of ``POLL_S`` with the GIL released. A ring, not a FIFO: a full FIFO
  blocks Zenoh's receive thread (and, through ``CongestionControl.BLOCK``, the sender); a ring
  drops the oldest frames, as a CAN controller overruns.
"""

from __future__ import annotations

import json
import socket
import struct
import time
from collections.abc import Iterable, Sequence
from typing import Any, Literal

import can
import zenoh

from hilctl_drivers.tls import TlsFiles

KEY_PREFIX = "hilctl/can"

Role = Literal["host", "drives"]
ROLES: tuple[Role, Role] = ("host", "drives")

#: samples the receive ring holds (a cycle's frames are one sample) before the oldest are dropped
RING_CAPACITY = 4096
#: granularity of a timed wait on the receive ring (sleep between polls, GIL released)
POLL_S = 20e-6
#: bounds on what peers can hold open (``transport.unicast`` of eclipse-zenoh 1.10): a bus has two
#: ends, so a few sessions, one link each; a handshake not done in 2 s (loopback takes ms) is
#: dropped, and at most 16 wait at once (Zenoh's defaults: 1000 sessions, 100 pending, 10 s)
TRANSPORT_BOUNDS: dict[str, int] = {
    "max_sessions": 8,
    "max_links": 1,
    "accept_pending": 16,
    "accept_timeout": 2000,
    "open_timeout": 2000,
}

_HEAD = struct.Struct("<IBB")
_EXT, _RTR, _ERR, _FD, _BRS, _ESI = 0x01, 0x02, 0x04, 0x08, 0x10, 0x20


def _as_list(endpoints: str | Sequence[str] | None) -> list[str]:
    if endpoints is None:
        return []
    return [endpoints] if isinstance(endpoints, str) else list(endpoints)


def free_loopback_endpoint(proto: str = "tcp") -> str:
    """``PROTO/127.0.0.1:PORT`` with a TCP port nobody listens on now (bound to port 0, then released).

    ``tcp`` and ``tls`` (TLS runs over TCP) both fit; a deployment's bus gets a fresh one."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"{proto}/127.0.0.1:{s.getsockname()[1]}"


def bus_key(channel: str, role: Role) -> str:
    """The key frames sent by ``role`` travel on."""
    return f"{KEY_PREFIX}/{channel}/{role}"


def other_role(role: Role) -> Role:
    return "drives" if role == "host" else "host"


def access_control(channel: str, role: Role, peer_cn: str) -> dict[str, Any]:
    """ACL of one side (default deny): only ``peer_cn`` may publish on the other role's key and
    subscribe to ours; we publish to and subscribe at it only. Everything else (other keys,
    queries, liveliness, other identities) is refused."""
    mine, theirs = bus_key(channel, role), bus_key(channel, other_role(role))
    rules = [
        ("in-frames", "ingress", "put", theirs),
        ("in-interest", "ingress", "declare_subscriber", mine),
        ("out-frames", "egress", "put", mine),
        ("out-interest", "egress", "declare_subscriber", theirs),
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": rid, "permission": "allow", "flows": [flow], "messages": [msg], "key_exprs": [key]}
            for rid, flow, msg, key in rules
        ],
        "subjects": [{"id": "peer", "cert_common_names": [peer_cn]}],
        "policies": [{"id": "peer-policy", "rules": [r[0] for r in rules], "subjects": ["peer"]}],
    }


def zenoh_config(
    listen: Sequence[str], connect: Sequence[str], *, tls: TlsFiles | None = None, acl: dict[str, Any] | None = None
) -> zenoh.Config:
    """Peer config with only these endpoints; multicast scouting and gossip off; with ``tls``,
    mutual TLS only (no other link protocol) and ``acl`` as the access control."""
    link: dict[str, Any] = {}
    if tls is not None:
        ca, cert, key = str(tls.ca), str(tls.certificate), str(tls.private_key)
        link = {
            "protocols": ["tls"],
            "tls": {
                "root_ca_certificate": ca,
                "listen_certificate": cert,
                "listen_private_key": key,
                "connect_certificate": cert,
                "connect_private_key": key,
                "enable_mtls": True,
                "verify_name_on_connect": True,
            },
        }
    cfg: dict[str, Any] = {
        "mode": "peer",
        "listen": {"endpoints": list(listen)},
        # a peer that is not up yet is retried quickly (default backoff starts at 1 s)
        "connect": {"endpoints": list(connect), "retry": {"period_init_ms": 50, "period_max_ms": 500}},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # low-latency transport (no QoS priorities, no fragmentation: CAN batches are tiny);
        # every peer of the bus must use it, which every ZenohBus does
        "transport": {"unicast": {"lowlatency": True, "qos": {"enabled": False}, **TRANSPORT_BOUNDS}, "link": link},
    }
    if acl is not None:
        cfg["access_control"] = acl
    return zenoh.Config.from_json5(json.dumps(cfg))


def pack_frames(msgs: Iterable[can.Message]) -> bytes:
    """Frames to one payload (the wire format of this bus)."""
    parts = []
    for m in msgs:
        flags = (
            (_EXT if m.is_extended_id else 0)
            | (_RTR if m.is_remote_frame else 0)
            | (_ERR if m.is_error_frame else 0)
            | (_FD if m.is_fd else 0)
            | (_BRS if m.bitrate_switch else 0)
            | (_ESI if m.error_state_indicator else 0)
        )
        data = bytes(m.data or b"")
        parts.append(_HEAD.pack(m.arbitration_id, flags, len(data)) + data)
    return b"".join(parts)


def unpack_frames(payload: bytes, channel: str, timestamp: float) -> list[can.Message]:
    """Payload back to frames; a truncated tail is dropped (and never half-applied)."""
    out = []
    off = 0
    head = _HEAD.size
    while off + head <= len(payload):
        fid, flags, n = _HEAD.unpack_from(payload, off)
        off += head
        if off + n > len(payload):
            break
        out.append(
            can.Message(
                timestamp=timestamp,
                arbitration_id=fid,
                data=payload[off : off + n],
                dlc=n,
                is_extended_id=bool(flags & _EXT),
                is_remote_frame=bool(flags & _RTR),
                is_error_frame=bool(flags & _ERR),
                is_fd=bool(flags & _FD),
                bitrate_switch=bool(flags & _BRS),
                error_state_indicator=bool(flags & _ESI),
                channel=channel,
                is_rx=True,
                check=False,
            )
        )
        off += n
    return out


class ZenohBus(can.BusABC):
    """CAN frames over Zenoh, one key per direction (see the module docstring)."""

    def __init__(
        self,
        channel: str = "hil0",
        listen: str | Sequence[str] | None = None,
        connect: str | Sequence[str] | None = None,
        role: Role = "host",
        tls: TlsFiles | None = None,
        **kwargs: Any,
    ) -> None:
        listen_l, connect_l = _as_list(listen), _as_list(connect)
        if not listen_l and not connect_l:
            raise can.CanInitializationError("zenoh bus needs listen and/or connect endpoints (tcp/HOST:PORT)")
        if role not in ROLES:
            raise ValueError(f"zenoh bus role must be one of {ROLES}, not {role!r}")
        self.channel = str(channel)
        self.role: Role = role
        auth = f"mTLS, accepts {tls.peer_cn}" if tls is not None else "unauthenticated"
        self.channel_info = (
            f"zenoh {KEY_PREFIX}/{self.channel} as {role} ({auth}) listen={listen_l} connect={connect_l}"
        )
        self._pending: list[can.Message] = []
        self._session: zenoh.Session | None = None
        try:
            acl = access_control(self.channel, role, tls.check().peer_cn) if tls is not None else None
            self._session = zenoh.open(zenoh_config(listen_l, connect_l, tls=tls, acl=acl))
            self._pub = self._session.declare_publisher(
                bus_key(self.channel, role), congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            self._sub = self._session.declare_subscriber(
                bus_key(self.channel, other_role(role)), zenoh.handlers.RingChannel(RING_CAPACITY)
            )
        except zenoh.ZError as e:
            self._close_session()
            raise can.CanInitializationError(f"cannot open zenoh bus {self.channel_info}: {e}") from e
        super().__init__(channel=self.channel, **kwargs)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        pending = self._pending
        if not pending:
            sample = self._sub.try_recv()
            if sample is None and timeout != 0:
                sample = self._wait(timeout)
            if sample is None:
                return None, False
            pending.extend(reversed(unpack_frames(sample.payload.to_bytes(), self.channel, time.time())))
            if not pending:
                return None, False  # an empty or cut sample: python-can's recv() waits again
        return pending.pop(), False

    def _wait(self, timeout: float | None) -> zenoh.Sample | None:
        """The next sample within ``timeout`` (None: forever): poll the ring between short sleeps."""
        try_recv, sleep, now = self._sub.try_recv, time.sleep, time.monotonic
        deadline = None if timeout is None else now() + timeout
        while True:
            if deadline is None:
                sleep(POLL_S)
            else:
                left = deadline - now()
                if left <= 0:
                    return None
                sleep(min(left, POLL_S))
            sample = try_recv()
            if sample is not None:
                return sample
            if self._session is None:
                return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_batch((msg,))

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Send several frames as one Zenoh sample (one cycle's frames: one network write)."""
        if self._session is None:
            raise can.CanOperationError("zenoh bus is shut down")
        try:
            self._pub.put(pack_frames(msgs))
        except zenoh.ZError as e:
            raise can.CanOperationError(f"zenoh put failed: {e}") from e

    def _close_session(self) -> None:
        session, self._session = self._session, None
        if session is not None:
            session.close()  # type: ignore[no-untyped-call]

    def shutdown(self) -> None:
        if self._session is not None:
            self._sub.undeclare()  # type: ignore[no-untyped-call]
            self._pub.undeclare()  # type: ignore[no-untyped-call]
            self._close_session()
        super().shutdown()
