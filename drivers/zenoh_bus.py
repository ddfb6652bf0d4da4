"""``ZenohBus``: a python-can bus whose frames travel on a Zenoh key expression.

Registered through the ``can.interface`` entry point, so ``can.Bus(interface="zenoh",
channel="hil0", listen=["tcp/127.0.0.1:7447"])`` works; the daemon, the virtual arm and a CAN
gateway can then live in different processes (or hosts, if a profile says so explicitly).

- Key expression ``hilctl/can/<channel>``; one Zenoh sample carries one or more frames
  (``send_batch`` packs a whole cycle into one sample), each ``<u32 id><u8 flags><u8 len><data>``.
- Peer mode, only the endpoints given (``listen`` and/or ``connect``), multicast scouting and
  gossip off: nothing is discovered or announced behind the caller's back.
- Own frames are not echoed back (publisher ``allowed_destination=REMOTE``, subscriber
  ``allowed_origin=REMOTE``), like a CAN controller without ``receive_own_messages``.
- The subscriber callback decodes into a ``queue.Queue``; ``recv(timeout)`` blocks on it
  without holding the GIL, so a waiting reader wakes as soon as the frame lands. (Not
  ``SimpleQueue``: in CPython 3.11 its ``get(timeout)`` can block forever when a signal lands
  near the deadline, which hung the arm process on SIGTERM.)
"""

from __future__ import annotations

import json
import queue
import socket
import struct
import time
from collections.abc import Iterable, Sequence
from typing import Any

import can
import zenoh

KEY_PREFIX = "hilctl/can"

_HEAD = struct.Struct("<IBB")
_EXT, _RTR, _ERR, _FD, _BRS, _ESI = 0x01, 0x02, 0x04, 0x08, 0x10, 0x20


def _as_list(endpoints: str | Sequence[str] | None) -> list[str]:
    if endpoints is None:
        return []
    return [endpoints] if isinstance(endpoints, str) else list(endpoints)


def free_loopback_endpoint() -> str:
    """``tcp/127.0.0.1:PORT`` with a port nobody listens on now (bound to port 0, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def zenoh_config(listen: Sequence[str], connect: Sequence[str]) -> zenoh.Config:
    """Peer config with only these endpoints; multicast scouting and gossip off."""
    return zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "peer",
                "listen": {"endpoints": list(listen)},
                # a peer that is not up yet is retried quickly (default backoff starts at 1 s)
                "connect": {"endpoints": list(connect), "retry": {"period_init_ms": 50, "period_max_ms": 500}},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                # low-latency transport (no QoS priorities, no fragmentation: CAN batches are tiny);
                # every peer of the bus must use it, which every ZenohBus does
                "transport": {"unicast": {"lowlatency": True, "qos": {"enabled": False}}},
            }
        )
    )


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
    """CAN frames over Zenoh (see the module docstring)."""

    def __init__(
        self,
        channel: str = "hil0",
        listen: str | Sequence[str] | None = None,
        connect: str | Sequence[str] | None = None,
        **kwargs: Any,
    ) -> None:
        listen_l, connect_l = _as_list(listen), _as_list(connect)
        if not listen_l and not connect_l:
            raise can.CanInitializationError("zenoh bus needs listen and/or connect endpoints (tcp/HOST:PORT)")
        self.channel = str(channel)
        self.channel_info = f"zenoh {KEY_PREFIX}/{self.channel} listen={listen_l} connect={connect_l}"
        self._queue: queue.Queue[can.Message] = queue.Queue()
        self._session: zenoh.Session | None = None
        try:
            self._session = zenoh.open(zenoh_config(listen_l, connect_l))
            key = f"{KEY_PREFIX}/{self.channel}"
            self._pub = self._session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                express=True,
                allowed_destination=zenoh.Locality.REMOTE,
            )
            # direct callback (no extra Python thread hop): it only decodes and enqueues
            self._sub = self._session.declare_subscriber(
                key, zenoh.handlers.Callback(self._on_sample, indirect=False), allowed_origin=zenoh.Locality.REMOTE
            )
        except zenoh.ZError as e:
            self._close_session()
            raise can.CanInitializationError(f"cannot open zenoh bus {self.channel_info}: {e}") from e
        super().__init__(channel=self.channel, **kwargs)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        put = self._queue.put
        for msg in unpack_frames(sample.payload.to_bytes(), self.channel, time.time()):
            put(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout is not None and timeout <= 0:
                return self._queue.get_nowait(), False
            return self._queue.get(timeout=timeout), False
        except queue.Empty:
            return None, False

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
