"""The log clock: Unix-epoch nanoseconds that never jump, because they come from a monotonic source.

Every ``t_ns`` in a log (cycle records, events, CAN frames) comes from one such clock, so log times
are comparable with other Unix-time data yet immune to NTP steps during the run. In lock-step the
clock ``follow``s the link's simulated time: the log's time axis is then simulated time from the
run's start epoch, and a stalled process leaves no gap in it.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class EpochClock:
    """Anchors a monotonic source (``time.monotonic_ns`` unless told) to the wall clock once."""

    def __init__(self) -> None:
        self.anchor_epoch_ns = time.time_ns()
        self.anchor_monotonic_ns = time.monotonic_ns()
        self._source: Callable[[], int] = time.monotonic_ns
        self._anchor_source_ns = self.anchor_monotonic_ns

    def now_ns(self) -> int:
        """Current log time (Unix-epoch ns)."""
        return self.anchor_epoch_ns + self._source() - self._anchor_source_ns

    def wall_ns(self) -> int:
        """Wall time on the monotonic anchor, whatever the log follows (the record's ``wall_ns``)."""
        return self.anchor_epoch_ns + time.monotonic_ns() - self.anchor_monotonic_ns

    def from_source_ns(self, source_ns: int) -> int:
        """Log time of a reading of the followed source (the link's clock) taken earlier."""
        return self.anchor_epoch_ns + source_ns - self._anchor_source_ns

    def follow(self, source_ns: Callable[[], int]) -> None:
        """From now on log time is the run's start epoch plus the time ``source_ns`` has moved since
        its first reading (simulated time in lock-step)."""
        self._source = source_ns
        self._anchor_source_ns = source_ns()
