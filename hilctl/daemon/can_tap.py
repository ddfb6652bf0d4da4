"""A pass-through python-can bus that also hands every frame to the recorder (``/hil/can``).

Wrapping the bus keeps the driver unaware of recording; it is only inserted when the profile
asks for raw frames (``recorder.can: true``), so the default hot path pays nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import can

from hilctl.recorder.process import Recorder
from hilctl_drivers.bus import send_all


class RecordingBus(can.BusABC):
    """Sends and receives through ``inner``; records each frame with the run's clock."""

    def __init__(self, inner: can.BusABC, recorder: Recorder, **kwargs: Any) -> None:
        self._inner = inner
        self._recorder = recorder
        self._now_ns = recorder.clock.now_ns
        super().__init__(channel=getattr(inner, "channel_info", "tap"), **kwargs)

    def _tap(self, msg: can.Message, rx: bool) -> None:
        self._recorder.can_frame(
            self._now_ns(), msg.arbitration_id, bytes(msg.data), rx=rx, is_extended=msg.is_extended_id, is_fd=msg.is_fd
        )

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)
        self._tap(msg, rx=False)

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        send_all(self._inner, list(msgs))
        for msg in msgs:
            self._tap(msg, rx=False)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """One receive of the inner bus (its own timeout semantics; no filtering loop here)."""
        msg = self._inner.recv(timeout)
        if msg is not None:
            self._tap(msg, rx=True)
        return msg

    def take_foreign(self) -> Sequence[Any]:
        """What the inner bus refused for its sender (a bus that checks none: nothing)."""
        take = getattr(self._inner, "take_foreign", None)
        return () if take is None else take()

    def shutdown(self) -> None:
        """The inner bus belongs to whoever opened it; only this wrapper closes here."""
        super().shutdown()
