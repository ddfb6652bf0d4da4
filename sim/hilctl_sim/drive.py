"""One emulated joint drive: the firmware a real Kinova-style actuator runs, minus the motor.

State machine (``DriveState``)::

    DISABLED --enable--> ENABLED --enable cleared--> DISABLED
    ENABLED --watchdog expiry / ESTOP--> SAFE_HOLD --hold time--> TORQUE_OFF
    any --injected fault (EMCY)--> FAULT
    SAFE_HOLD / TORQUE_OFF / FAULT --fault reset--> DISABLED (EMCY 0 "cleared"); never auto-resume

ESTOP latches: until the reset handshake clears it, enable is ignored whatever the state. While
latched the drive follows only the seq stream it obeyed before the ESTOP (the owning session's):
a command is taken only with the next seq of that stream (``next_seq_while_latched``), anything
else is dropped (counted in ``refused_commands``); a taken command with ``fault_reset`` clears
the latch (to DISABLED, EMCY 0), then ``enable`` enables as usual. A second commander that does
not follow the owner's stream can neither reset nor enable the drive, and one wrong guess moves
nothing.

Commands are stored on receipt and latched on SYNC (zero-order hold until the next latch). Only a
valid command (the decoder checked CRC and a new seq) feeds the watchdog, and only an ENABLED
drive checks it, once per physics step. The drive never applies more than its torque limit.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hilctl_drivers.base import DriveState
from hilctl_drivers.codec import SEQ_ECHO_MASK, CommandValues, Emcy, EmcyCode, FeedbackValues, Heartbeat, Status

FAULT_BIT = {EmcyCode.WATCHDOG: 1 << 0, EmcyCode.OVERCURRENT: 1 << 1, EmcyCode.OVERTEMP: 1 << 2}
_RECOVERABLE = (DriveState.SAFE_HOLD, DriveState.TORQUE_OFF, DriveState.FAULT)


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
        self.estop_latched = False
        self.refused_commands = 0
        self._last_seq: int | None = None  # the seq of the last command taken
        self._tau_cmd = 0.0
        self._damping = 0.0
        self._echo = 0
        self._last_valid_s = 0.0
        self._hold_start_s = 0.0
        self._next_status_s = 0.0
        self._next_heartbeat_s = 0.0
        self.outbox: list[Emcy | Status | Heartbeat] = []

    def _emcy(self, code: EmcyCode, t_s: float) -> None:
        self.outbox.append(Emcy(self.node, int(code), 1 if code else 0, self.state, self.fault_bits, int(t_s * 1000)))

    @property
    def next_seq_while_latched(self) -> int | None:
        """The only seq taken while the ESTOP is latched (None: not latched, or no stream yet)."""
        if not self.estop_latched or self._last_seq is None:
            return None
        return (self._last_seq + 1) & 0xFF

    def on_command(self, cmd: CommandValues, t_s: float) -> None:
        """A valid command arrived (``Decoder.command``'s fields): stored for the next SYNC, and it
        feeds the watchdog."""
        seq = cmd[3]
        if self.estop_latched and self._last_seq is not None and seq != (self._last_seq + 1) & 0xFF:
            self.refused_commands += 1
            return
        self._last_seq = seq
        self._pending = cmd
        self._last_valid_s = t_s

    def on_sync(self, t_s: float, q_rad: float, qdot_rad_s: float) -> FeedbackValues:
        """Latch the pending command, run its state transitions, sample feedback (its fields)."""
        cmd, self._pending = self._pending, None
        if cmd is not None:
            torque_nm, enable, fault_reset, seq, damping_nms, _mode = cmd
            self._echo = seq & SEQ_ECHO_MASK
            if fault_reset and (self.state in _RECOVERABLE or self.estop_latched):
                self.state = DriveState.DISABLED
                self.fault_bits = 0
                self.estop_latched = False
                self._emcy(EmcyCode.CLEARED, t_s)
            elif enable and self.state is DriveState.DISABLED and not self.estop_latched:
                self.state = DriveState.ENABLED
                self._last_valid_s = t_s
            elif not enable and self.state is DriveState.ENABLED:
                self.state = DriveState.DISABLED
            self._tau_cmd = torque_nm if self.state is DriveState.ENABLED else 0.0
            self._damping = damping_nms
        noise = self.config.encoder_noise_rad
        q = q_rad + (self._rng.normal(0.0, noise) if noise > 0 else 0.0)
        return (self.state, self._echo, q, qdot_rad_s, self.tau_applied_nm)

    def on_estop(self, t_s: float) -> None:
        """Host ESTOP: latched; an active drive ramps to the safe state like a watchdog trip (no EMCY)."""
        self.estop_latched = True
        if self.state in (DriveState.ENABLED, DriveState.DISABLED):
            self._enter_safe_hold(t_s)

    def inject_fault(self, code: EmcyCode, t_s: float) -> None:
        """A drive-internal fault (overcurrent, overtemp): torque off at once, EMCY."""
        self.state = DriveState.FAULT
        self.fault_bits |= FAULT_BIT.get(code, 0)
        self._emcy(code, t_s)

    def _enter_safe_hold(self, t_s: float) -> None:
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
        if self.state is DriveState.ENABLED:
            tau = self._tau_cmd - self._damping * qdot_rad_s
            lim = c.torque_limit_nm
        elif self.state is DriveState.SAFE_HOLD:
            tau = -c.safe_hold_damping_nms * qdot_rad_s
            lim = min(c.safe_hold_torque_cap_nm, c.torque_limit_nm)
        else:
            tau, lim = 0.0, 0.0
        self.tau_applied_nm = min(max(tau, -lim), lim)
        self._periodic(t_s)
        return self.tau_applied_nm

    def _periodic(self, t_s: float) -> None:
        c = self.config
        if t_s >= self._next_status_s:
            self._next_status_s = _next_tick(self._next_status_s, c.status_period_s, t_s)
            self.outbox.append(Status(self.node, self.fault_bits, 0, 35, 30, 48.0))
        if t_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = _next_tick(self._next_heartbeat_s, c.heartbeat_period_s, t_s)
            self.outbox.append(Heartbeat(self.node, self.state))


def _next_tick(due_s: float, period_s: float, t_s: float) -> float:
    """Next due time on the fixed grid; after a long gap restart from now instead of bursting."""
    due_s += period_s
    return due_s if due_s > t_s else t_s + period_s
