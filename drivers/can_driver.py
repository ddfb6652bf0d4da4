"""``CanArmDriver``: the joint protocol over any python-can bus (socketcan, socketcand, virtual, zenoh).

One ``read()`` is one SYNC: pending frames are drained (late feedback, EMCY, STATUS, HEARTBEAT),
SYNC goes out, then one FEEDBACK per joint is collected. ``write(tau)`` sends one COMMAND per joint;
the drives latch it on the next SYNC, so a command acts one period after it is computed.

A feedback is this SYNC's answer (``fresh``) when its seq echo is the last command sent: frames
keep their order on every bus here, so the drive has latched that command by this SYNC. An older
echo is either an earlier SYNC's answer that comes late (after a stall: the echoes still advance
from frame to frame) or a drive that stopped receiving commands (its echo is stuck: supervision
reports a sequence gap). Either way its values are the newest the host has, so they fill the
sample, which stays not ``fresh``. A late answer is not a missing one: it tells that the drive is
alive, so it resets the silent-drive count, and one that lags by at most the seq-lag limit (a
slow link, one or two SYNCs behind) also the stale-data count; ``late_feedback`` counts them.

The driver does not know what is behind the bus. ``after_sync`` is the lock-step hook: it is called
right after SYNC is sent so an in-process virtual arm on the same ``virtual`` bus can answer
synchronously, and collection then only drains what is already there. Without it (realtime),
``read()`` waits for the feedback up to ``feedback_timeout_s``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import numpy as np
from numpy.typing import NDArray

from hilctl.drivers.bus import send_all
from hilctl.drivers.base import ArmDriver, DriveState, JointInfo, JointSample
from hilctl.drivers.codec import (TORQUE_NM_PER_LSB, Command, Decoder, Emcy, Estop, Feedback, Heartbeat, Status,
                                  Sync)
from hilctl.drivers.supervision import LinkEvent, LinkSupervisor
from hilctl.exceptions import CommLossError, DriveFaultError

_NOT_ENABLED_RECOVERABLE = (DriveState.FAULT, DriveState.TORQUE_OFF, DriveState.SAFE_HOLD)


def _message(frame: Command | Sync | Estop) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.encode(), is_extended_id=False)


class CanArmDriver(ArmDriver):
    """An arm of CAN joint drives, one node id per joint (see ``docs/protocol.md``)."""

    def __init__(
        self,
        bus: can.BusABC,
        joints: tuple[JointInfo, ...],
        *,
        after_sync: Callable[[], None] | None = None,
        feedback_timeout_s: float = 0.002,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        enable_timeout_s: float = 1.0,
        missing_limit: int = 3,
        stale_limit: int = 10,
        seq_lag_limit: int = 2,
        heartbeat_timeout_s: float = 0.35,
        own_bus: bool = False,
    ) -> None:
        super().__init__(joints)
        nodes = tuple(j.node_id for j in joints)
        if len(set(nodes)) != len(nodes):
            raise ValueError(f"joint node ids must be distinct, got {nodes}")
        if not feedback_timeout_s > 0 or not enable_timeout_s > 0:
            raise ValueError("feedback_timeout_s and enable_timeout_s must be > 0")
        self._bus = bus
        self._after_sync = after_sync
        self._timeout_s = feedback_timeout_s
        self._clock_ns = clock_ns
        self._enable_timeout_s = enable_timeout_s
        self._own_bus = own_bus
        self._nodes = nodes
        self._index = {n: i for i, n in enumerate(nodes)}
        # limits on the codec's 0.01 Nm grid, rounded down: rounding can never encode more than tau_N
        self._limits = np.floor(np.array([j.torque_limit_nm for j in joints], dtype=np.float64)
                                / TORQUE_NM_PER_LSB + 1e-9) * TORQUE_NM_PER_LSB
        self._decoder = Decoder(nodes)
        self._supervisor = LinkSupervisor(nodes, missing_limit=missing_limit, stale_limit=stale_limit,
                                          seq_lag_limit=seq_lag_limit,
                                          heartbeat_timeout_s=heartbeat_timeout_s)
        n = len(joints)
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._tau = np.zeros(n)
        self._states = [DriveState.DISABLED] * n
        self._echo = [0] * n
        self._fresh = [False] * n
        self._older = [False] * n  # this cycle holds an answer with an older seq echo
        self._heard: list[int | None] = [None] * n  # youngest answer since the last SYNC (its echo lag)
        self._collecting = False
        self._sync_counter = 0
        self._seq = 0
        self._last_seq: int | None = None
        self._all_enable = [True] * n
        self._carried: list[LinkEvent] = []
        self.status: list[Status | None] = [None] * n
        self.late_feedback = 0
        self.clamped_commands = 0

    @property
    def decoder(self) -> Decoder:
        """The host decoder; ``decoder.rejected`` counts refused frames per reason."""
        return self._decoder

    # ------------------------------------------------------------------ frames in

    def _handle(self, msg: can.Message, t_ns: int) -> None:
        frame = self._decoder.decode(msg.arbitration_id, msg.data, extended=msg.is_extended_id)
        if frame is None:
            return
        if isinstance(frame, Feedback):
            i = self._index[frame.node]
            lag = 0 if self._last_seq is None else (self._last_seq - frame.seq_echo) & 0x0F
            heard = self._heard[i]
            self._heard[i] = lag if heard is None else min(heard, lag)
            if not self._collecting or self._fresh[i]:
                self.late_feedback += 1  # answer to an earlier SYNC: stale, not this cycle's sample
                return
            if self._last_seq is None or frame.seq_echo == self._last_seq:
                self._fresh[i] = True
            else:
                self._older[i] = True
                self.late_feedback += 1
            self._q[i] = frame.position_rad
            self._qd[i] = frame.velocity_rad_s
            self._tau[i] = frame.torque_nm
            self._states[i] = frame.state
            self._echo[i] = frame.seq_echo
        elif isinstance(frame, Emcy):
            self._states[self._index[frame.node]] = frame.state
            self._supervisor.emcy(frame, t_ns)
        elif isinstance(frame, Heartbeat):
            self._supervisor.heartbeat(self._index[frame.node], t_ns)
        elif isinstance(frame, Status):
            self.status[self._index[frame.node]] = frame

    def _drain(self, t_ns: int) -> None:
        recv = self._bus.recv
        while (msg := recv(0.0)) is not None:
            self._handle(msg, t_ns)

    # ------------------------------------------------------------------ hooks

    def _open(self) -> None:
        self._drain(self._clock_ns())

    def _read(self, while_waiting: Callable[[], None] | None) -> JointSample:
        sample = self._cycle(while_waiting)
        if self._carried:  # events seen during enable()/disable() are not lost
            sample.events[:0] = self._carried
            self._carried = []
        return sample

    def _internal_cycle(self) -> JointSample:
        sample = self._cycle()
        self._carried += sample.events
        return sample

    def _cycle(self, while_waiting: Callable[[], None] | None = None) -> JointSample:
        t_ns = self._clock_ns()
        self._drain(t_ns)
        fresh, older, heard = self._fresh, self._older, self._heard
        for i in range(len(fresh)):
            fresh[i] = older[i] = False
        self._collecting = True
        self._sync_counter = (self._sync_counter + 1) & 0xFF
        self._send(Sync(self._sync_counter))
        try:
            if while_waiting is not None:
                while_waiting()
            if self._after_sync is not None:
                self._after_sync()
                self._drain(t_ns)
            else:
                self._collect(t_ns)
        finally:
            self._collecting = False
        answered = [f or o for f, o in zip(fresh, older)]
        events = self._supervisor.end_cycle(fresh, answered, heard, self._echo, self._last_seq, t_ns)
        for i in range(len(heard)):
            heard[i] = None
        return JointSample(
            t_ns=t_ns, seq=self._sync_counter, q_rad=self._q.copy(), qdot_rad_s=self._qd.copy(),
            tau_nm=self._tau.copy(), states=tuple(self._states), fresh=np.array(fresh, dtype=bool),
            events=list(events),
        )

    def _collect(self, t_ns: int) -> None:
        deadline = time.monotonic() + self._timeout_s
        recv = self._bus.recv
        fresh = self._fresh
        while not all(fresh):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            msg = recv(remaining)
            if msg is None:
                break
            self._handle(msg, t_ns)

    def _write(self, tau_nm: NDArray[np.float64]) -> None:
        self._send_commands(self._clamp(tau_nm), enable=self._all_enable)

    def _clamp(self, tau_nm: NDArray[np.float64]) -> NDArray[np.float64]:
        """Last line of defence: |tau| <= each joint's limit, non-finite -> 0 (counted)."""
        tau = np.asarray(tau_nm, dtype=np.float64)
        if tau.shape != self._limits.shape:
            raise ValueError(f"tau_nm must have shape {self._limits.shape}, got {tau.shape}")
        safe = np.where(np.isfinite(tau), tau, 0.0)
        out = np.clip(safe, -self._limits, self._limits)
        if not np.array_equal(out, tau):
            self.clamped_commands += 1
        return out

    def _send_commands(self, tau: NDArray[np.float64], enable: list[bool],
                       fault_reset: list[bool] | None = None) -> None:
        self._seq = (self._seq + 1) & 0xFF
        reset = fault_reset or [False] * len(self._nodes)
        send_all(self._bus, [_message(Command(node, float(tau[i]), enable[i], reset[i], self._seq))
                             for i, node in enumerate(self._nodes)])
        self._last_seq = self._seq & 0x0F

    def _send(self, frame: Sync | Estop) -> None:
        self._bus.send(_message(frame))

    def _enable(self) -> None:
        """Fault-reset what needs it, then enable, until every drive reports ENABLED."""
        deadline = time.monotonic() + self._enable_timeout_s
        zero = np.zeros(len(self._nodes))
        sample = self._internal_cycle()
        while True:
            if all(sample.fresh) and all(s is DriveState.ENABLED for s in sample.states):
                return
            if time.monotonic() > deadline:
                if not any(sample.fresh):
                    raise CommLossError(f"no feedback from drives {self._nodes} while enabling")
                raise DriveFaultError(f"drives did not enable: states {[s.name for s in sample.states]}")
            reset = [s in _NOT_ENABLED_RECOVERABLE for s in sample.states]
            self._send_commands(zero, enable=[not r for r in reset], fault_reset=reset)
            sample = self._internal_cycle()

    def _disable(self) -> None:
        n = len(self._nodes)
        for _ in range(3):
            self._send_commands(np.zeros(n), enable=[False] * n)
            sample = self._internal_cycle()
            if all(s is not DriveState.ENABLED for s in sample.states):
                return

    def _estop(self, reason: int) -> None:
        self._send(Estop(reason))

    def _close(self) -> None:
        if self._own_bus:
            self._bus.shutdown()

