"""``CanArmDriver``: the joint protocol over any python-can bus (socketcan, socketcand, virtual, zenoh).

One ``read()`` is one SYNC: pending frames are drained (late feedback, EMCY, STATUS, HEARTBEAT),
SYNC goes out, then one FEEDBACK per joint is collected. ``write(tau)`` sends one COMMAND per joint
(with ``coalesce_commands``, it goes out with the next SYNC, as one write: see docs/protocol.md);
the drives latch it on the next SYNC, so a command acts one period after it is computed.

A feedback is this SYNC's answer (``fresh``) when its seq echo names the last command sent
(``EchoTracker`` unwraps the 5-bit echo; frames keep their order on every bus here, so the drive
has latched that command by this SYNC). An older echo is an earlier SYNC's answer that comes late
(after a stall: the echoes advance from frame to frame) or a drive that stopped receiving
commands (the echo is held: supervision reports a sequence gap). Every answer, late ones
included, carries the newest values the host has, so it fills the sample; only this SYNC's
answer makes it ``fresh``. Supervision judges the data by its age in commands;
``late_feedback`` counts the answers that were not fresh.

An answer whose echo steps back (overtaken on the way) is ``reordered``: counted
(``reordered_feedback``, a ``ReorderedFeedback`` event per episode) and dropped, since the host
already has newer data. FEEDBACK's position wraps every 16.78 rad; the driver unwraps it against
its last value and anchors it on the drive's POSITION frame (the whole counter), and a joint is
fresh only once anchored.

One commander: the host knows what it sent, so it reports (``ForeignFrame``, ``ForeignCommand``,
``ForeignEnable``, ``CommandMismatch``) any COMMAND, SYNC or ESTOP it hears on the bus (buses
here never deliver a sender's own frames), a feedback echoing a seq past its newest, a drive
reporting ENABLED after the host disabled or ESTOPped it, and an enabled drive reporting a torque
other than the one the host sent with the seq it echoes (a second commander that follows the echo
and gets its command latched first). Each costs the hot path a few list lookups per feedback.

Ownership: ``enable()`` draws a session value (32 random bits) per call and claims every drive
with it (SESSION frames); a latched drive (ESTOP, watchdog, fault) is reset only with the value
that claimed it (``docs/safety.md``, "ESTOP latch").

The driver does not know what is behind the bus: ``sync()`` drains and sends SYNC, ``collect()``
waits for the answers up to ``feedback_timeout_s`` (an in-process simulated arm answers inside
the first ``recv``, so nothing waits). Supervision and stamps read ``clock_ns``, the link's clock
(simulated time in lock-step), so a stalled host process changes nothing but wall time.
"""

from __future__ import annotations

import secrets
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, cast

import can
import numpy as np
from numpy.typing import NDArray

from hilctl.exceptions import CommLossError, DriveFaultError
from hilctl_drivers.base import ArmDriver, DriveState, JointInfo, JointSample
from hilctl_drivers.bus import send_all
from hilctl_drivers.codec import (
    COMMAND_BASE,
    ESTOP_ID,
    FEEDBACK_BASE,
    FEEDBACK_TORQUE_NM_PER_LSB,
    NODE_IDS,
    POSITION_WINDOW_RAD,
    SESSION_BASE,
    SYNC_ID,
    TORQUE_NM_PER_LSB,
    CommandEncoder,
    Decoder,
    Emcy,
    Estop,
    Heartbeat,
    Position,
    Session,
    SessionAction,
    Status,
    message,
    sync_message,
)
from hilctl_drivers.echo import ECHO_MASK, MAX_CANDIDATE_AGE, EchoTracker
from hilctl_drivers.supervision import (
    CommandMismatch,
    ForeignCommand,
    ForeignEnable,
    ForeignFrame,
    LinkSupervisor,
    ReorderedFeedback,
)
from hilctl_drivers.unix_bus import CLASSIC_FRAME, MAX_DATAGRAM, unpack_classic

#: frames one collect() handles at most, per joint (a cycle brings a few: feedback, EMCY, STATUS)
MAX_FRAMES_PER_JOINT = 32
_NOT_ENABLED_RECOVERABLE = (DriveState.FAULT, DriveState.TORQUE_OFF, DriveState.SAFE_HOLD)
_ENABLED = DriveState.ENABLED
#: ids only a host sends: hearing one means another commander is on the bus
_HOST_IDS = frozenset({ESTOP_ID, SYNC_ID, *(COMMAND_BASE + n for n in NODE_IDS), *(SESSION_BASE + n for n in NODE_IDS)})
#: an applied torque this close to the one sent is the same command (both grids' rounding)
APPLIED_TOLERANCE_NM = FEEDBACK_TORQUE_NM_PER_LSB / 2 + TORQUE_NM_PER_LSB / 2 + 1e-6
_SENT_RING = MAX_CANDIDATE_AGE + 1  # torques sent, per joint, by command count mod this
_HALF_WINDOW_RAD = POSITION_WINDOW_RAD / 2
#: a SocketCAN row (``struct can_frame``): its bytes, and where its data starts
_ROW, _DATA = CLASSIC_FRAME.size, 8
_SYNC_ROW = CLASSIC_FRAME.pack(SYNC_ID, 1, b"")  # its counter goes in at ``_DATA``
#: command sets a row buffer holds before the SYNC that latches them (more are sent ahead)
_TX_SETS = 4


def _show(values: list[bool], shown: list[bool], out: NDArray[np.bool_]) -> None:
    """Copy ``values`` into the sample's array ``out`` and into ``shown``, what it holds (per
    element: cheaper than numpy from a list at these sizes)."""
    for i, v in enumerate(values):
        out[i] = shown[i] = v


class CanArmDriver(ArmDriver):
    """An arm of CAN joint drives, one node id per joint (see ``docs/protocol.md``)."""

    def __init__(
        self,
        bus: can.BusABC,
        joints: tuple[JointInfo, ...],
        *,
        feedback_timeout_s: float = 0.002,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        enable_timeout_s: float = 1.0,
        missing_limit: int = 3,
        stale_limit: int = 10,
        seq_lag_limit: int = 2,
        heartbeat_timeout_s: float = 0.35,
        own_bus: bool = False,
        coalesce_commands: bool = False,
        rows: bool = True,
    ) -> None:
        super().__init__(joints, feedback_timeout_s=feedback_timeout_s, torque_lsb_nm=TORQUE_NM_PER_LSB)
        nodes = tuple(j.node_id for j in joints)
        if len(set(nodes)) != len(nodes):
            raise ValueError(f"joint node ids must be distinct, got {nodes}")
        if not enable_timeout_s > 0:
            raise ValueError("enable_timeout_s must be > 0")
        self._bus = bus
        # a bus that checks its senders (the unix bus) hands over what it refused: foreign frames
        self._take_refused: Callable[[], Sequence[Any]] | None = getattr(bus, "take_foreign", None)
        self._clock_ns = clock_ns
        self._enable_timeout_s = enable_timeout_s
        self._own_bus = own_bus
        self._coalesce = coalesce_commands
        self._unsent: list[can.Message] = []  # COMMANDs waiting for the next SYNC (coalesce_commands)
        # the row path, on a bus that takes and gives SocketCAN rows (``send_rows``/``recv_rows``: the
        # unix and in-process buses): a cycle's frames are encoded into ``_tx`` and sent in one call,
        # answers land in ``_rx`` and FEEDBACK rows are decoded from it, with no message object
        self._rows = rows and hasattr(bus, "send_rows") and hasattr(bus, "recv_rows")
        self._nodes = nodes
        self._index = {n: i for i, n in enumerate(nodes)}
        self._decoder = Decoder(nodes)
        self._encoder = CommandEncoder(nodes)
        self._feedback_index = {FEEDBACK_BASE + n: i for i, n in enumerate(nodes)}
        self._supervisor = LinkSupervisor(
            nodes,
            missing_limit=missing_limit,
            stale_limit=stale_limit,
            seq_lag_limit=seq_lag_limit,
            heartbeat_timeout_s=heartbeat_timeout_s,
        )
        n = len(joints)
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._tau = np.zeros(n)
        self._states = [DriveState.DISABLED] * n
        self._fresh = [False] * n
        self._heard = [False] * n  # any answer since the last SYNC, late ones included
        self._none = [False] * n  # what ``fresh`` and ``heard`` start each SYNC as
        self._answered_twice = False  # a joint answered again after its fresh answer of this SYNC
        self._echoes = [EchoTracker() for _ in range(n)]
        self._anchor: list[float | None] = [None] * n  # a POSITION waiting for its FEEDBACK
        self._anchored = [False] * n  # the position has been anchored on a POSITION frame
        self._q_last = [0.0] * n  # the last unwrapped position of each joint
        self._sent_nm = [[0.0] * _SENT_RING for _ in range(n)]  # torque sent, by command count
        self._mismatch = [False] * n  # in an episode of applied torque != sent
        self._reordered = [False] * n  # in an episode of reordered answers
        # a drive may saturate below the host's clamp, at no less than the smallest joint limit
        self._clamp_floor_nm = min(j.torque_limit_nm for j in joints) - APPLIED_TOLERANCE_NM
        self._claimed: list[int | None] = [None] * n  # the session value each drive was claimed with
        self._enable_heard = [False] * n  # answered during enable(): a dead drive vs a refusing one
        self._collecting = False
        self._sync_counter = 0
        self._cmds = 0  # commands sent; the wire seq is its low 8 bits, the echo its low 4
        self._all_enable = [True] * n
        self._carried: list[object] = []  # link events seen in enable()/disable(), for the next sample
        self._sync_t_ns = 0
        self._max_frames = MAX_FRAMES_PER_JOINT * n
        self._no_reset = [False] * n
        self._lag = [0] * n
        self._stuck = [False] * n
        self._want_enabled = [False] * n  # the host asked for ENABLED (enable() until disable/ESTOP)
        self._seen_off = [False] * n  # seen out of ENABLED since the host stopped asking for it
        # the loop's sample, refilled in place by every collect() (read() hands out copies); its
        # ``fresh`` and ``heard`` arrays are written only where they change (``_shown``: what they hold)
        self._heard_out = np.zeros(n, dtype=bool)
        self._sample = JointSample(
            0, 0, self._q, self._qd, self._tau, tuple(self._states), np.zeros(n, dtype=bool), heard=self._heard_out
        )
        self._fresh_shown, self._heard_shown = [False] * n, [False] * n
        self.status: list[Status | None] = [None] * n
        self.late_feedback = 0
        self.reordered_feedback = 0
        self._tx = bytearray(_ROW * (_TX_SETS * n + 1))
        self._tx_view = memoryview(self._tx)
        self._tx_rows = 0  # COMMAND rows waiting in ``_tx`` for the next SYNC
        self._cmd_heads = [CLASSIC_FRAME.pack(arb, 8, b"")[:_DATA] for arb in self._encoder.ids]
        self._rx = bytearray(MAX_DATAGRAM)  # a unix-bus datagram's worth
        self._rx_view = memoryview(self._rx)
        self._rx_at = self._rx_n = 0  # rows received, and handled so far (the rest wait for the next drain)
        self._take = self._take_rows if self._rows else self._take_messages

    @property
    def decoder(self) -> Decoder:
        """The host decoder; ``decoder.rejected`` counts refused frames per reason."""
        return self._decoder

    # ------------------------------------------------------------------ frames in

    def _handle(self, msg: can.Message, t_ns: int) -> None:
        arbitration_id = msg.arbitration_id
        i = self._feedback_index.get(arbitration_id)
        if i is not None and not msg.is_extended_id:  # the hot path: no frame object
            values = self._decoder.feedback(arbitration_id, msg.data)
            if values is not None:
                self._on_feedback(i, *values)
            return
        if msg.arbitration_id in _HOST_IDS and not msg.is_extended_id:
            node = msg.arbitration_id - COMMAND_BASE if msg.arbitration_id > SYNC_ID else 0
            self._supervisor.foreign(ForeignFrame(node, msg.arbitration_id, bytes(msg.data).hex(), t_ns))
            return
        frame = self._decoder.decode(msg.arbitration_id, msg.data, extended=msg.is_extended_id)
        if frame is None:
            return
        if isinstance(frame, Emcy):
            i = self._index[frame.node]
            self._states[i] = frame.state
            self._supervisor.emcy(frame, t_ns)
            if not self._want_enabled[i]:
                self._unasked(i, frame.state)
        elif isinstance(frame, Heartbeat):
            i = self._index[frame.node]
            self._supervisor.heartbeat(i, t_ns)
            if not self._want_enabled[i]:
                self._unasked(i, frame.state)
        elif isinstance(frame, Position):
            self._anchor[self._index[frame.node]] = frame.position_rad
        elif isinstance(frame, Status):
            self.status[self._index[frame.node]] = frame

    def _on_feedback(self, i: int, state: DriveState, echo: int, q: float, qd: float, tau: float) -> None:
        if self._fresh[i]:
            self._answered_twice = True
        self._heard[i] = self._enable_heard[i] = True
        # answers come in order: each one is the newest, even a second one in this cycle
        tracker, cmds = self._echoes[i], self._cmds
        echoed = tracker.answer(echo, cmds)
        foreign = tracker.foreign
        if tracker.reordered or foreign:
            late = tracker.reordered
            if foreign and state is _ENABLED:
                ours = self._sent_with(i, echo, cmds, tau)
                if ours is not None:  # its torque is one we sent with those bits: ours, late, not foreign
                    echoed, late = ours, True
            if late:  # older than what the host has: counted, never used
                self.reordered_feedback += 1
                if not self._reordered[i]:
                    self._reordered[i] = True
                    self._supervisor.event(ReorderedFeedback(self._nodes[i], cmds - echoed, self._sync_t_ns))
                return
            self._supervisor.foreign(ForeignCommand(self._nodes[i], echo, cmds & ECHO_MASK, self._sync_t_ns))
        reordered = self._reordered
        if reordered[i]:
            reordered[i] = False
        last = self._q_last[i]
        if self._anchor[i] is None and self._anchored[i]:  # the hot path: unwrap against the last value
            if not -_HALF_WINDOW_RAD < last - q < _HALF_WINDOW_RAD:
                q += POSITION_WINDOW_RAD * round((last - q) / POSITION_WINDOW_RAD)
        else:
            q = self._unwrap(i, q)
        self._q_last[i] = q
        if not self._want_enabled[i]:
            self._unasked(i, state)
        if state is _ENABLED and not foreign:
            if not tracker.certain and self._collecting:
                proved = self._sent_with(i, tracker.echoed & ECHO_MASK, cmds, tau)
                if proved is not None:
                    tracker.anchor(proved)
            count = tracker.echoed
            if tracker.certain and count > 0 and cmds - count < _SENT_RING:
                if -APPLIED_TOLERANCE_NM <= tau - self._sent_nm[i][count % _SENT_RING] <= APPLIED_TOLERANCE_NM:
                    self._mismatch[i] = False  # the hot path: applied as sent
                else:
                    self._check_applied(i, tracker, cmds, tau)
        if self._collecting and tracker.certain and tracker.echoed == cmds and self._anchored[i]:
            self._fresh[i] = True
        else:
            self.late_feedback += 1
        self._q[i] = q
        self._qd[i] = qd
        self._tau[i] = tau
        self._states[i] = state

    def _unwrap(self, i: int, q: float) -> float:
        """The whole position from FEEDBACK's wrapping field: the POSITION frame sent just before
        it when there is one (and it agrees with the field), else the turn nearest the last value."""
        anchor = self._anchor[i]
        if anchor is not None:
            self._anchor[i] = None
            turns = round((anchor - q) / POSITION_WINDOW_RAD)
            if abs(q + turns * POSITION_WINDOW_RAD - anchor) < 1e-6:
                self._anchored[i] = True
                return anchor
        if self._anchored[i]:
            return q + POSITION_WINDOW_RAD * round((self._q_last[i] - q) / POSITION_WINDOW_RAD)
        return q

    def _sent_with(self, i: int, echo: int, cmds: int, tau: float) -> int | None:
        """The one command (up to 255 back) with these echo bits whose torque an enabled drive
        applying ``tau`` was sent; None when none or several match (the torque proves nothing)."""
        sent, found = self._sent_nm[i], None
        for c in EchoTracker.candidates(cmds, echo):
            if -APPLIED_TOLERANCE_NM <= tau - sent[c % _SENT_RING] <= APPLIED_TOLERANCE_NM:
                if found is not None:
                    return None
                found = c
        return found

    def _check_applied(self, i: int, tracker: EchoTracker, cmds: int, tau: float) -> None:
        """An enabled drive applies what the host sent with the seq it echoes (or saturates it).
        A torque we sent with the same bits 32k commands off is ours: the count had slipped."""
        count = tracker.echoed
        sent = self._sent_nm[i][count % _SENT_RING]
        ok = tau * sent > 0 and abs(tau) < abs(sent) and abs(tau) >= self._clamp_floor_nm
        if not ok:
            ours = self._sent_with(i, count & ECHO_MASK, cmds, tau)
            if ours is not None:
                tracker.anchor(ours)
                ok = True
        if not ok and not self._mismatch[i]:
            self._supervisor.foreign(CommandMismatch(self._nodes[i], count & ECHO_MASK, sent, tau, self._sync_t_ns))
        self._mismatch[i] = not ok

    def _unasked(self, i: int, state: DriveState) -> None:
        """A state report while the host does not want joint ``i`` enabled: ENABLED after it was seen
        out of ENABLED is an enable someone else sent."""
        if state is not DriveState.ENABLED:
            self._seen_off[i] = True
        elif self._seen_off[i]:
            self._seen_off[i] = False  # once per episode
            self._supervisor.foreign(ForeignEnable(self._nodes[i], self._clock_ns()))

    def _drain(self, t_ns: int) -> None:
        self._supervisor.listen(t_ns)
        if self._take_refused is not None:
            for f in self._take_refused():
                node = f.arbitration_id - COMMAND_BASE if COMMAND_BASE < f.arbitration_id <= COMMAND_BASE + 7 else 0
                self._supervisor.foreign(ForeignFrame(node, f.arbitration_id, f.data.hex(), t_ns))
        if self._rows and self._rx_at == self._rx_n:  # the quiet cycle: one call finds the bus empty
            n = self._bus.recv_rows(self._rx_view, 0.0)  # type: ignore[attr-defined]
            if not n and not self._bus.pending_frames:  # type: ignore[attr-defined]
                return
            self._rx_at, self._rx_n = 0, n
        self._take(t_ns, 0.0, sys.maxsize, False)

    def _take_messages(self, t_ns: int, timeout_s: float, frames: int, until_fresh: bool) -> None:
        """Frames from the bus, each through ``_handle``: at most ``frames``, until nothing comes within
        ``timeout_s`` (what has arrived is always taken, even past it: a descheduled host must not
        turn answers that are there into late ones) or, with ``until_fresh``, every joint is fresh."""
        fresh, monotonic, recv, handle = self._fresh, time.monotonic, self._bus.recv, self._handle
        deadline = monotonic() + timeout_s
        for _ in range(frames):
            if until_fresh and all(fresh):
                break
            msg = recv(max(deadline - monotonic(), 0.0))
            if msg is None:
                break
            handle(msg, t_ns)

    def _take_rows(self, t_ns: int, timeout_s: float, frames: int, until_fresh: bool) -> None:
        """``_take_messages`` on the row path: rows received into ``_rx`` are handled one by one, in
        order (a FEEDBACK row of a node goes to ``_on_feedback`` from its bytes, any other row as the
        message it is through ``_handle``); rows left when every joint is fresh wait for the next call,
        as frames left on the bus do. A frame no row holds (a datagram of CAN FD frames) comes as a
        message. An empty bus costs one ``recv_rows``."""
        fresh = self._fresh
        if until_fresh and all(fresh):
            return
        bus, view, index = self._bus, self._rx_view, self._feedback_index
        feedback, on_feedback, rows = self._decoder.feedback, self._on_feedback, CLASSIC_FRAME.iter_unpack
        deadline = time.monotonic() + timeout_s
        at, n = self._rx_at, self._rx_n
        try:
            while frames > 0:
                if at == n:
                    at, n = 0, bus.recv_rows(view, max(deadline - time.monotonic(), 0.0))  # type: ignore[attr-defined]
                    if not n:
                        if bus.pending_frames:  # type: ignore[attr-defined]
                            msg = bus.recv(0.0)
                        elif (left := deadline - time.monotonic()) > 0:
                            msg = bus.recv(left)  # a datagram the bus refused: wait on for the time left
                        else:
                            return
                        if msg is None:
                            return
                        self._handle(msg, t_ns)
                        frames -= 1
                        if until_fresh and all(fresh):
                            return
                        continue
                for arbitration_id, length, data in rows(view[at * _ROW : n * _ROW]):
                    at += 1
                    frames -= 1
                    i = index.get(arbitration_id)  # a standard id: the flag bits make any other no key
                    if i is not None and length == 8:  # the hot path: no frame object
                        values = feedback(arbitration_id, data)
                        if values is not None:
                            on_feedback(i, *values)
                            if until_fresh and all(fresh):  # only a FEEDBACK makes a joint fresh
                                return
                    else:  # a FEEDBACK can come this way too (an error-flagged one, a length byte over 8)
                        self._handle(unpack_classic(view[(at - 1) * _ROW : at * _ROW], "", 0.0)[0], t_ns)
                        if until_fresh and all(fresh):
                            return
                    if not frames:
                        return
        finally:
            self._rx_at, self._rx_n = at, n

    # ------------------------------------------------------------------ hooks

    def _open(self) -> None:
        self._drain(self._clock_ns())

    def _internal_cycle(self) -> JointSample:
        self._sync()
        sample = self._collect(self._timeout_s)
        self._carried += sample.events
        return sample.copy()

    def _sync(self) -> None:
        t_ns = self._sync_t_ns = self._clock_ns()
        self._drain(t_ns)
        self._fresh[:] = self._none
        self._answered_twice = False
        self._collecting = True
        self._sync_counter = (self._sync_counter + 1) & 0xFF
        if self._rows:  # the cycle's COMMAND rows, then the SYNC that latches them: one call
            k, self._tx_rows = self._tx_rows, 0
            o = k * _ROW
            tx = self._tx
            tx[o : o + _ROW] = _SYNC_ROW
            tx[o + _DATA] = self._sync_counter
            self._bus.send_rows(self._tx_view[: o + _ROW], k + 1)  # type: ignore[attr-defined]
            return
        sync = sync_message(self._sync_counter)
        if self._unsent:  # the cycle's COMMANDs, then the SYNC that latches them: one write
            frames, self._unsent = self._unsent, []
            frames.append(sync)
            send_all(self._bus, frames)
        else:
            self._bus.send(sync)

    def _collect(self, timeout_s: float) -> JointSample:
        t_ns = self._sync_t_ns
        fresh, heard = self._fresh, self._heard
        try:
            self._take(t_ns, timeout_s, self._max_frames, True)  # a flood cannot hold the loop
            # the quiet cycle: every joint's one answer named the newest command (no data lag)
            ended = self._supervisor.end_fresh_cycle(t_ns) if all(fresh) and not self._answered_twice else None
            if ended is None:
                lag, stuck, cmds = self._lag, self._stuck, self._cmds
                for i, e in enumerate(self._echoes):
                    lag[i], stuck[i] = cmds - e.echoed, e.stuck
                ended = self._supervisor.end_cycle(fresh, heard, lag, stuck, t_ns)
            events = cast("list[object]", ended)  # the sample's events: values of any type
            if self._carried:  # events seen during enable()/disable() are not lost
                events, self._carried = [*self._carried, *events], []
        finally:
            self._collecting = False
            if heard != self._heard_shown:  # a quiet cycle writes nothing
                _show(heard, self._heard_shown, self._heard_out)
            heard[:] = self._none
        if fresh != self._fresh_shown:
            _show(fresh, self._fresh_shown, self._sample.fresh)
        sample = self._sample
        sample.t_ns, sample.seq, sample.events = t_ns, self._sync_counter, events
        sample.states = tuple(self._states)
        return sample

    def _write(self, tau_nm: list[float]) -> None:
        self._send_commands(tau_nm, enable=self._all_enable)

    def counters(self) -> dict[str, Any]:
        """Base counters plus late answers, refused frames by reason and each drive's last STATUS."""
        out = super().counters()
        out["late_feedback"] = self.late_feedback
        out["reordered_feedback"] = self.reordered_feedback
        out["rejected_frames"] = dict(self._decoder.rejected)
        out["last_status"] = {
            str(node): (
                None
                if st is None
                else {
                    "fault_bits": st.fault_bits,
                    "warning_bits": st.warning_bits,
                    "temp_motor_c": st.temp_motor_c,
                    "temp_drive_c": st.temp_drive_c,
                    "bus_voltage_v": st.bus_voltage_v,
                }
            )
            for node, st in zip(self._nodes, self.status)
        }
        return out

    def _send_commands(self, tau: list[float] | NDArray[np.float64], enable: list[bool]) -> None:
        self._cmds += 1
        torques = tau.tolist() if isinstance(tau, np.ndarray) else tau
        slot = self._cmds % _SENT_RING
        for i, t in enumerate(torques):
            self._sent_nm[i][slot] = t
        if self._rows:
            self._command_rows(torques, enable)
            return
        frames = self._encoder.encode(torques, enable, self._no_reset, self._cmds)  # resets go by SESSION
        if self._coalesce:
            self._unsent += frames
        else:
            send_all(self._bus, frames)

    def _command_rows(self, torques: list[float], enable: list[bool]) -> None:
        """``_send_commands`` on the row path: the COMMANDs as rows in ``_tx``, behind any still waiting
        for the SYNC (sent now without ``coalesce_commands``)."""
        tx, n, k = self._tx, len(self._nodes), self._tx_rows
        if k + n > _TX_SETS * n:  # no room: the waiting ones go ahead (the drives latch the newest)
            self._bus.send_rows(self._tx_view[: k * _ROW], k)  # type: ignore[attr-defined]
            k = 0
        o = k * _ROW
        for head in self._cmd_heads:
            tx[o : o + _DATA] = head
            o += _ROW
        self._encoder.encode_into(tx, k * _ROW + _DATA, _ROW, torques, enable, self._no_reset, self._cmds)
        k += n
        if self._coalesce:
            self._tx_rows = k
        else:
            self._bus.send_rows(self._tx_view[: k * _ROW], k)  # type: ignore[attr-defined]

    def _enable(self) -> None:
        """Reset latched drives with the session that claimed them, claim every drive not enabled
        with this call's new session, then enable, until every drive reports ENABLED.

        ``_claimed`` holds the value each drive holds: a claim sent to a DISABLED drive is taken
        (a latched drive is never DISABLED), one sent behind a reset is taken once the drive is
        seen out of its latch, so no reset ever names a value the drive does not hold."""
        deadline = time.monotonic() + self._enable_timeout_s
        n = len(self._nodes)
        zero = np.zeros(n)
        session = secrets.randbits(32)  # per enable(): a stranger cannot guess it, a second host not count to it
        behind_reset: list[int | None] = [None] * n  # a claim sent behind a reset, not seen taken yet
        self._enable_heard = [False] * n
        self._want_enabled = [True] * n
        sample = self._internal_cycle()
        while True:
            if all(sample.fresh) and all(s is DriveState.ENABLED for s in sample.states):
                return
            if time.monotonic() > deadline:
                dead = [n for n, heard in zip(self._nodes, self._enable_heard) if not heard]
                if dead:
                    raise CommLossError(f"no feedback from drives {dead} while enabling")
                raise DriveFaultError(
                    f"drives did not enable: states {[s.name for s in sample.states]}"
                    " (a drive latched by another session stays latched until it is power-cycled)"
                )
            frames: list[can.Message] = []
            for i, (node, state) in enumerate(zip(self._nodes, sample.states)):
                taken = behind_reset[i]
                if taken is not None and state not in _NOT_ENABLED_RECOVERABLE:
                    self._claimed[i], behind_reset[i] = taken, None  # the reset took, so did the claim
                claimed = self._claimed[i]
                if state is DriveState.DISABLED:
                    frames.append(message(Session(node, session, SessionAction.CLAIM)))
                    self._claimed[i] = session
                elif state in _NOT_ENABLED_RECOVERABLE and claimed is not None and sample.fresh[i]:
                    # only on a fresh answer: a late one predates the reset already sent
                    frames.append(message(Session(node, claimed, SessionAction.RESET)))
                    frames.append(message(Session(node, session, SessionAction.CLAIM)))
                    behind_reset[i] = session
            send_all(self._bus, frames)  # ahead of the enable commands
            self._send_commands(zero, enable=[True] * n)
            sample = self._internal_cycle()

    def _disable(self) -> None:
        n = len(self._nodes)
        self._stop_asking()
        for _ in range(3):
            self._send_commands(np.zeros(n), enable=[False] * n)
            sample = self._internal_cycle()
            if all(s is not DriveState.ENABLED for s in sample.states):
                return

    def _estop(self, reason: int) -> None:
        self._stop_asking()
        self._unsent, self._tx_rows = [], 0  # no torque goes out after an ESTOP
        self._bus.send(message(Estop(reason)))

    def _stop_asking(self) -> None:
        """From now on an ENABLED drive, once seen out of it, was enabled by someone else."""
        n = len(self._nodes)
        self._want_enabled, self._seen_off = [False] * n, [False] * n

    def _close(self) -> None:
        if self._own_bus:
            self._bus.shutdown()
