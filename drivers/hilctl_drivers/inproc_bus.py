"""A copy-free in-process CAN bus pair for a simulated arm that answers in the caller's thread.

python-can's ``virtual`` bus deep-copies every frame for every receiver and takes a queue lock per
frame (a third of a lock-step cycle). Here a frame is handed to the one peer by reference: the
sender built it for this send only, and receivers never mutate frames. The host side has a
``pump``: when its inbox is empty, ``recv`` lets the peer handle what it was sent (a SYNC is
answered with FEEDBACK at once), so a lock-step exchange needs no thread and no wait, and the
host's driver, codec and supervision run exactly as over any other bus. The answering side
takes what it was sent in one call (``recv_all``).

Receive filters are not supported (the joint protocol's drivers take every frame).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import can


class InProcessBus(can.BusABC):
    """One end of an in-process pair (``InProcessBus.pair``); not thread-safe by design."""

    def __init__(self, channel: str = "inproc", *, pump: Callable[[], None] | None = None, **kwargs: Any) -> None:
        self._inbox: deque[can.Message] = deque()
        self._peer: InProcessBus | None = None
        self.pump = pump
        self.channel_info = f"in-process bus {channel!r}"
        self.sent = 0
        super().__init__(channel=channel, **kwargs)

    @classmethod
    def pair(cls, channel: str = "inproc") -> tuple[InProcessBus, InProcessBus]:
        """Two connected ends: (host, arm)."""
        host, arm = cls(channel), cls(channel)
        host._peer, arm._peer = arm, host
        return host, arm

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        peer = self._peer
        if peer is None:
            raise can.CanOperationError(f"{self.channel_info} is shut down or has no peer")
        peer._inbox.append(msg)
        self.sent += 1

    def send_batch(self, msgs: list[can.Message]) -> None:
        """A cycle's frames in one call (``hilctl_drivers.bus.send_all`` prefers it)."""
        peer = self._peer
        if peer is None:
            raise can.CanOperationError(f"{self.channel_info} is shut down or has no peer")
        peer._inbox.extend(msgs)
        self.sent += len(msgs)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, or None at once: nothing can arrive later that the pump cannot produce now."""
        inbox = self._inbox
        if not inbox and self.pump is not None:
            self.pump()
        return inbox.popleft() if inbox else None

    def recv_all(self) -> list[can.Message]:
        """Every frame that has arrived, in order, in one call (the inbox is emptied; the pump is
        not run): what a peer answering in the caller's thread takes at once."""
        inbox = self._inbox
        if not inbox:
            return []
        out = list(inbox)
        inbox.clear()
        return out

    def shutdown(self) -> None:
        peer, self._peer = self._peer, None
        if peer is not None:
            peer._peer = None
        self._inbox.clear()
        self.pump = None
        super().shutdown()
