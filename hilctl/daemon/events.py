"""What the loop tells ``/hil/events``: every link event, every watchdog episode, the trip.

Link events (``hilctl_drivers.supervision``) are typed values; each becomes one ``link`` event with
its type and fields. A watchdog check that fires for many cycles in a row is one *episode*: logged
when it starts, summarised once a second while it lasts (with the count of cycles it fired), and
logged again when it clears, so a check that fires every cycle cannot flood the log and none of
its firings goes uncounted. ``counts`` holds the total cycles per check for the run's result.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from typing import Any

from hilctl.recorder.process import Recorder
from hilctl.watchdogs import Verdict, Watchdogs

#: while a check keeps firing, one summary event per this much (log) time
EPISODE_SUMMARY_S = 1.0


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


class LoopEvents:
    """Turns one cycle's link events and watchdog verdict into rate-limited, typed log events."""

    def __init__(self, recorder: Recorder, watchdogs: Watchdogs) -> None:
        self._recorder = recorder
        self._watchdogs = watchdogs
        #: the checks firing now: key -> (cycles, start t, last summary t); the loop skips ``watchdog``
        #: on a cycle with no flag while this is empty
        self.episodes: dict[str, tuple[int, float, float]] = {}
        self.link_events = 0

    def link(self, events: Sequence[object], cycle: int, t_s: float) -> None:
        """One ``link`` event per supervision event (loss, restore, late, gap, drive fault)."""
        clock = self._recorder.clock
        for ev in events:
            fields = dataclasses.asdict(ev) if dataclasses.is_dataclass(ev) and not isinstance(ev, type) else {}
            t_ns = fields.pop("t_ns", None)
            self._recorder.event(
                "link",
                cycle=cycle,
                t_s=t_s,
                type=_snake(type(ev).__name__),
                t_ns=None if t_ns is None else clock.from_source_ns(int(t_ns)),
                **fields,
            )
            self.link_events += 1

    def watchdog(self, verdict: Verdict, cycle: int, t_s: float) -> None:
        """Start, summarise and clear each check's episodes; log the trip."""
        flags = verdict.flags
        if not flags and not self.episodes:
            return
        for check, bit in self._watchdogs.bits:
            fired = bool(flags & bit)
            episode = self.episodes.get(check)
            if fired and episode is None:
                self.episodes[check] = (1, t_s, t_s)
                self._emit(check, "fired", cycle, t_s, 1, verdict.messages.get(check, ""))
            elif fired and episode is not None:
                cycles, start, last = episode
                cycles += 1
                if t_s - last >= EPISODE_SUMMARY_S:
                    self._emit(check, "firing", cycle, t_s, cycles, verdict.messages.get(check, ""), since_s=start)
                    last = t_s
                self.episodes[check] = (cycles, start, last)
            elif episode is not None:
                del self.episodes[check]
                self._emit(check, "cleared", cycle, t_s, episode[0], "", since_s=episode[1])
        if verdict.trip is not None:
            self._recorder.event(
                "fault",
                cycle=cycle,
                t_s=t_s,
                cause=verdict.cause,
                **{k: v for k, v in verdict.trip.to_dict().items() if k != "cycle"},
            )

    def _emit(
        self, check: str, state: str, cycle: int, t_s: float, cycles: int, message: str, since_s: float | None = None
    ) -> None:
        fields: dict[str, Any] = {
            "check": check,
            "state": state,
            "cycles": cycles,
            "policy": self._watchdogs.policy(check),
            "message": message,
        }
        if since_s is not None:
            fields["since_s"] = since_s
        self._recorder.event("watchdog", cycle=cycle, t_s=t_s, **fields)
