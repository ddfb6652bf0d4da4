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

The firmware runs as compiled kernels over every drive of an arm at once (``hilctl_sim.firmware``,
whose functions carry each transition above); ``DriveBank`` owns their arrays and ``JointDrive``
is one drive's view of them, what tests and reports read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import can
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hilctl_drivers.base import DriveState
from hilctl_drivers.codec import POSITION_LIMIT_RAD, DataFrame, EmcyCode
from hilctl_drivers.unix_bus import CLASSIC_FRAME, can_id, unpack_classic
from hilctl_sim import firmware as fw

FAULT_BIT = {
    EmcyCode.WATCHDOG: fw.WATCHDOG_BIT,
    EmcyCode.OVERCURRENT: fw.OVERCURRENT_BIT,
    EmcyCode.OVERTEMP: fw.OVERTEMP_BIT,
    EmcyCode.SENSOR: fw.SENSOR_BIT,
}
SENSOR_FAULT_BIT = FAULT_BIT[EmcyCode.SENSOR]
#: encoder noise is drawn this many SYNCs at a time (the same values as one draw per SYNC)
NOISE_BLOCK = 1024
#: DriveState by value (an enum call costs a microsecond: states are read every step)
STATE_OF = tuple(sorted(DriveState, key=int))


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


class DriveBank:
    """Every drive of one arm: the firmware kernels' arrays, a ``JointDrive`` view per drive, and
    frames converted to and from the kernels' rows.

    ``I`` holds each drive's integer slots and, as its last row, the arm's counters (``cnt``);
    ``F`` each drive's float slots, parameters and encoder noise draws; ``rows`` the frames in,
    the frames out and the drives' outboxes (``hilctl_sim.firmware`` names the slots)."""

    def __init__(
        self, nodes: Sequence[int], configs: Sequence[DriveConfig], rngs: Sequence[np.random.Generator]
    ) -> None:
        n = len(nodes)
        self.I = np.zeros((n + 1, fw.I_WIDTH), dtype=np.int64)
        self.cnt = self.I[n]
        self.F = np.zeros((n, fw.F_WIDTH + NOISE_BLOCK))
        self._raw = bytearray((fw.BOX0 + n * fw.BOX_ROWS) * fw.ROW)
        self.rows = np.frombuffer(self._raw, dtype=np.uint8).reshape(-1, fw.ROW)
        #: the input rows and the out rows as bytes: a datagram of the kernel-socket bus lands in
        #: ``rows_view`` as it is, and the out rows leave as one (``out_rows``)
        self.rows_view = memoryview(self._raw)[: fw.IN_ROWS * fw.ROW]
        self._out_view = memoryview(self._raw)[fw.OUT0 * fw.ROW : fw.BOX0 * fw.ROW]
        self._rngs = tuple(rngs)
        self.configs = tuple(configs)
        for k, (node, c) in enumerate(zip(nodes, configs)):
            self.I[k, fw.I_NODE] = node
            self.I[k, fw.I_NOISE_AT] = NOISE_BLOCK  # drawn at the first SYNC
            self.F[k, fw.F_LOCKOUT_UNTIL] = -math.inf
            self.F[k, fw.C_TORQUE_LIMIT : fw.C_NOISE + 1] = (
                c.torque_limit_nm,
                c.watchdog_timeout_s,
                c.safe_hold_time_s,
                c.safe_hold_damping_nms,
                c.safe_hold_torque_cap_nm,
                c.encoder_range_rad,
                c.reset_lockout_s,
                c.position_anchor_period_s,
                c.status_period_s,
                c.heartbeat_period_s,
                c.encoder_noise_rad,
            )
        self.drives = [JointDrive(self, k) for k in range(n)]

    def rows_in(self, msgs: Sequence[can.Message]) -> int:
        """Up to ``IN_ROWS`` messages into the kernel's input rows (``struct can_frame``: a payload
        longer than 8 bytes keeps its length, for the kernel to leave it to Python); how many."""
        buf, pack, o = self._raw, CLASSIC_FRAME.pack_into, 0
        for m in msgs:
            data = m.data
            if type(m) is DataFrame:  # the protocol's frames: a standard id, no flags
                pack(buf, o, m.arbitration_id, len(data), data)
            else:
                pack(buf, o, can_id(m), len(data), data)
            o += fw.ROW
        return len(msgs)

    def row_message(self, i: int, t_s: float) -> can.Message:
        """Input row ``i`` as a message (a frame the kernel left to Python, received as a row)."""
        return unpack_classic(self.rows_view[i * fw.ROW : (i + 1) * fw.ROW], "", t_s)[0]  # pad bytes unread

    def out_rows(self) -> tuple[memoryview, int]:
        """The out rows the kernels queued (``struct can_frame`` bytes) and how many; emptied."""
        n = int(self.cnt[fw.CNT_OUT])
        self.cnt[fw.CNT_OUT] = 0
        return self._out_view[: n * fw.ROW], n

    def take_out(self) -> list[can.Message]:
        """The frames the kernels queued to send, as messages, in order (the out rows are emptied)."""
        n = int(self.cnt[fw.CNT_OUT])
        if not n:
            return []
        self.cnt[fw.CNT_OUT] = 0
        return [DataFrame(i, data[:k]) for i, k, data in CLASSIC_FRAME.iter_unpack(self._out_view[: n * fw.ROW])]

    def states(self) -> tuple[DriveState, ...]:
        """Every drive's state, in node order."""
        return tuple([STATE_OF[v] for v in self.I[: len(self.drives), fw.I_STATE].tolist()])

    def refill_noise(self) -> None:
        """Fresh encoder noise for every noisy drive whose draws are used up (each drive its own stream)."""
        for k, c in enumerate(self.configs):
            if c.encoder_noise_rad > 0 and self.I[k, fw.I_NOISE_AT] >= NOISE_BLOCK:
                self.F[k, fw.F_WIDTH :] = self._rngs[k].normal(0.0, c.encoder_noise_rad, NOISE_BLOCK)
                self.I[k, fw.I_NOISE_AT] = 0


class JointDrive:
    """One node's firmware, as a view of its ``DriveBank`` rows: its state, counters and fault injection."""

    def __init__(self, bank: DriveBank, k: int) -> None:
        self._bank = bank
        self._k = k
        self.node = int(bank.I[k, fw.I_NODE])
        self.config = bank.configs[k]

    def _int(self, slot: int) -> int:
        return int(self._bank.I[self._k, slot])

    @property
    def state(self) -> DriveState:
        return STATE_OF[self._int(fw.I_STATE)]

    @property
    def fault_bits(self) -> int:
        return self._int(fw.I_FAULT)

    @property
    def estop_latched(self) -> bool:
        """Latched by an ESTOP, a watchdog trip or a fault; only the owner's SESSION RESET clears it."""
        return bool(self._int(fw.I_LATCHED))

    @property
    def session(self) -> int | None:
        """The owner's session value (None: no host claimed the drive)."""
        return self._int(fw.I_SESSION) if self._int(fw.I_HAS_SESSION) else None

    @property
    def refused_commands(self) -> int:
        """Enable commands while latched."""
        return self._int(fw.I_REFUSED_COMMANDS)

    @property
    def refused_resets(self) -> int:
        """Resets and claims refused (wrong session, lockout, drive in use)."""
        return self._int(fw.I_REFUSED_RESETS)

    @property
    def tau_applied_nm(self) -> float:
        """The torque of the last physics step."""
        return float(self._bank.F[self._k, fw.F_TAU_APPLIED])

    @property
    def _echo(self) -> int:
        """The seq echo of the last latched command."""
        return self._int(fw.I_ECHO)

    def inject_fault(self, code: EmcyCode, t_s: float) -> None:
        """A drive-internal fault (overcurrent, overtemp): torque off at once, EMCY."""
        fw.inject_fault(self._bank.I, self._bank.rows, self._k, int(code), t_s)
