"""Hot-path codec of the joint protocol: precompiled ``struct`` layouts, typed frames, a counting decoder.

``protocol.dbc`` is the source of truth; ``tests/drivers/test_codec.py`` round-trips random frames
through this codec and cantools reading the DBC, field by field. Values are physical units in the
frames (rad, rad/s, Nm) and quantised on encode to the protocol's resolution.

Every frame that moves the arm or reports its state carries a CRC-8 over its id and bytes 0-6
(COMMAND, SESSION one way; FEEDBACK, POSITION the other). FEEDBACK's position is the low 24 bits
of the drive's position counter: it wraps (every 16.777216 rad) instead of saturating, the host
unwraps it, and POSITION carries the whole counter (48 bits) to anchor it.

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
SESSION_BASE = 0x300
POSITION_BASE = 0x380
HEARTBEAT_BASE = 0x700
ESTOP_MAGIC = 0xE5
#: the joint protocol version (the DBC's VERSION and ``ProtocolVersion`` attribute)
PROTOCOL_VERSION = 3
#: FEEDBACK byte 0: drive state in bits 0-2, the seq echo in bits 3-7 (since protocol 2)
STATE_MASK = 0x07
SEQ_ECHO_BITS = 5
SEQ_ECHO_MASK = (1 << SEQ_ECHO_BITS) - 1

POSITION_RAD_PER_LSB = 1e-6
#: FEEDBACK's position field wraps after this many radians (2**24 counts)
POSITION_WINDOW_RAD = (1 << 24) * POSITION_RAD_PER_LSB
#: the whole position counter (POSITION, 48 bits) saturates here: beyond it a drive reports EMCY 0x7300
POSITION_LIMIT_RAD = ((1 << 47) - 1) * POSITION_RAD_PER_LSB
VELOCITY_RAD_S_PER_LSB = 0.02
#: FEEDBACK's velocity field (12 bits) holds at most this; beyond it a drive reports EMCY 0x7300
VELOCITY_LIMIT_RAD_S = ((1 << 11) - 1) * VELOCITY_RAD_S_PER_LSB
TORQUE_NM_PER_LSB = 0.01
#: FEEDBACK's torque (12 bits) covers the COMMAND's whole range on a coarser grid
FEEDBACK_TORQUE_NM_PER_LSB = 0.16
DAMPING_NMS_PER_LSB = 1e-3
VOLTAGE_V_PER_LSB = 0.01
TEMP_OFFSET_C = -40

FLAG_ENABLE = 0x01
FLAG_FAULT_RESET = 0x02

_I48_MAX = (1 << 47) - 1
_I16_MAX = (1 << 15) - 1
_I12_MAX = (1 << 11) - 1
_U24 = (1 << 24) - 1

_ESTOP = struct.Struct("<BB")
_SYNC = struct.Struct("<B")
_EMCY = struct.Struct("<HBBHH")
# bytes 0-3 as one i32 (low byte state|seq, high 24 bits position), bytes 4-6 velocity|torque, CRC
_FEEDBACK = struct.Struct("<iHBB")
_COMMAND = struct.Struct("<hBHBBB")
_STATUS = struct.Struct("<HHBBH")
_SESSION = struct.Struct("<IBHB")
_POSITION = struct.Struct("<IHBB")  # the 48-bit counter as u32 + u16, reserved, CRC
_HEARTBEAT = struct.Struct("<B")


class EmcyCode(enum.IntEnum):
    """EMCY error codes (CANopen-style) a drive reports."""

    CLEARED = 0x0000
    OVERCURRENT = 0x2310
    OVERTEMP = 0x4210
    #: a sensor reads outside what its field carries (or not a number): the drive faults
    SENSOR = 0x7300
    WATCHDOG = 0x8130
    #: a reset or claim the drive refused (wrong session, rate limit, drive in use)
    RESET_REFUSED = 0xFF01


class SessionAction(enum.IntEnum):
    """What a SESSION frame asks of a drive."""

    CLAIM = 1  # a free drive (disabled, not latched) takes this session value
    RESET = 2  # clears the latch of the session it names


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
_P7, _P6, _P5, _P4, _P3, _P2, _P1 = _POW[7], _POW[6], _POW[5], _POW[4], _POW[3], _POW[2], _POW[1]


def _crc_body(register: int, body: bytes | bytearray) -> int:
    """Finish a frame CRC from ``register`` over bytes 0-6 of ``body``."""
    return _crc_id_term(register) ^ _crc_bytes(body)


def _crc_id_term(register: int) -> int:
    """The constant part of a frame's CRC: the register after its id, through 7 bytes, final xor."""
    return _P7[register] ^ 0xFF


def _crc_bytes(b: bytes | bytearray) -> int:
    """The part of a frame's CRC that bytes 0-6 contribute (linear: their table powers' sum)."""
    return _P7[b[0]] ^ _P6[b[1]] ^ _P5[b[2]] ^ _P4[b[3]] ^ _P3[b[4]] ^ _P2[b[5]] ^ _P1[b[6]]


def frame_crc(arbitration_id: int, body: bytes | bytearray) -> int:
    """The CRC of COMMAND, SESSION, FEEDBACK and POSITION: over the 11-bit id as 2 little-endian
    bytes, then bytes 0-6 (so a frame replayed on another id fails)."""
    return _crc_body(_crc_after_id(arbitration_id), body)


def _with_crc(arbitration_id: int, body: bytes) -> bytes:
    return body[:7] + bytes((frame_crc(arbitration_id, body),))


def _q(value: float, lsb: float, limit: int) -> int:
    """Quantise to the nearest count, saturating at the field's range (a drive flags what it cannot
    carry: EMCY 0x7300)."""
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
    """A drive's answer to a SYNC. ``position_rad`` is carried modulo ``POSITION_WINDOW_RAD`` (it
    decodes into +-8.388608 rad); ``torque_nm`` is what the drive applies from this SYNC on."""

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
        return _feedback_bytes(
            _crc_id_term(_crc_after_id(self.arbitration_id)),
            self.state,
            self.seq_echo,
            self.position_rad,
            self.velocity_rad_s,
            self.torque_nm,
        )


def _feedback_bytes(
    crc_id: int, state: DriveState, seq_echo: int, position_rad: float, velocity_rad_s: float, torque_nm: float
) -> bytes:
    """FEEDBACK's bytes; ``crc_id`` is the id's CRC term (``T^7[crc after id] ^ 0xFF``)."""
    pos = round(position_rad / POSITION_RAD_PER_LSB) & _U24  # wraps: the host unwraps it
    b0 = ((seq_echo & SEQ_ECHO_MASK) << 3) | (int(state) & STATE_MASK)
    w = (_q(velocity_rad_s, VELOCITY_RAD_S_PER_LSB, _I12_MAX) & 0xFFF) | (
        (_q(torque_nm, FEEDBACK_TORQUE_NM_PER_LSB, _I12_MAX) & 0xFFF) << 12
    )
    crc = (
        crc_id
        ^ _P7[b0]
        ^ _P6[pos & 0xFF]
        ^ _P5[(pos >> 8) & 0xFF]
        ^ _P4[pos >> 16]
        ^ _P3[w & 0xFF]
        ^ _P2[(w >> 8) & 0xFF]
        ^ _P1[w >> 16]
    )
    head = (pos << 8) | b0
    return _FEEDBACK.pack(head - (1 << 32) if head >> 31 else head, w & 0xFFFF, w >> 16, crc)


@dataclass(frozen=True, slots=True)
class Position:
    """The whole position counter of a drive at a SYNC, sent just before that SYNC's FEEDBACK (on
    every SYNC while the drive is not enabled, at 10 Hz while it is): it anchors the host's unwrapping."""

    node: int
    position_rad: float

    @property
    def arbitration_id(self) -> int:
        return POSITION_BASE + self.node

    def encode(self) -> bytes:
        c = _q(self.position_rad, POSITION_RAD_PER_LSB, _I48_MAX) & ((1 << 48) - 1)
        return _with_crc(self.arbitration_id, _POSITION.pack(c & 0xFFFFFFFF, c >> 32, 0, 0))


@dataclass(frozen=True, slots=True)
class Session:
    """The host's session value for one drive: ``CLAIM`` when it enables a free drive, ``RESET``
    to clear the latch an ESTOP or a fault set under that session (``docs/safety.md``)."""

    node: int
    session: int
    action: SessionAction

    @property
    def arbitration_id(self) -> int:
        return SESSION_BASE + self.node

    def encode(self) -> bytes:
        return _with_crc(self.arbitration_id, _SESSION.pack(self.session & 0xFFFFFFFF, int(self.action), 0, 0))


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
        return _with_crc(self.arbitration_id, body)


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


Frame = Estop | Sync | Emcy | Feedback | Command | Status | Heartbeat | Position | Session
#: a FEEDBACK's fields as ``Decoder.feedback`` returns them: state, seq echo, rad, rad/s, Nm
FeedbackValues = tuple[DriveState, int, float, float, float]
#: a COMMAND's fields as ``Decoder.command`` returns them: Nm, enable, fault reset, seq, Nm s/rad, mode
CommandValues = tuple[float, bool, bool, int, float, int]


class DataFrame(can.Message):
    """A standard-id data frame as ``can.Message(arbitration_id=..., data=..., is_extended_id=False)``
    builds it (every attribute the same, tested), in half its time: the protocol's frames are all
    of this kind, and a cycle builds five."""

    __slots__ = ()

    def __init__(self, arbitration_id: int, data: bytes | bytearray) -> None:  # the base's checks never apply here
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
        self._crc_id = [_crc_id_term(_crc_after_id(i)) for i in self._ids]
        self._bodies = bytearray(_COMMAND.size * len(self._ids))  # ``encode``'s frames before they are messages

    @property
    def ids(self) -> list[int]:
        """The COMMAND id of each node, in node order."""
        return self._ids

    def encode_into(
        self,
        buf: bytearray,
        offset: int,
        stride: int,
        torques_nm: Sequence[float],
        enable: Sequence[bool],
        fault_reset: Sequence[bool],
        seq: int,
    ) -> None:
        """Each node's 8 COMMAND bytes into ``buf`` at ``offset + k * stride`` (node ``k``, in node
        order): torque, enable and fault-reset flags, one seq. A row buffer (``stride`` 16, ``offset``
        at the rows' data) gets the frames as SocketCAN rows, with no message object."""
        pack, seq, lsb, hi, lo = _COMMAND.pack_into, seq & 0xFF, TORQUE_NM_PER_LSB, _I16_MAX, -_I16_MAX - 1
        p7, p6, p5 = _P7, _P6, _P5
        seq_crc = _P2[seq]
        for crc_id, tau, en, reset in zip(self._crc_id, torques_nm, enable, fault_reset):
            flags = (FLAG_ENABLE if en else 0) | (FLAG_FAULT_RESET if reset else 0)
            t = round(tau / lsb)  # ``_q`` inlined: the nearest count, saturated
            t = hi if t > hi else (lo if t < lo else t)
            crc = crc_id ^ p7[t & 0xFF] ^ p6[(t >> 8) & 0xFF] ^ p5[flags] ^ seq_crc
            pack(buf, offset, t, flags, 0, seq, 0, crc)
            offset += stride

    def encode(
        self, torques_nm: Sequence[float], enable: Sequence[bool], fault_reset: Sequence[bool], seq: int
    ) -> list[can.Message]:
        """One message per node, in node order (``encode_into``'s bytes)."""
        size, bodies = _COMMAND.size, self._bodies
        self.encode_into(bodies, 0, size, torques_nm, enable, fault_reset, seq)
        return [DataFrame(arb, bodies[k * size : (k + 1) * size]) for k, arb in enumerate(self._ids)]


class FeedbackEncoder:
    """A drive set's FEEDBACK frames of one SYNC in one call (the virtual arm's hot path)."""

    def __init__(self, nodes: Sequence[int]) -> None:
        self._ids = [(FEEDBACK_BASE + n, _crc_id_term(_crc_after_id(FEEDBACK_BASE + n))) for n in nodes]

    def encode(self, rows: Sequence[FeedbackValues]) -> list[can.Message]:
        """One message per node, in node order, from (state, seq echo, rad, rad/s, Nm) rows."""
        out: list[can.Message] = [
            DataFrame(arb, _feedback_bytes(crc_id, *row)) for (arb, crc_id), row in zip(self._ids, rows)
        ]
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
    SESSION = enum.auto()
    POSITION = enum.auto()


_LENGTH = {
    _Kind.ESTOP: _ESTOP.size,
    _Kind.SYNC: _SYNC.size,
    _Kind.EMCY: _EMCY.size,
    _Kind.FEEDBACK: _FEEDBACK.size,
    _Kind.COMMAND: _COMMAND.size,
    _Kind.STATUS: _STATUS.size,
    _Kind.HEARTBEAT: _HEARTBEAT.size,
    _Kind.SESSION: _SESSION.size,
    _Kind.POSITION: _POSITION.size,
}
_ACTIONS = {int(a): a for a in SessionAction}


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
            kinds[SESSION_BASE + n] = (_Kind.SESSION, n)
            kinds[POSITION_BASE + n] = (_Kind.POSITION, n)
        # id -> (kind, node, length): the length is looked up with the id (an enum-keyed dict costs more)
        self._table = {fid: (kind, node, _LENGTH[kind]) for fid, (kind, node) in kinds.items()}
        self._crc_terms = {fid: _crc_id_term(_crc_after_id(fid)) for fid in kinds}  # CRC's id part
        self._last_seq: dict[int, int] = {}
        self.rejected: Counter[RejectReason] = Counter()
        self.accepted = 0

    def reset_seq(self, node: int) -> None:
        """Forget a node's last command seq (a drive re-arming after a reset accepts any seq)."""
        self._last_seq.pop(node, None)

    def set_last_seq(self, node: int, seq: int) -> None:
        """Take ``seq`` as the node's last command seq (a drive holding its window on one stream)."""
        self._last_seq[node] = seq & 0xFF

    def _crc_term(self, arbitration_id: int) -> int:
        """The id's part of a frame CRC (computed once per id of the decoder's nodes)."""
        term = self._crc_terms.get(arbitration_id)
        return _crc_id_term(_crc_after_id(arbitration_id)) if term is None else term

    def _reject(self, reason: RejectReason) -> None:
        self.rejected[reason] += 1

    def feedback(self, arbitration_id: int, data: bytes | bytearray) -> FeedbackValues | None:
        """A FEEDBACK frame's fields (state, seq echo, rad within the window, rad/s, Nm) without
        building a frame: the host's hot path, for an id it knows is a FEEDBACK of one of its nodes.

        The bytes are taken apart once into locals: the CRC's table powers and the fields are read
        from them (the same integers as ``_FEEDBACK``'s layout gives, at half a ``struct`` call's cost).
        """
        if len(data) != _FEEDBACK.size:
            self._reject(RejectReason.WRONG_LENGTH)
            return None
        b0, b1, b2, b3, b4, b5, b6, crc = data
        term = self._crc_terms.get(arbitration_id)
        if term is None:
            term = self._crc_term(arbitration_id)
        if term ^ _P7[b0] ^ _P6[b1] ^ _P5[b2] ^ _P4[b3] ^ _P3[b4] ^ _P2[b5] ^ _P1[b6] != crc:
            self._reject(RejectReason.BAD_CRC)
            return None
        state = _STATES[b0 & STATE_MASK]
        if state is None:
            self._reject(RejectReason.BAD_VALUE)
            return None
        self.accepted += 1
        pos = b1 | (b2 << 8) | (b3 << 16)  # bytes 1-3: the position, signed 24 bits
        vel = b4 | ((b5 & 0x0F) << 8)  # 12 bits each, two's complement
        tau = (b5 >> 4) | (b6 << 4)
        return (
            state,
            b0 >> 3,
            (pos - ((pos & 0x800000) << 1)) * POSITION_RAD_PER_LSB,
            (vel - ((vel & 0x800) << 1)) * VELOCITY_RAD_S_PER_LSB,
            (tau - ((tau & 0x800) << 1)) * FEEDBACK_TORQUE_NM_PER_LSB,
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
        if self._crc_term(arbitration_id) ^ _crc_bytes(data) != data[7]:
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
        if kind is _Kind.FEEDBACK:  # counts what it accepts or rejects itself
            values = self.feedback(arbitration_id, data)
            return None if values is None else Feedback(node, *values)
        if len(data) != length:
            self._reject(RejectReason.WRONG_LENGTH)
            return None
        frame = self._decode(kind, node, arbitration_id, bytes(data))
        if frame is not None:
            self.accepted += 1
        return frame

    def _decode(self, kind: _Kind, node: int, arbitration_id: int, data: bytes) -> Frame | None:
        if kind is _Kind.SESSION or kind is _Kind.POSITION:
            return self._crc_framed(kind, node, arbitration_id, data)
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

    def _crc_framed(self, kind: _Kind, node: int, arbitration_id: int, data: bytes) -> Session | Position | None:
        if self._crc_term(arbitration_id) ^ _crc_bytes(data) != data[7]:
            self._reject(RejectReason.BAD_CRC)
            return None
        if kind is _Kind.POSITION:
            lo, hi, _res, _crc = _POSITION.unpack(data)
            c = lo | (hi << 32)
            return Position(node, (c - ((c & (1 << 47)) << 1)) * POSITION_RAD_PER_LSB)
        session, action, _res16, _crc = _SESSION.unpack(data)
        act = _ACTIONS.get(action)
        if act is None:
            self._reject(RejectReason.BAD_VALUE)
            return None
        return Session(node, session, act)
