"""Host-side link supervision: what the driver noticed about the link, as typed events.

The driver feeds every SYNC's outcome here; events come back in ``JointSample.events`` (values,
not log lines) so the daemon's watchdogs decide the policy (warn, clamp, trip). The driver tells
how old each joint's data is in commands (``data_lag``: commands sent since the one the newest
answer echoes, unwrapped from the 5-bit echo; one command per cycle in the loop).

- ``CommLoss(late=False)``: a joint answered none of ``missing_limit`` SYNCs in a row (default 3):
  a silent drive.
- ``CommLoss(late=True)``: the joint answers, but its newest data is ``stale_limit`` commands
  old or more (default 10): answers come too late, or the drive stopped taking commands.
- ``LateFeedback``: a joint answered, but not this SYNC (an earlier SYNC's answer came late): a slow
  link, logged once per episode; its data is used, never as fresh.
- ``SeqGap``: a joint answers with its seq echo stuck on one old command while new ones are sent,
  lagging by more than ``seq_lag_limit`` (default 2): commands do not reach the drive. (Late
  answers after a stall also lag, but their echo advances from frame to frame.)
- ``DriveFault`` / ``FaultCleared``: an EMCY frame, its code decoded into a named fault.
- ``HeartbeatLost``: no HEARTBEAT from a node for ``heartbeat_timeout_s`` while the host was
  listening: after a pause of the host itself (``listen`` calls further apart than that, e.g. its
  realtime set-up locking memory), heartbeat ages restart instead of blaming the drives.
- ``ReorderedFeedback``: an answer older than one already seen (overtaken on the way): dropped,
  counted, logged once per episode; never a foreign commander.
- ``ForeignFrame`` / ``ForeignCommand`` / ``ForeignEnable`` / ``CommandMismatch`` /
  ``ResetRefused``: another commander: a frame only the host sends (COMMAND, SYNC, ESTOP,
  SESSION) heard on the bus, a feedback echoing a seq the host never sent, a drive reporting
  ENABLED after the host disabled or ESTOPped it, an enabled drive applying a torque other than
  the one sent with the seq it echoes, a drive refusing a reset or claim (EMCY 0xFF01) (see
  docs/safety.md, "One commander"). Each is reported as it is seen, with what proves it.
Each other event fires once on its transition, and again only after the condition has cleared.

A quiet SYNC (every joint answered once, naming the newest command, none of them silent, lost,
late or gapped before, no heartbeat due) moves no counter: ``end_fresh_cycle`` ends it without the
per-joint pass, and ``end_cycle`` runs for every other one.
"""

from __future__ import annotations

from dataclasses import dataclass

from hilctl_drivers.base import DriveState
from hilctl_drivers.codec import Emcy, EmcyCode
from hilctl_drivers.echo import MAX_ECHO_AGE

_NEVER_NS = 1 << 62  # a heartbeat deadline no clock reaches (every heartbeat already lost)


@dataclass(frozen=True, slots=True)
class CommLoss:
    """``node``'s feedback is lost: silent for ``missed_cycles`` SYNCs, or (``late``) its newest data
    is ``missed_cycles`` commands old."""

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
class LateFeedback:
    """``node`` answered late: its newest data is ``lag`` commands old (an episode starts)."""

    node: int
    lag: int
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


@dataclass(frozen=True, slots=True)
class ForeignFrame:
    """A frame only the host sends heard on the bus: someone else sent it (``node`` 0: SYNC/ESTOP)."""

    node: int
    arbitration_id: int
    data_hex: str
    t_ns: int


@dataclass(frozen=True, slots=True)
class ForeignCommand:
    """``node`` latched a command the host never sent: its echo ``seq_echo`` names a seq past
    ``last_seq``, the host's newest (both as the echo's low bits)."""

    node: int
    seq_echo: int
    last_seq: int
    t_ns: int


@dataclass(frozen=True, slots=True)
class CommandMismatch:
    """Enabled ``node`` applies ``applied_nm`` where the host sent ``sent_nm`` with the seq it echoes
    (``seq_echo``): it latched another commander's command."""

    node: int
    seq_echo: int
    sent_nm: float
    applied_nm: float
    t_ns: int


@dataclass(frozen=True, slots=True)
class ResetRefused:
    """``node`` refused a reset or claim (EMCY 0xFF01): someone without its session tried."""

    node: int
    state: DriveState
    t_ns: int


@dataclass(frozen=True, slots=True)
class ReorderedFeedback:
    """``node`` answered with data ``behind`` commands older than an answer already seen."""

    node: int
    behind: int
    t_ns: int


@dataclass(frozen=True, slots=True)
class ForeignEnable:
    """``node`` reported ENABLED after the host disabled or ESTOPped it (and saw it leave ENABLED)."""

    node: int
    t_ns: int


LinkEvent = (
    CommLoss
    | CommRestored
    | LateFeedback
    | SeqGap
    | DriveFault
    | FaultCleared
    | HeartbeatLost
    | ForeignFrame
    | ForeignCommand
    | ForeignEnable
    | CommandMismatch
    | ResetRefused
    | ReorderedFeedback
)
#: the events that prove another commander (the ``foreign_commander`` check)
Foreign = ForeignFrame | ForeignCommand | ForeignEnable | CommandMismatch | ResetRefused


def fault_name(code: int) -> str:
    """Name of an EMCY code ("watchdog", "overcurrent", ...), hex for codes the protocol lacks."""
    try:
        return str(EmcyCode(code).name).lower()
    except ValueError:
        return f"0x{code:04x}"


class LinkSupervisor:
    """Per-joint counters of silent SYNCs, data age, stuck echoes and heartbeat age."""

    def __init__(
        self,
        nodes: tuple[int, ...],
        *,
        missing_limit: int = 3,
        stale_limit: int = 10,
        seq_lag_limit: int = 2,
        heartbeat_timeout_s: float = 0.35,
    ) -> None:
        if (
            missing_limit < 1
            or not missing_limit <= stale_limit <= MAX_ECHO_AGE
            or seq_lag_limit < 0
            or heartbeat_timeout_s <= 0
        ):
            raise ValueError(
                f"missing_limit >= 1, missing_limit <= stale_limit <= {MAX_ECHO_AGE} (the 5-bit echo), "
                "seq_lag_limit >= 0 and heartbeat_timeout_s > 0 are required"
            )
        n = len(nodes)
        self._nodes = nodes
        self._missing_limit = missing_limit
        self._stale_limit = stale_limit
        self._seq_lag_limit = seq_lag_limit
        self._hb_timeout_ns = int(heartbeat_timeout_s * 1e9)
        self._silent = [0] * n
        self._lost = [False] * n
        self._gap = [False] * n
        self._late = [False] * n
        self._hb_last_ns: list[int | None] = [None] * n
        self._hb_lost = [False] * n
        self._listened_ns: int | None = None
        # the quiet cycle (``end_fresh_cycle``): no joint silent, lost, late or gapped, every
        # heartbeat age known, and the first time (ns) one of them may expire
        self._clear = False
        self._hb_due_ns = 0
        self.events: list[LinkEvent] = []

    def emcy(self, frame: Emcy, t_ns: int) -> None:
        if frame.code == EmcyCode.RESET_REFUSED:
            self.events.append(ResetRefused(frame.node, frame.state, t_ns))
        elif frame.code == EmcyCode.CLEARED:
            self.events.append(FaultCleared(frame.node, t_ns))
        else:
            self.events.append(
                DriveFault(frame.node, frame.code, fault_name(frame.code), frame.state, frame.fault_bits, t_ns)
            )

    def foreign(self, event: Foreign) -> None:
        """Another commander showed itself; reported in this cycle's events."""
        self.events.append(event)

    def event(self, event: LinkEvent) -> None:
        """Something the driver classified (e.g. a reordered answer); reported in this cycle's events."""
        self.events.append(event)

    def heartbeat(self, index: int, t_ns: int) -> None:
        self._hb_last_ns[index] = t_ns
        self._hb_lost[index] = False
        self._hb_due_ns = self._next_hb_due_ns()

    def _next_hb_due_ns(self) -> int:
        """The first time a heartbeat that is not already lost expires (a watched age: none unknown)."""
        due = _NEVER_NS
        for last, lost in zip(self._hb_last_ns, self._hb_lost):
            if last is None:
                return -1  # an unknown age starts at the next end_cycle
            if not lost:
                due = min(due, last + self._hb_timeout_ns)
        return due

    def listen(self, t_ns: int) -> None:
        """The host reads the bus now; after a pause longer than the heartbeat timeout, restart the
        heartbeat ages (the host cannot tell a silent drive from its own absence)."""
        last, self._listened_ns = self._listened_ns, t_ns
        if last is not None and t_ns - last > self._hb_timeout_ns:
            self._hb_last_ns = [t_ns if h is not None else None for h in self._hb_last_ns]
            self._hb_due_ns = self._next_hb_due_ns()

    def end_fresh_cycle(self, t_ns: int) -> list[LinkEvent] | None:
        """``end_cycle`` for a SYNC every joint answered (fresh: no data lag) when nothing would
        move: no joint silent, lost, late or gapped before it and no heartbeat expiring. Returns
        (and clears) the events since the previous call, or None when ``end_cycle`` must run."""
        if not self._clear or t_ns > self._hb_due_ns:
            return None
        events, self.events = self.events, []
        return events

    def end_cycle(
        self, fresh: list[bool], heard: list[bool], data_lag: list[int], stuck: list[bool], t_ns: int
    ) -> list[LinkEvent]:
        """Account one SYNC and return (and clear) every event since the previous call.

        Per joint: ``fresh``, answered with this SYNC's echo; ``heard``, any answer since the last
        SYNC (late ones included); ``data_lag``, commands since the one the newest answer echoes;
        ``stuck``, that answer's echo did not move although commands were sent.
        """
        for i, node in enumerate(self._nodes):
            gap = stuck[i] and data_lag[i] > self._seq_lag_limit
            if gap and not self._gap[i]:
                self.events.append(SeqGap(node, data_lag[i], t_ns))
            self._gap[i] = gap
            self._silent[i] = 0 if heard[i] else self._silent[i] + 1
            late = heard[i] and not fresh[i]
            if late and not self._late[i] and not self._lost[i]:
                self.events.append(LateFeedback(node, data_lag[i], t_ns))
            self._late[i] = late
            if fresh[i]:
                if self._lost[i]:
                    self._lost[i] = False
                    self.events.append(CommRestored(node, t_ns))
            elif not self._lost[i]:
                silent = self._silent[i] >= self._missing_limit
                if silent or data_lag[i] >= self._stale_limit:
                    self._lost[i] = True
                    self.events.append(
                        CommLoss(node, self._silent[i] if silent else data_lag[i], t_ns, late=not silent)
                    )
            last = self._hb_last_ns[i]
            if last is None:
                self._hb_last_ns[i] = t_ns  # heartbeat expected from the first cycle on
            elif not self._hb_lost[i] and t_ns - last > self._hb_timeout_ns:
                self._hb_lost[i] = True
                self.events.append(HeartbeatLost(node, (t_ns - last) / 1e9, t_ns))
        self._clear = not (any(self._silent) or any(self._lost) or any(self._late) or any(self._gap))
        self._hb_due_ns = self._next_hb_due_ns()
        events, self.events = self.events, []
        return events
