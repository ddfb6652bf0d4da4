"""Host-side link supervision: what the driver noticed about the link, as typed events.

The driver feeds every SYNC's outcome here; events come back in ``JointSample.events`` (values,
not log lines) so the daemon's watchdogs decide the policy (warn, clamp, trip).

- ``CommLoss``: a joint answered none of ``missing_limit`` SYNCs in a row (default 3), or
  answered only late, lagging by more than ``seq_lag_limit`` commands, for ``stale_limit`` SYNCs
  in a row (default 10): a silent drive is lost at once, a slow link only once its data is old.
- ``SeqGap``: a joint answers with a seq echo stuck at an old command, lagging the last command
  sent by more than ``seq_lag_limit`` (default 2): the drive is not receiving commands. (Late
  answers after a stall also lag, but their echo advances from frame to frame.)
- ``DriveFault`` / ``FaultCleared``: an EMCY frame, its code decoded into a named fault.
- ``HeartbeatLost``: no HEARTBEAT from a node for ``heartbeat_timeout_s`` while the host was
  listening: after a pause of the host itself (``end_cycle`` calls further apart than that, e.g.
  its realtime set-up locking memory), heartbeat ages restart instead of blaming the drives.
Each event fires once on its transition, and again only after the condition has cleared.
"""

from __future__ import annotations

from dataclasses import dataclass

from hilctl.drivers.base import DriveState
from hilctl.drivers.codec import Emcy, EmcyCode


@dataclass(frozen=True, slots=True)
class CommLoss:
    """No fresh feedback of ``node`` for ``missed_cycles`` consecutive SYNCs (``late``: some came late)."""

    node: int
    missed_cycles: int
    t_ns: int
    late: bool = False


@dataclass(frozen=True, slots=True)
class CommRestored:
    """Feedback of ``node`` is back after a ``CommLoss``."""

    node: int
    t_ns: int


@dataclass(frozen=True, slots=True)
class SeqGap:
    """The seq echo of ``node`` lags the last sent command by ``lag`` (mod 16)."""

    node: int
    lag: int
    t_ns: int


@dataclass(frozen=True, slots=True)
class DriveFault:
    """An EMCY from ``node`` with a non-zero code; ``name`` is the fault's name (or ``0x....``)."""

    node: int
    code: int
    name: str
    state: DriveState
    fault_bits: int
    t_ns: int


@dataclass(frozen=True, slots=True)
class FaultCleared:
    """An EMCY with code 0: the drive's fault was reset."""

    node: int
    t_ns: int


@dataclass(frozen=True, slots=True)
class HeartbeatLost:
    """No HEARTBEAT from ``node`` for ``silent_s`` seconds."""

    node: int
    silent_s: float
    t_ns: int


LinkEvent = CommLoss | CommRestored | SeqGap | DriveFault | FaultCleared | HeartbeatLost


def fault_name(code: int) -> str:
    """Name of an EMCY code ("watchdog", "overcurrent", ...), hex for codes the protocol lacks."""
    try:
        return str(EmcyCode(code).name).lower()
    except ValueError:
        return f"0x{code:04x}"


class LinkSupervisor:
    """Per-joint counters of missed feedback, seq-echo lag and heartbeat age."""

    def __init__(self, nodes: tuple[int, ...], *, missing_limit: int = 3, stale_limit: int = 10,
                 seq_lag_limit: int = 2, heartbeat_timeout_s: float = 0.35) -> None:
        if missing_limit < 1 or stale_limit < missing_limit or seq_lag_limit < 0 or heartbeat_timeout_s <= 0:
            raise ValueError("missing_limit >= 1, stale_limit >= missing_limit, seq_lag_limit >= 0 and "
                             "heartbeat_timeout_s > 0 are required")
        self._nodes = nodes
        self._missing_limit = missing_limit
        self._stale_limit = stale_limit
        self._silent = [0] * len(nodes)
        self._prev_echo: list[int | None] = [None] * len(nodes)
        self._last_cycle_ns: int | None = None
        self._seq_lag_limit = seq_lag_limit
        self._hb_timeout_ns = int(heartbeat_timeout_s * 1e9)
        self._missed = [0] * len(nodes)
        self._lost = [False] * len(nodes)
        self._gap = [False] * len(nodes)
        self._hb_last_ns: list[int | None] = [None] * len(nodes)
        self._hb_lost = [False] * len(nodes)
        self.events: list[LinkEvent] = []

    def emcy(self, frame: Emcy, t_ns: int) -> None:
        if frame.code == EmcyCode.CLEARED:
            self.events.append(FaultCleared(frame.node, t_ns))
        else:
            self.events.append(DriveFault(frame.node, frame.code, fault_name(frame.code), frame.state,
                                          frame.fault_bits, t_ns))

    def heartbeat(self, index: int, t_ns: int) -> None:
        self._hb_last_ns[index] = t_ns
        self._hb_lost[index] = False

    def end_cycle(self, fresh: list[bool], answered: list[bool], heard: list[int | None], seq_echo: list[int],
                  last_seq: int | None, t_ns: int) -> list[LinkEvent]:
        """Account one SYNC and return (and clear) every event since the previous call.

        ``fresh``: answered with the current echo; ``answered``: some answer came while the host
        waited (``seq_echo`` holds its echo); ``heard``: the echo lag of the youngest answer since the
        last SYNC, late ones included (None: nothing at all).
        """
        host_paused = self._last_cycle_ns is not None and t_ns - self._last_cycle_ns > self._hb_timeout_ns
        self._last_cycle_ns = t_ns
        for i, node in enumerate(self._nodes):
            if answered[i] and last_seq is not None:
                lag = (last_seq - seq_echo[i]) & 0x0F
                gap = lag > self._seq_lag_limit and seq_echo[i] == self._prev_echo[i]
                if gap and not self._gap[i]:
                    self.events.append(SeqGap(node, lag, t_ns))
                self._gap[i] = gap
            if answered[i]:
                self._prev_echo[i] = seq_echo[i]
            if fresh[i]:
                self._missed[i] = self._silent[i] = 0
                if self._lost[i]:
                    self._lost[i] = False
                    self.events.append(CommRestored(node, t_ns))
            else:
                lag = heard[i]
                self._missed[i] = 0 if lag is not None and lag <= self._seq_lag_limit else self._missed[i] + 1
                self._silent[i] = 0 if lag is not None else self._silent[i] + 1
                silent = self._silent[i] >= self._missing_limit
                if (silent or self._missed[i] >= self._stale_limit) and not self._lost[i]:
                    self._lost[i] = True
                    self.events.append(CommLoss(node, self._missed[i], t_ns, late=not silent))
            last = self._hb_last_ns[i]
            if last is None or host_paused:
                self._hb_last_ns[i] = t_ns  # heartbeat expected from the first (listening) cycle on
            elif not self._hb_lost[i] and t_ns - last > self._hb_timeout_ns:
                self._hb_lost[i] = True
                self.events.append(HeartbeatLost(node, (t_ns - last) / 1e9, t_ns))
        events, self.events = self.events, []
        return events
