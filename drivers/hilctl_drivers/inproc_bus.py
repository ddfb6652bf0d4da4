"""A lock-free in-process CAN bus pair for a simulated arm that answers in the caller's thread.

python-can's ``virtual`` bus deep-copies every frame for every receiver and takes a queue lock per
frame (a third of a lock-step cycle). Here a frame is handed to the one peer by reference: the
sender built it for this send only, and receivers never mutate frames. The host side has a
``pump``: when its inbox is empty, a receive lets the peer handle what it was sent (a SYNC is
answered with FEEDBACK at once; with ``pump_idle`` off, only when it was sent something), so a
lock-step exchange needs no thread and no wait, and the host's driver, codec and supervision run
exactly as over any other bus.

Two ways in and out, mixed freely, every frame reaching the peer in the order it was sent:

- messages (python-can's ``send``/``recv``, and ``send_batch``, ``recv_all``);
- rows: ``send_rows`` hands over a block of classic frames as SocketCAN ``struct can_frame`` rows
  (what ``UnixCanBus.send_rows`` sends), ``recv_rows`` fills a buffer with them (the unix bus's
  pair, same signatures). The host's driver and the virtual arm's firmware kernels work on rows,
  so a quiet lock-step cycle builds no message object on either side.

A block of rows received as messages becomes ``DataFrame``s (``unpack_classic``), a message received
as rows a row (``pack``). ``recv_rows`` leaves a frame no row holds (CAN FD, a payload over 8 bytes)
for ``recv()``: it stops before it, as the unix bus leaves such a datagram (``pending_frames``); so
does a message a row would change (``_row_exact``), which reaches the receiver as it was sent.

Receive filters are not supported (the joint protocol's drivers take every frame).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import can
from can.interfaces.socketcan.constants import CAN_MAX_DLEN, STD_ACCEPTANCE_MASK_ALL_BITS

from hilctl_drivers.unix_bus import CLASSIC_FRAME, pack, unpack_classic

_ROW = CLASSIC_FRAME.size


def _row_exact(msg: can.Message) -> bool:
    """Whether a row carries ``msg`` as it is: not CAN FD, at most 8 bytes, a DLC that is its length
    and, standard, an id of 11 bits (a row masks a wider one to another frame's id)."""
    data = msg.data
    return (
        not msg.is_fd
        and len(data) <= CAN_MAX_DLEN
        and msg.dlc == len(data)
        and (msg.is_extended_id or msg.arbitration_id <= STD_ACCEPTANCE_MASK_ALL_BITS)
    )


class InProcessBus(can.BusABC):
    """One end of an in-process pair (``InProcessBus.pair``); not thread-safe by design."""

    def __init__(self, channel: str = "inproc", *, pump: Callable[[], None] | None = None, **kwargs: Any) -> None:
        # messages and blocks of rows (bytes), in the order they were sent
        self._inbox: deque[can.Message | bytes] = deque()
        self._peer: InProcessBus | None = None
        self.pump = pump
        #: run the pump even when the peer was sent nothing (it may have frames of its own due, e.g.
        #: delayed ones); False: an empty peer inbox means there is nothing for it to do
        self.pump_idle = True
        self.channel_info = f"in-process bus {channel!r}"
        self.sent = 0
        super().__init__(channel=channel, **kwargs)

    @classmethod
    def pair(cls, channel: str = "inproc") -> tuple[InProcessBus, InProcessBus]:
        """Two connected ends: (host, arm)."""
        host, arm = cls(channel), cls(channel)
        host._peer, arm._peer = arm, host
        return host, arm

    def _to(self) -> InProcessBus:
        peer = self._peer
        if peer is None:
            raise can.CanOperationError(f"{self.channel_info} is shut down or has no peer")
        return peer

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._to()._inbox.append(msg)
        self.sent += 1

    def send_batch(self, msgs: list[can.Message]) -> None:
        """A cycle's frames in one call (``hilctl_drivers.bus.send_all`` prefers it)."""
        self._to()._inbox.extend(msgs)
        self.sent += len(msgs)

    def send_rows(self, rows: memoryview | bytes | bytearray, frames: int) -> None:
        """``frames`` classic frames, ``struct can_frame`` rows in ``rows``, to the peer as one block
        (copied: the caller reuses its buffer)."""
        if len(rows) != frames * _ROW:
            raise ValueError(f"send_rows: {len(rows)} bytes are not {frames} frames of {_ROW}")
        peer = self._to()
        if frames:
            peer._inbox.append(bytes(rows))
            self.sent += frames

    def _pumped(self) -> deque[can.Message | bytes]:
        """The inbox, after the pump ran if it was empty (nothing can arrive later that it cannot produce now)."""
        inbox = self._inbox
        if not inbox:
            self._pump()
        return inbox

    def _pump(self) -> None:
        pump, peer = self.pump, self._peer
        if pump is not None and (self.pump_idle or (peer is not None and peer._inbox)):
            pump()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, or None at once (``timeout`` is never waited: see ``_pumped``)."""
        inbox = self._pumped()
        if not inbox:
            return None
        item = inbox.popleft()
        if type(item) is not bytes:
            return item  # type: ignore[return-value]
        msgs = unpack_classic(item, self.channel_info, 0.0)
        if len(msgs) > 1:
            inbox.extendleft(reversed(msgs[1:]))
        return msgs[0]

    def recv_all(self) -> list[can.Message]:
        """Every frame that has arrived, in order, in one call (the inbox is emptied; the pump is
        not run): what a peer answering in the caller's thread takes at once."""
        inbox = self._inbox
        if not inbox:
            return []
        out: list[can.Message] = []
        for item in inbox:
            if type(item) is bytes:
                out += unpack_classic(item, self.channel_info, 0.0)
            else:
                out.append(item)  # type: ignore[arg-type]
        inbox.clear()
        return out

    def recv_rows(self, buf: memoryview, timeout: float | None = None) -> int:
        """The frames that have arrived, in order, as ``struct can_frame`` rows into ``buf`` (as many as
        it holds); how many. Stops before a frame no row holds (left for ``recv()``: see
        ``pending_frames``); the pump runs as for ``recv`` and ``timeout`` is never waited."""
        inbox = self._inbox
        if not inbox:
            self._pump()
        room, n = len(buf) // _ROW, 0
        while inbox and n < room:
            item = inbox[0]
            if type(item) is bytes:
                k = len(item) // _ROW
                if k > room - n:  # the part that fits; the rest stays first in line
                    k = room - n
                    inbox[0] = item[k * _ROW :]
                    item = item[: k * _ROW]
                else:
                    inbox.popleft()
                buf[n * _ROW : (n + k) * _ROW] = item
                n += k
                continue
            if not _row_exact(item):  # type: ignore[arg-type]
                break
            inbox.popleft()
            buf[n * _ROW : (n + 1) * _ROW] = pack((item,))  # type: ignore[arg-type]
            n += 1
        return n

    @property
    def pending_frames(self) -> int:
        """Items waiting in the inbox (after ``recv_rows`` returned 0: a frame for ``recv()``)."""
        return len(self._inbox)

    def shutdown(self) -> None:
        peer, self._peer = self._peer, None
        if peer is not None:
            peer._peer = None
        self._inbox.clear()
        self.pump = None
        super().shutdown()
