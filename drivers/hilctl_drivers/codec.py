"""Hot-path codec of the joint protocol: precompiled ``struct`` layouts, typed frames, a counting decoder.

``protocol.dbc`` is the source of truth; ``tests/drivers/test_codec.py`` round-trips random frames
through this codec and cantools reading the DBC, field by field. Values are physical units in the
frames (rad, rad/s, Nm) and quantised on encode to the protocol's resolution.

A frame the decoder rejects (bad CRC, stale command seq, wrong length, unknown id, bad field value)
is counted per reason and returned as ``None``: it is never applied.
"""

from __future__ import annotations

import enum
import struct
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import can

from hilctl_drivers.base import DriveState

NODE_IDS = range(1, 8)
ESTOP_ID = 0x001
SYNC_ID = 0x080
EMCY_BASE = 0x080
FEEDBACK_BASE = 0x180
COMMAND_BASE = 0x200
STATUS_BASE = 0x280
HEARTBEAT_BASE = 0x700
ESTOP_MAGIC = 0xE5
#: the joint protocol version (the DBC's VERSION and ``ProtocolVersion`` attribute)
PROTOCOL_VERSION = 2
#: FEEDBACK byte 0: drive state in bits 0-2, the seq echo in bits 3-7 (protocol 2)
STATE_MASK = 0x07
SEQ_ECHO_BITS = 5
SEQ_ECHO_MASK = (1 << SEQ_ECHO_BITS) - 1

POSITION_RAD_PER_LSB = 1e-6
VELOCITY_RAD_S_PER_LSB = 1e-3
TORQUE_NM_PER_LSB = 0.01
DAMPING_NMS_PER_LSB = 1e-3
VOLTAGE_V_PER_LSB = 0.01
TEMP_OFFSET_C = -40

FLAG_ENABLE = 0x01
FLAG_FAULT_RESET = 0x02

_I24_MAX = (1 << 23) - 1
_I16_MAX = (1 << 15) - 1

_ESTOP = struct.Struct("<BB")
_SYNC = struct.Struct("<B")
_EMCY = struct.Struct("<HBBHH")
_FEEDBACK = struct.Struct("<ihh")  # bytes 0-3 as one i32: low byte state|seq, high 24 bits position
_COMMAND = struct.Struct("<hBHBBB")
_STATUS = struct.Struct("<HHBBH")
_HEARTBEAT = struct.Struct("<B")


class EmcyCode(enum.IntEnum):
    """EMCY error codes (CANopen-style) a drive reports."""

    CLEARED = 0x0000
    OVERCURRENT = 0x2310
    OVERTEMP = 0x4210
    WATCHDOG = 0x8130


class RejectReason(enum.Enum):
    """Why the decoder refused a frame; each has its own counter."""

    BAD_CRC = "bad_crc"
    STALE_SEQ = "stale_seq"
    WRONG_LENGTH = "wrong_length"
    UNKNOWN_ID = "unknown_id"
    BAD_VALUE = "bad_value"


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc8_table()


def crc8_j1850(data: bytes | bytearray) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, final xor 0xFF, not reflected (check "123456789" = 0x4B)."""
    crc = 0xFF
    table = _CRC_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def _crc_after_id(arbitration_id: int) -> int:
    """The CRC register after the id's 2 little-endian bytes (constant per node: computed once)."""
    table = _CRC_TABLE
    return table[table[0xFF ^ (arbitration_id & 0xFF)] ^ (arbitration_id >> 8)]


def _crc_powers() -> tuple[tuple[int, ...], ...]:
    """``_POW[k][x]``: the table applied k times (k = 0..7).

    The byte step ``r = T[r ^ b]`` is linear over GF(2), so the register after a COMMAND's 7 body
    bytes is ``T^7[r0] ^ T^7[b0] ^ T^6[b1] ^ ... ^ T^1[b6]``: a sum of table lookups, no loop, and
    the zero bytes a host writes (damping, reserved) add nothing.
    """
    powers = [tuple(range(256))]
    for _ in range(7):
        powers.append(tuple(_CRC_TABLE[x] for x in powers[-1]))
    return tuple(powers)


_POW = _crc_powers()


def _crc_body(register: int, body: bytes | bytearray) -> int:
    """Finish a COMMAND CRC from ``register`` over bytes 0-6 of ``body``."""
    p7, p6, p5, p4, p3, p2, p1 = _POW[7], _POW[6], _POW[5], _POW[4], _POW[3], _POW[2], _POW[1]
    return (
        p7[register] ^ p7[body[0]] ^ p6[body[1]] ^ p5[body[2]] ^ p4[body[3]] ^ p3[body[4]] ^ p2[body[5]] ^ p1[body[6]]
    ) ^ 0xFF


def command_crc(arbitration_id: int, body: bytes | bytearray) -> int:
    """The COMMAND CRC: over the 11-bit id as 2 little-endian bytes, then bytes 0-6."""
    return _crc_body(_crc_after_id(arbitration_id), body)


def _q(value: float, lsb: float, limit: int) -> int:
    """Quantise to the nearest count, saturating at the field's range (never wraps)."""
    n = round(value / lsb)
    return limit if n > limit else (-limit - 1 if n < -limit - 1 else n)


def _u(value: float, lsb: float, limit: int) -> int:
    n = round(value / lsb)
    return limit if n > limit else (0 if n < 0 else n)


@dataclass(frozen=True, slots=True)
class Estop:
    reason: int

    @property
    def arbitration_id(self) -> int:
        return ESTOP_ID

    def encode(self) -> bytes:
        return _ESTOP.pack(ESTOP_MAGIC, self.reason & 0xFF)


@dataclass(frozen=True, slots=True)
class Sync:
    counter: int

    @property
    def arbitration_id(self) -> int:
        return SYNC_ID

    def encode(self) -> bytes:
        return _SYNC.pack(self.counter & 0xFF)


@dataclass(frozen=True, slots=True)
class Emcy:
    node: int
    code: int
    error_register: int
    state: DriveState
    fault_bits: int
    stamp_ms: int

    @property
    def arbitration_id(self) -> int:
        return EMCY_BASE + self.node

    def encode(self) -> bytes:
        return _EMCY.pack(self.code, self.error_register, int(self.state), self.fault_bits, self.stamp_ms & 0xFFFF)


@dataclass(frozen=True, slots=True)
class Feedback:
    node: int
    state: DriveState
    seq_echo: int
    position_rad: float
    velocity_rad_s: float
    torque_nm: float

    @property
    def arbitration_id(self) -> int:
        return FEEDBACK_BASE + self.node

    def encode(self) -> bytes:
        return _feedback_bytes(self.state, self.seq_echo, self.position_rad, self.velocity_rad_s, self.torque_nm)


def _feedback_bytes(
    state: DriveState, seq_echo: int, position_rad: float, velocity_rad_s: float, torque_nm: float
) -> bytes:
    pos = _q(position_rad, POSITION_RAD_PER_LSB, _I24_MAX)
    head = (pos << 8) | ((seq_echo & SEQ_ECHO_MASK) << 3) | (int(state) & STATE_MASK)
    return _FEEDBACK.pack(
        head, _q(velocity_rad_s, VELOCITY_RAD_S_PER_LSB, _I16_MAX), _q(torque_nm, TORQUE_NM_PER_LSB, _I16_MAX)
    )


@dataclass(frozen=True, slots=True)
class Command:
    node: int
    torque_nm: float
    enable: bool
    fault_reset: bool
    seq: int
    damping_nms: float = 0.0
    mode: int = 0

    @property
    def arbitration_id(self) -> int:
        return COMMAND_BASE + self.node

    def encode(self) -> bytes:
        flags = (FLAG_ENABLE if self.enable else 0) | (FLAG_FAULT_RESET if self.fault_reset else 0)
        flags |= (self.mode & 0x03) << 2
        body = _COMMAND.pack(
            _q(self.torque_nm, TORQUE_NM_PER_LSB, _I16_MAX),
            flags,
            _u(self.damping_nms, DAMPING_NMS_PER_LSB, 0xFFFF),
            self.seq & 0xFF,
            0,
            0,
        )
        return body[:7] + bytes((command_crc(COMMAND_BASE + self.node, body),))


@dataclass(frozen=True, slots=True)
class Status:
    node: int
    fault_bits: int
    warning_bits: int
    temp_motor_c: int
    temp_drive_c: int
    bus_voltage_v: float

    @property
    def arbitration_id(self) -> int:
        return STATUS_BASE + self.node

    def encode(self) -> bytes:
        return _STATUS.pack(
            self.fault_bits,
            self.warning_bits,
            min(max(self.temp_motor_c - TEMP_OFFSET_C, 0), 255),
            min(max(self.temp_drive_c - TEMP_OFFSET_C, 0), 255),
            _u(self.bus_voltage_v, VOLTAGE_V_PER_LSB, 0xFFFF),
        )


@dataclass(frozen=True, slots=True)
class Heartbeat:
    node: int
    state: DriveState

    @property
    def arbitration_id(self) -> int:
        return HEARTBEAT_BASE + self.node

    def encode(self) -> bytes:
        return _HEARTBEAT.pack(int(self.state))


Frame = Estop | Sync | Emcy | Feedback | Command | Status | Heartbeat
#: a FEEDBACK's fields as ``Decoder.feedback`` returns them: state, seq echo, rad, rad/s, Nm
FeedbackValues = tuple[DriveState, int, float, float, float]
#: a COMMAND's fields as ``Decoder.command`` returns them: Nm, enable, fault reset, seq, Nm s/rad, mode
CommandValues = tuple[float, bool, bool, int, float, int]


class DataFrame(can.Message):
    """A standard-id data frame as ``can.Message(arbitration_id=..., data=..., is_extended_id=False)``
    builds it (every attribute the same, tested), in half its time: the protocol's frames are all
    of this kind, and a cycle builds five."""

    __slots__ = ()

    def __init__(self, arbitration_id: int, data: bytes) -> None:  # the base's checks never apply here
        self.timestamp = 0.0
        self.arbitration_id = arbitration_id
        self.is_extended_id = False
        self.is_remote_frame = False
        self.is_error_frame = False
        self.channel = None
        self.is_fd = False
        self.is_rx = True
        self.bitrate_switch = False
        self.error_state_indicator = False
        self.data = bytearray(data)
        self.dlc = len(data)


def sync_message(counter: int) -> can.Message:
    """``Sync(counter)`` as a message without the frame object: the host sends one a cycle."""
    return DataFrame(SYNC_ID, _SYNC.pack(counter & 0xFF))


def message(frame: Frame) -> can.Message:
    """A frame as a python-can message."""
    return DataFrame(frame.arbitration_id, frame.encode())


def messages(frames: Iterable[Frame]) -> list[can.Message]:
    """Frames as python-can messages, a cycle's worth in one call."""
    return [message(f) for f in frames]


class CommandEncoder:
    """The host's COMMAND frames of one cycle, every joint in one call.

    Same bytes as ``Command.encode`` (tested), without frame objects: the CRC is the node's
    constant (its id through the table 7 times) plus one lookup per nonzero body byte.
    """

    def __init__(self, nodes: Sequence[int]) -> None:
        self._ids = [COMMAND_BASE + n for n in nodes]
        self._crc_id = [_POW[7][_crc_after_id(i)] ^ 0xFF for i in self._ids]

    def encode(
        self, torques_nm: Sequence[float], enable: Sequence[bool], fault_reset: Sequence[bool], seq: int
    ) -> list[can.Message]:
        """One message per node, in node order: torque, enable and fault-reset flags, one seq."""
        pack, seq = _COMMAND.pack, seq & 0xFF
        out: list[can.Message] = []
        p7, p6, p5, p2 = _POW[7], _POW[6], _POW[5], _POW[2]
        seq_crc = p2[seq]
        for i, arb in enumerate(self._ids):
            flags = (FLAG_ENABLE if enable[i] else 0) | (FLAG_FAULT_RESET if fault_reset[i] else 0)
            t = _q(torques_nm[i], TORQUE_NM_PER_LSB, _I16_MAX)
            crc = self._crc_id[i] ^ p7[t & 0xFF] ^ p6[(t >> 8) & 0xFF] ^ p5[flags] ^ seq_crc
            out.append(DataFrame(arb, pack(t, flags, 0, seq, 0, crc)))
        return out


class FeedbackEncoder:
    """A drive set's FEEDBACK frames of one SYNC in one call (the virtual arm's hot path)."""

    def __init__(self, nodes: Sequence[int]) -> None:
        self._ids = [FEEDBACK_BASE + n for n in nodes]

    def encode(self, rows: Sequence[FeedbackValues]) -> list[can.Message]:
        """One message per node, in node order, from (state, seq echo, rad, rad/s, Nm) rows."""
        out: list[can.Message] = [DataFrame(arb, _feedback_bytes(*row)) for arb, row in zip(self._ids, rows)]
        return out


_STATES: tuple[DriveState | None, ...] = tuple(
    DriveState(v) if v in DriveState._value2member_map_ else None for v in range(256)
)


class _Kind(enum.Enum):
    ESTOP = enum.auto()
    SYNC = enum.auto()
    EMCY = enum.auto()
    FEEDBACK = enum.auto()
    COMMAND = enum.auto()
    STATUS = enum.auto()
    HEARTBEAT = enum.auto()


_LENGTH = {
    _Kind.ESTOP: _ESTOP.size,
    _Kind.SYNC: _SYNC.size,
    _Kind.EMCY: _EMCY.size,
    _Kind.FEEDBACK: _FEEDBACK.size,
    _Kind.COMMAND: _COMMAND.size,
    _Kind.STATUS: _STATUS.size,
    _Kind.HEARTBEAT: _HEARTBEAT.size,
}


class Decoder:
    """Decodes the frames of the given nodes; rejects and counts anything it must not apply.

    Tracks the last accepted COMMAND seq per node: a command is new when its seq is 1..127 ahead
    (mod 256) of the last accepted one; a repeat or an older seq is ``STALE_SEQ``.
    """

    def __init__(self, nodes: Iterable[int] = NODE_IDS) -> None:
        nodes = tuple(nodes)
        kinds: dict[int, tuple[_Kind, int]] = {ESTOP_ID: (_Kind.ESTOP, 0), SYNC_ID: (_Kind.SYNC, 0)}
        for n in nodes:
            if n not in NODE_IDS:
                raise ValueError(f"node id must be 1..7, got {n}")
            kinds[EMCY_BASE + n] = (_Kind.EMCY, n)
            kinds[FEEDBACK_BASE + n] = (_Kind.FEEDBACK, n)
            kinds[COMMAND_BASE + n] = (_Kind.COMMAND, n)
            kinds[STATUS_BASE + n] = (_Kind.STATUS, n)
            kinds[HEARTBEAT_BASE + n] = (_Kind.HEARTBEAT, n)
        # id -> (kind, node, length): the length is looked up with the id (an enum-keyed dict costs more)
        self._table = {fid: (kind, node, _LENGTH[kind]) for fid, (kind, node) in kinds.items()}
        self._last_seq: dict[int, int] = {}
        self.rejected: Counter[RejectReason] = Counter()
        self.accepted = 0

    def reset_seq(self, node: int) -> None:
        """Forget a node's last command seq (a drive re-arming after a reset accepts any seq)."""
        self._last_seq.pop(node, None)

    def set_last_seq(self, node: int, seq: int) -> None:
        """Take ``seq`` as the node's last command seq (a drive holding its window on one stream)."""
        self._last_seq[node] = seq & 0xFF

    def _reject(self, reason: RejectReason) -> None:
        self.rejected[reason] += 1

    def feedback(self, data: bytes | bytearray) -> FeedbackValues | None:
        """A FEEDBACK frame's fields (state, seq echo, rad, rad/s, Nm) without building a frame:
        the host's hot path, for an id it knows is a FEEDBACK of one of its nodes."""
        if len(data) != _FEEDBACK.size:
            self._reject(RejectReason.WRONG_LENGTH)
            return None
        values = self._feedback(data)
        if values is not None:
            self.accepted += 1
        return values

    def _feedback(self, data: bytes | bytearray) -> FeedbackValues | None:
        head, vel, tau = _FEEDBACK.unpack(data)
        state = _STATES[head & STATE_MASK]
        if state is None:
            self._reject(RejectReason.BAD_VALUE)
            return None
        return (
            state,
            (head >> 3) & SEQ_ECHO_MASK,
            (head >> 8) * POSITION_RAD_PER_LSB,
            vel * VELOCITY_RAD_S_PER_LSB,
            tau * TORQUE_NM_PER_LSB,
        )

    def sync(self, data: bytes | bytearray) -> int | None:
        """A SYNC frame's counter without building a frame: a drive's hot path, for the SYNC id."""
        if len(data) != _SYNC.size:
            self._reject(RejectReason.WRONG_LENGTH)
            return None
        self.accepted += 1
        return data[0]

    def command(self, node: int, data: bytes | bytearray) -> CommandValues | None:
        """A COMMAND frame's fields (torque, enable, fault reset, seq, damping, mode) without building
        a frame: a drive's hot path, for the id it knows is its own COMMAND."""
        if len(data) != _COMMAND.size:
            self._reject(RejectReason.WRONG_LENGTH)
            return None
        values = self._command(node, COMMAND_BASE + node, data)
        if values is not None:
            self.accepted += 1
        return values

    def _command(self, node: int, arbitration_id: int, data: bytes | bytearray) -> CommandValues | None:
        if command_crc(arbitration_id, data) != data[7]:
            self._reject(RejectReason.BAD_CRC)
            return None
        tau, flags, damping, seq, _res, _crc = _COMMAND.unpack(data)
        last = self._last_seq.get(node)
        if last is not None and not 0 < ((seq - last) & 0xFF) < 128:
            self._reject(RejectReason.STALE_SEQ)
            return None
        self._last_seq[node] = seq
        return (
            tau * TORQUE_NM_PER_LSB,
            bool(flags & FLAG_ENABLE),
            bool(flags & FLAG_FAULT_RESET),
            seq,
            damping * DAMPING_NMS_PER_LSB,
            (flags >> 2) & 0x03,
        )

    def decode(self, arbitration_id: int, data: bytes | bytearray, *, extended: bool = False) -> Frame | None:
        entry = None if extended else self._table.get(arbitration_id)
        if entry is None:
            self._reject(RejectReason.UNKNOWN_ID)
            return None
        kind, node, length = entry
        if len(data) != length:
            self._reject(RejectReason.WRONG_LENGTH)
            return None
        frame = self._decode(kind, node, arbitration_id, bytes(data))
        if frame is not None:
            self.accepted += 1
        return frame

    def _decode(self, kind: _Kind, node: int, arbitration_id: int, data: bytes) -> Frame | None:
        if kind is _Kind.FEEDBACK:
            values = self._feedback(data)
            return None if values is None else Feedback(node, *values)
        if kind is _Kind.COMMAND:
            fields = self._command(node, arbitration_id, data)
            return None if fields is None else Command(node, *fields)
        if kind is _Kind.SYNC:
            return Sync(data[0])
        if kind is _Kind.ESTOP:
            magic, reason = _ESTOP.unpack(data)
            if magic != ESTOP_MAGIC:
                self._reject(RejectReason.BAD_VALUE)
                return None
            return Estop(reason)
        if kind is _Kind.EMCY:
            code, reg, st, bits, stamp = _EMCY.unpack(data)
            state = _STATES[st]
            if state is None:
                self._reject(RejectReason.BAD_VALUE)
                return None
            return Emcy(node, code, reg, state, bits, stamp)
        if kind is _Kind.STATUS:
            fb, wb, tm, td, v = _STATUS.unpack(data)
            return Status(node, fb, wb, tm + TEMP_OFFSET_C, td + TEMP_OFFSET_C, v * VOLTAGE_V_PER_LSB)
        state = _STATES[data[0]]
        if state is None:
            self._reject(RejectReason.BAD_VALUE)
            return None
        return Heartbeat(node, state)
