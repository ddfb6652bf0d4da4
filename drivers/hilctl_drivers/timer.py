"""One timer object paces the control loop: absolute deadlines on a monotonic clock, overruns counted.

``LoopTimer`` (realtime) keeps deadlines on the grid ``start + k * period`` in integer nanoseconds,
so rounding never accumulates and the loop never drifts: ``wait()`` sleeps until shortly before the
next deadline, spins the rest on ``perf_counter_ns`` and returns how late it woke. How early it
wakes is measured, not assumed: the margin follows the 90th percentile of how late this host's
sleeps return (at most ``spin_s``), so where sleeps wake on time (SCHED_FIFO, 1 ns timer slack)
the timer hardly spins, and where they wake late it spins just that long. A deadline that has
already passed is an overrun; the timer still blocks ``min_block_s`` then, so a SCHED_FIFO loop
that falls behind gives the CPU up once a cycle. When the loop falls a whole period or more
behind, the missed deadlines are skipped (counted in ``missed``) instead of being run back to
back, so the command rate seen by the drives never exceeds the profile's rate, and a run ends at
its duration (the grid's time) however late it ran. ``LockstepTimer`` has the same interface
over simulated time and never sleeps: its ``wait()`` advances the simulated arm by one period
(tests, sweeps: deterministic and faster than real time).

Both time the cycle's sections (``begin()`` at the top, ``section(i)`` after each part, indices
of ``SECTIONS``) on ``perf_counter_ns``: wall time, for the record's per-section fields.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable

_NS = 1_000_000_000
_perf_counter_ns = time.perf_counter_ns  # sections are timed six times a cycle: one global lookup each

#: the parts of one cycle, in order; the record has a ``<name>_s`` field for each
SECTIONS = ("sync", "advance", "collect", "compute", "write", "record")
SYNC, ADVANCE, COLLECT, COMPUTE, WRITE, RECORD = range(len(SECTIONS))


class CycleTimer(ABC):
    """Common bookkeeping of both clocks: cycle index, ideal cycle time, overrun counters."""

    def __init__(self, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.period_ns = round(period_s * _NS)
        if self.period_ns < 1:
            raise ValueError(f"period_s {period_s} is below one nanosecond")
        self.cycle = 0  # grid index of the cycle about to run: t = cycle * period
        self.waits = 0  # completed waits (= cycle minus the skipped deadlines)
        self.overruns = 0  # waits whose deadline had already passed
        self.overruns_in_a_row = 0  # consecutive overruns up to the last wait
        self.missed = 0  # whole deadlines skipped because the loop fell behind by >= one period
        self.lateness_s = 0.0  # lateness of the last wait
        self.section_s = [0.0] * len(SECTIONS)  # wall time of each section of the current cycle
        self._mark_ns = 0

    def begin(self) -> None:
        """Start timing the cycle's first section."""
        self._mark_ns = _perf_counter_ns()

    def section(self, index: int) -> None:
        """The section ``index`` (of ``SECTIONS``) ends now; the next one starts."""
        now = _perf_counter_ns()
        self.section_s[index] = (now - self._mark_ns) * 1e-9
        self._mark_ns = now

    @property
    def period_s(self) -> float:
        return self.period_ns / _NS

    @property
    def t_s(self) -> float:
        """Ideal (grid) time of the current cycle since start, in seconds: the controller's t."""
        return self.t_ns / _NS

    @property
    def t_ns(self) -> int:
        """Ideal (grid) time of the current cycle since start, in nanoseconds."""
        return self.cycle * self.period_ns

    @abstractmethod
    def busy_s(self) -> float:
        """Seconds since the last wake-up: the compute time of the cycle so far."""

    @abstractmethod
    def start(self) -> None:
        """Anchor cycle 0 at now; the first ``wait()`` returns at ``start + period`` (it starts if needed)."""

    @abstractmethod
    def wait(self) -> float:
        """Block until the next deadline; return the lateness in seconds (>= 0)."""


#: the wake-up margin's quantile of sleep lateness, and how far one cycle moves its estimate
MARGIN_QUANTILE = 0.9
MARGIN_STEP_NS = 2_000


class LoopTimer(CycleTimer):
    """Realtime pacing: sleep until a measured margin before the deadline, then spin on the clock."""

    def __init__(
        self,
        period_s: float,
        *,
        spin_s: float = 200e-6,
        min_block_s: float = 20e-6,
        clock_ns: Callable[[], int] = time.perf_counter_ns,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        super().__init__(period_s)
        if not 0 <= spin_s < period_s:
            raise ValueError(f"spin_s must be in [0, period_s), got {spin_s}")
        if not 0 < min_block_s < period_s:
            raise ValueError(f"min_block_s must be in (0, period_s), got {min_block_s}")
        self._spin_ns = round(spin_s * _NS)
        self._margin_ns = self._spin_ns  # learnt from the first sleeps on
        self._min_block_s = min_block_s
        self._clock_ns = clock_ns
        self._sleep = sleep
        self._start_ns: int | None = None
        self._deadline_ns = 0
        self._woke_ns = 0

    @property
    def started(self) -> bool:
        return self._start_ns is not None

    @property
    def start_ns(self) -> int | None:
        """Clock reading of cycle 0 (None before ``start()``)."""
        return self._start_ns

    @property
    def next_deadline_ns(self) -> int:
        """Clock value the next ``wait()`` aims at: always ``start_ns + k * period_ns``."""
        return self._deadline_ns

    @property
    def spin_margin_s(self) -> float:
        """How long before a deadline the timer wakes to spin now (learnt, at most ``spin_s``)."""
        return self._margin_ns / _NS

    def start(self) -> None:
        self._start_ns = self._clock_ns()
        self._deadline_ns = self._start_ns + self.period_ns
        self._woke_ns = self._start_ns
        self.cycle = 0
        self.waits = 0

    def busy_s(self) -> float:
        return (self._clock_ns() - self._woke_ns) / _NS

    def wait(self) -> float:
        if self._start_ns is None:
            self.start()
        deadline = self._deadline_ns
        now = self._clock_ns()
        if now >= deadline:
            self.overruns += 1
            self.overruns_in_a_row += 1
            self._sleep(self._min_block_s)  # block once a cycle, late or not
            now = self._clock_ns()
        else:
            self.overruns_in_a_row = 0
            wake = deadline - self._margin_ns
            if wake > now:
                self._sleep((wake - now) / _NS)
                now = self._clock_ns()
                self._learn(now - wake)
            else:  # already inside the margin: a sleep to the deadline still blocks once
                self._sleep((deadline - now) / _NS)
                now = self._clock_ns()
            while now < deadline:
                now = self._clock_ns()
        late_ns = now - deadline
        # a wake-up one or more whole periods late skips those deadlines, keeping the grid
        skipped = late_ns // self.period_ns
        self.missed += skipped
        self.cycle += 1 + skipped
        self.waits += 1
        self._deadline_ns = deadline + (1 + skipped) * self.period_ns
        self._woke_ns = now
        self.lateness_s = late_ns / _NS
        return self.lateness_s

    def _learn(self, sleep_late_ns: int) -> None:
        """Move the margin toward the MARGIN_QUANTILE of how late sleeps return (within [0, spin_s])."""
        if sleep_late_ns > self._margin_ns:
            margin = self._margin_ns + round(MARGIN_STEP_NS * MARGIN_QUANTILE)
        else:
            margin = self._margin_ns - round(MARGIN_STEP_NS * (1 - MARGIN_QUANTILE))
        self._margin_ns = min(max(margin, 0), self._spin_ns)


class LockstepTimer(CycleTimer):
    """Simulated time: ``wait()`` advances the arm (``advance``) by one period; never late, never sleeps."""

    def __init__(self, period_s: float, advance: Callable[[], None] | None = None) -> None:
        super().__init__(period_s)
        self._advance = advance

    def start(self) -> None:
        self.cycle = 0
        self.waits = 0

    def busy_s(self) -> float:
        """Always 0: compute time is not part of simulated time."""
        return 0.0

    def wait(self) -> float:
        if self._advance is not None:
            self._advance()
        self.cycle += 1
        self.waits += 1
        self.overruns_in_a_row = 0
        self.lateness_s = 0.0
        return 0.0
