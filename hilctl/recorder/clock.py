"""The log clock: Unix-epoch nanoseconds that never jump, because they come from the monotonic clock."""

from __future__ import annotations

import time


class EpochClock:
    """Anchors ``time.monotonic_ns`` to the wall clock once, at construction.

    Every ``t_ns`` in a log (cycle records, events, CAN frames) comes from one such clock, so log
    times are comparable with other Unix-time data yet immune to NTP steps during the run.
    """

    def __init__(self) -> None:
        self.anchor_epoch_ns = time.time_ns()
        self.anchor_monotonic_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        """Current log time (Unix-epoch ns)."""
        return self.anchor_epoch_ns + time.monotonic_ns() - self.anchor_monotonic_ns

    def from_monotonic_ns(self, monotonic_ns: int) -> int:
        """Log time of a ``time.monotonic_ns()`` reading taken elsewhere in this process."""
        return self.anchor_epoch_ns + monotonic_ns - self.anchor_monotonic_ns
