"""One emulated joint drive: the firmware a real Kinova-style actuator runs, minus the motor.

State machine (``DriveState``)::

    DISABLED --claim (SESSION), enable--> ENABLED --enable cleared--> DISABLED
    ENABLED --watchdog expiry / ESTOP--> SAFE_HOLD --hold time--> TORQUE_OFF
    any --injected fault, sensor out of range (EMCY)--> FAULT
    SAFE_HOLD / TORQUE_OFF / FAULT --RESET with the owner's session--> DISABLED (EMCY 0); never auto-resume

The latch is owner-only. A host claims a free drive (DISABLED, not latched) with a session value
(32 random bits, drawn per ``enable()``) before it enables it. An ESTOP, a watchdog trip or a
fault latches the drive, and only a SESSION RESET naming that value clears the latch. Nothing
else does: not a COMMAND's ``fault_reset`` flag whatever its seq, not a claim, not a reset with
another value. Each refused attempt is counted (``refused_resets``) and reported (EMCY 0xFF01).
After one, the drive evaluates no reset for ``reset_lockout_s`` (at most 10 guesses a second by
default: about 13 years on average to find 32 bits). The latch lives in the drive, so it outlives
the host that set it.

Commands are stored on receipt and latched on SYNC (zero-order hold until the next latch); the
FEEDBACK reports the torque the drive applies from that SYNC on, so the host can check that the
drive applies what it sent. Only a valid command (the decoder checked CRC and a new seq) feeds the
watchdog, and only an ENABLED drive checks it, once per physics step. The drive never applies
more than its torque limit. A position or velocity its frames cannot carry (or not a number) is
a sensor fault: EMCY 0x7300, fault bit ``SENSOR_FAULT_BIT``, FAULT.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hilctl_drivers.base import DriveState
from hilctl_drivers.codec import (
    POSITION_LIMIT_RAD,
    SEQ_ECHO_MASK,
    VELOCITY_LIMIT_RAD_S,
    CommandValues,
    Emcy,
    EmcyCode,
    FeedbackValues,
    Heartbeat,
    Position,
    Session,
    SessionAction,
    Status,
)

FAULT_BIT = {
    EmcyCode.WATCHDOG: 1 << 0,
    EmcyCode.OVERCURRENT: 1 << 1,
    EmcyCode.OVERTEMP: 1 << 2,
    EmcyCode.SENSOR: 1 << 3,
}
SENSOR_FAULT_BIT = FAULT_BIT[EmcyCode.SENSOR]


class DriveConfig(BaseModel):
    """Firmware parameters of every emulated drive."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # |applied torque| never exceeds this (the paper's saturation tau_N)
    torque_limit_nm: float = Field(40.0, gt=0, le=327.0)
    # host silence (no valid command) after which the drive leaves ENABLED for SAFE_HOLD
    watchdog_timeout_s: float = Field(0.02, gt=0)
    # how long SAFE_HOLD damps the joint before going TORQUE_OFF
    safe_hold_time_s: float = Field(0.5, ge=0)
    # SAFE_HOLD torque = -damping * qdot ...
    safe_hold_damping_nms: float = Field(5.0, ge=0)
    # ... capped to this, so a hold never slams the joint
    safe_hold_torque_cap_nm: float = Field(10.0, ge=0)
    # standard deviation of the Gaussian noise on the reported position
    encoder_noise_rad: float = Field(0.0, ge=0)
    # the encoder reads within +-this; beyond it the drive faults (EMCY 0x7300), never saturates
    encoder_range_rad: float = Field(POSITION_LIMIT_RAD, gt=0, le=POSITION_LIMIT_RAD)
    # after a refused reset or claim, no reset is evaluated for this long (rate limit on guesses)
    reset_lockout_s: float = Field(0.1, gt=0)
    # the whole position (POSITION frame) rides with the FEEDBACK at this period while enabled,
    # and with every FEEDBACK while not
    position_anchor_period_s: float = Field(0.1, gt=0)
    # STATUS is sent at this period (100 Hz in the protocol)
    status_period_s: float = Field(0.01, gt=0)
    # HEARTBEAT is sent at this period (10 Hz in the protocol)
    heartbeat_period_s: float = Field(0.1, gt=0)


class JointDrive:
    """One node's firmware; the virtual arm gives it frames, time and the joint's true state."""

    def __init__(self, node: int, config: DriveConfig, rng: np.random.Generator) -> None:
        self.node = node
        self.config = config
        self._rng = rng
        self.state = DriveState.DISABLED
        self.fault_bits = 0
        self.tau_applied_nm = 0.0
        self._pending: CommandValues | None = None
        self.estop_latched = False  # latched by an ESTOP, a watchdog trip or a fault
        self.session: int | None = None  # the owner's session value (None: no host claimed the drive)
        self.refused_commands = 0  # enable commands while latched
        self.refused_resets = 0  # resets and claims refused (wrong session, lockout, drive in use)
        self._lockout_until_s = -math.inf
        self._sensor_bad = False  # the last sample was out of what the frames carry
        self._tau_cmd = 0.0
        self._damping = 0.0
        self._echo = 0
        self._last_valid_s = 0.0
        self._hold_start_s = 0.0
        self._next_status_s = 0.0
        self._next_heartbeat_s = 0.0
        self._next_anchor_s = 0.0
        self.outbox: list[Emcy | Status | Heartbeat] = []
        #: the POSITION frame to send ahead of this SYNC's FEEDBACK (set by ``on_sync``), or None
        self.anchor: Position | None = None

    def _emcy(self, code: EmcyCode, t_s: float) -> None:
        self.outbox.append(Emcy(self.node, int(code), 1 if code else 0, self.state, self.fault_bits, int(t_s * 1000)))

    def on_command(self, cmd: CommandValues, t_s: float) -> None:
        """A valid command arrived (``Decoder.command``'s fields): stored for the next SYNC, and it
        feeds the watchdog. A fault reset by COMMAND while latched is a refused reset."""
        if self.estop_latched:
            if cmd[2]:
                self._refuse(t_s)
            elif cmd[1]:
                self.refused_commands += 1
        self._pending = cmd
        self._last_valid_s = t_s

    def on_session(self, frame: Session, t_s: float) -> None:
        """A SESSION frame: a claim of a free drive, or a reset of the latch by its owner."""
        if frame.action is SessionAction.CLAIM:
            if frame.session == self.session and not self.estop_latched:
                return  # its owner's claim again (sent on a late answer): nothing changes hands
            if self.estop_latched or self.state is not DriveState.DISABLED:
                self._refuse(t_s)  # in use or latched: a claim never takes a drive from its owner
            else:
                self.session = frame.session
            return
        if not self.estop_latched:
            if frame.session != self.session:
                self._refuse(t_s)
            return
        if t_s < self._lockout_until_s or frame.session != self.session or self.session is None:
            self._refuse(t_s)
        elif not self._sensor_bad:  # a sensor still out of range keeps the fault
            self.state = DriveState.DISABLED
            self.fault_bits = 0
            self.estop_latched = False
            self._emcy(EmcyCode.CLEARED, t_s)

    def _refuse(self, t_s: float) -> None:
        """Count a refused reset or claim. Outside a lockout it is reported (EMCY) and starts one;
        inside, it is only counted (so a retrying owner gets through once the lockout ends)."""
        self.refused_resets += 1
        if t_s >= self._lockout_until_s:
            self._emcy(EmcyCode.RESET_REFUSED, t_s)
            self._lockout_until_s = t_s + self.config.reset_lockout_s

    def on_sync(self, t_s: float, q_rad: float, qdot_rad_s: float) -> FeedbackValues:
        """Latch the pending command, run its state transitions, sample feedback (its fields); the
        whole position goes in ``anchor`` when it is due."""
        cmd, self._pending = self._pending, None
        if cmd is not None:
            torque_nm, enable, _fault_reset, seq, damping_nms, _mode = cmd
            self._echo = seq & SEQ_ECHO_MASK
            if enable and self.state is DriveState.DISABLED and not self.estop_latched and self.session is not None:
                self.state = DriveState.ENABLED
                self._last_valid_s = t_s
            elif not enable and self.state is DriveState.ENABLED:
                self.state = DriveState.DISABLED
            self._tau_cmd = torque_nm if self.state is DriveState.ENABLED else 0.0
            self._damping = damping_nms
        noise = self.config.encoder_noise_rad
        q = q_rad + (self._rng.normal(0.0, noise) if noise > 0 else 0.0)
        limit = self.config.encoder_range_rad
        self._sensor_bad = not (-limit <= q <= limit and -VELOCITY_LIMIT_RAD_S <= qdot_rad_s <= VELOCITY_LIMIT_RAD_S)
        if self._sensor_bad:
            if not self.fault_bits & SENSOR_FAULT_BIT:
                self.inject_fault(EmcyCode.SENSOR, t_s)
            q = _clamp(q, limit)
            qdot_rad_s = _clamp(qdot_rad_s, VELOCITY_LIMIT_RAD_S)
        self.anchor = None
        if self.state is not DriveState.ENABLED or t_s >= self._next_anchor_s:
            self._next_anchor_s = _next_tick(self._next_anchor_s, self.config.position_anchor_period_s, t_s)
            self.anchor = Position(self.node, q)
        return (self.state, self._echo, q, qdot_rad_s, self._output(qdot_rad_s))

    def on_estop(self, t_s: float) -> None:
        """Host ESTOP: latched; an active drive ramps to the safe state like a watchdog trip (no EMCY)."""
        self.estop_latched = True
        if self.state in (DriveState.ENABLED, DriveState.DISABLED):
            self._enter_safe_hold(t_s)

    def inject_fault(self, code: EmcyCode, t_s: float) -> None:
        """A drive-internal fault (overcurrent, overtemp): torque off at once, EMCY."""
        self.state = DriveState.FAULT
        self.estop_latched = True
        self.fault_bits |= FAULT_BIT.get(code, 0)
        self._emcy(code, t_s)

    def _enter_safe_hold(self, t_s: float) -> None:
        self.estop_latched = True
        self.state = DriveState.SAFE_HOLD
        self._hold_start_s = t_s
        self._tau_cmd = 0.0

    def torque(self, t_s: float, qdot_rad_s: float) -> float:
        """Torque for the physics step starting at ``t_s``; runs the watchdog and the hold timer."""
        c = self.config
        if self.state is DriveState.ENABLED and t_s - self._last_valid_s > c.watchdog_timeout_s:
            self.fault_bits |= FAULT_BIT[EmcyCode.WATCHDOG]
            self._enter_safe_hold(t_s)
            self._emcy(EmcyCode.WATCHDOG, t_s)
        if self.state is DriveState.SAFE_HOLD and t_s - self._hold_start_s >= c.safe_hold_time_s:
            self.state = DriveState.TORQUE_OFF
        self.tau_applied_nm = self._output(qdot_rad_s)
        self._periodic(t_s)
        return self.tau_applied_nm

    def _output(self, qdot_rad_s: float) -> float:
        """The torque the drive applies in its present state, saturated at its limit."""
        c = self.config
        if self.state is DriveState.ENABLED:
            tau = self._tau_cmd - self._damping * qdot_rad_s
            lim = c.torque_limit_nm
        elif self.state is DriveState.SAFE_HOLD:
            tau = -c.safe_hold_damping_nms * qdot_rad_s
            lim = min(c.safe_hold_torque_cap_nm, c.torque_limit_nm)
        else:
            return 0.0
        return lim if tau > lim else (-lim if tau < -lim else tau)  # comparisons: no builtin calls

    def _periodic(self, t_s: float) -> None:
        c = self.config
        if t_s >= self._next_status_s:
            self._next_status_s = _next_tick(self._next_status_s, c.status_period_s, t_s)
            self.outbox.append(Status(self.node, self.fault_bits, 0, 35, 30, 48.0))
        if t_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = _next_tick(self._next_heartbeat_s, c.heartbeat_period_s, t_s)
            self.outbox.append(Heartbeat(self.node, self.state))


def _clamp(x: float, limit: float) -> float:
    """``x`` within +-``limit``; 0 for NaN (what a drive reports of a sensor it cannot read)."""
    return min(max(x, -limit), limit) if x == x else 0.0


def _next_tick(due_s: float, period_s: float, t_s: float) -> float:
    """Next due time on the fixed grid; after a long gap restart from now instead of bursting."""
    due_s += period_s
    return due_s if due_s > t_s else t_s + period_s
