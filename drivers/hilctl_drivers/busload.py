"""Worst-case CAN bus load of the joint protocol, so a profile that cannot fit its bus fails validation.

Classic CAN (11-bit ids): a frame with n data bytes is at most 47 + 8n + floor((34 + 8n - 1) / 4)
bits (Davis et al., 2007: worst-case stuff bits over the 34 + 8n stuffable bits; 47 counts SOF,
id, control, CRC, delimiters, ACK, EOF and the 3-bit intermission). 8 bytes: 135 bits.

CAN FD (11-bit ids, bit-rate switch): the arbitration and tail at the nominal rate, the data
phase (ESI, DLC, data, stuff count, CRC) at ``data_bitrate``, with worst-case dynamic stuffing in
both and the FD CRC field's fixed stuff bits. Under FD the protocol sends ONE broadcast command
frame carrying every joint's 8-byte command (payload padded to an FD length), which is what
makes 7 joints at 1 kHz fit.

Per cycle: SYNC (1 byte), the commands, one FEEDBACK per joint; per joint STATUS at 100 Hz,
POSITION (the whole position, protocol 3) and HEARTBEAT at 10 Hz. That is an enabled arm, the
case that carries torque. A drive that is not enabled sends POSITION with every FEEDBACK; the
host then sends commands only while it enables (a few cycles) and none while it holds safe.
"""

from __future__ import annotations

from dataclasses import dataclass

STATUS_RATE_HZ = 100.0
POSITION_RATE_HZ = 10.0
HEARTBEAT_RATE_HZ = 10.0
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@dataclass(frozen=True)
class MessageLoad:
    """One message kind's share of the bus."""

    name: str
    payload_bytes: int
    frames_per_s: float
    bit_time_s: float  # worst-case time on the wire of one frame
    load: float  # fraction of the bus (frames_per_s * bit_time_s)


def classic_frame_bits(n_bytes: int) -> int:
    """Worst-case bits of a classic CAN frame with an 11-bit id and ``n_bytes`` (0..8) of data."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {n_bytes}")
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


def fd_length(n_bytes: int) -> int:
    """The smallest CAN FD payload length that holds ``n_bytes``."""
    for length in _FD_LENGTHS:
        if length >= n_bytes:
            return length
    raise ValueError(f"CAN FD carries at most 64 data bytes, got {n_bytes}")


def fd_frame_time_s(n_bytes: int, bitrate: float, data_bitrate: float) -> float:
    """Worst-case wire time of a CAN FD frame (11-bit id, bit-rate switch) holding ``n_bytes``."""
    length = fd_length(n_bytes)
    arbitration = 17  # SOF, 11-bit id, RRS, IDE, FDF, res, BRS
    tail = 12  # CRC delimiter, ACK slot + delimiter, EOF (7), intermission (3) - 1 sampled in data phase
    nominal_bits = arbitration + (arbitration - 1) // 4 + tail
    crc = 17 if length <= 16 else 21
    dynamic = 1 + 4 + 8 * length  # ESI, DLC, data
    data_bits = dynamic + dynamic // 4 + 4 + crc + (4 + crc + 3) // 4  # + stuff count, CRC, fixed stuff bits
    return nominal_bits / bitrate + data_bits / data_bitrate


def bus_load_breakdown(
    n_joints: int, rate_hz: float, bitrate: float = 1_000_000, fd: bool = False, data_bitrate: float = 5_000_000
) -> list[MessageLoad]:
    """Per-message worst-case load for ``n_joints`` joints at ``rate_hz``."""
    if not 1 <= n_joints <= 7:
        raise ValueError(f"the protocol addresses 1..7 joints, got {n_joints}")
    if rate_hz <= 0 or bitrate <= 0 or data_bitrate <= 0:
        raise ValueError("rate_hz, bitrate and data_bitrate must be > 0")

    def t(n_bytes: int) -> float:
        return fd_frame_time_s(n_bytes, bitrate, data_bitrate) if fd else classic_frame_bits(n_bytes) / bitrate

    rows = [("SYNC", 1, rate_hz)]
    if fd:
        rows.append(("COMMAND (broadcast)", 8 * n_joints, rate_hz))
    else:
        rows.append(("COMMAND", 8, rate_hz * n_joints))
    rows += [
        ("FEEDBACK", 8, rate_hz * n_joints),
        ("STATUS", 8, STATUS_RATE_HZ * n_joints),
        ("POSITION", 8, POSITION_RATE_HZ * n_joints),
        ("HEARTBEAT", 1, HEARTBEAT_RATE_HZ * n_joints),
    ]
    return [MessageLoad(name, n, fps, t(n), fps * t(n)) for name, n, fps in rows]


def bus_load(
    n_joints: int, rate_hz: float, bitrate: float = 1_000_000, fd: bool = False, data_bitrate: float = 5_000_000
) -> float:
    """Worst-case bus load (1.0 = full) of the joint protocol; > 1 cannot work, near 1 is unwise."""
    return sum(m.load for m in bus_load_breakdown(n_joints, rate_hz, bitrate, fd, data_bitrate))
