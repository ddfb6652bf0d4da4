"""The hand-written codec agrees with the DBC (cantools), field by field, and rejects bad frames."""

from __future__ import annotations

from importlib import resources

import can
import cantools
import numpy as np
import pytest

from hilctl_drivers import codec
from hilctl_drivers.base import DriveState
from hilctl_drivers.codec import (
    Command,
    Decoder,
    Emcy,
    Estop,
    Feedback,
    Heartbeat,
    Position,
    RejectReason,
    Session,
    SessionAction,
    Status,
    Sync,
)

N = 300


@pytest.fixture(scope="module")
def db() -> cantools.database.Database:
    return cantools.database.load_file(str(resources.files("hilctl_drivers") / "protocol.dbc"))


def _state(rng: np.random.Generator) -> DriveState:
    return DriveState(int(rng.integers(len(DriveState))))


def _random_frames(rng: np.random.Generator) -> list[codec.Frame]:
    """Random frames on the protocol's grid (values exactly representable)."""
    frames: list[codec.Frame] = []
    for _ in range(N):
        n = int(rng.integers(1, 8))
        frames += [
            Estop(int(rng.integers(256))),
            Sync(int(rng.integers(256))),
            Emcy(
                n,
                int(rng.integers(65536)),
                int(rng.integers(256)),
                _state(rng),
                int(rng.integers(65536)),
                int(rng.integers(65536)),
            ),
            Feedback(
                n,
                _state(rng),
                int(rng.integers(32)),
                int(rng.integers(-(2**23), 2**23)) * 1e-6,
                int(rng.integers(-(2**11), 2**11)) * codec.VELOCITY_RAD_S_PER_LSB,
                int(rng.integers(-(2**11), 2**11)) * codec.FEEDBACK_TORQUE_NM_PER_LSB,
            ),
            Position(n, int(rng.integers(-(2**47), 2**47)) * 1e-6),
            Session(n, int(rng.integers(2**32)), SessionAction(int(rng.integers(1, 3)))),
            Command(
                n,
                int(rng.integers(-(2**15), 2**15)) * 0.01,
                bool(rng.integers(2)),
                bool(rng.integers(2)),
                int(rng.integers(256)),
                int(rng.integers(65536)) * 1e-3,
                int(rng.integers(4)),
            ),
            Status(
                n,
                int(rng.integers(65536)),
                int(rng.integers(65536)),
                int(rng.integers(-40, 216)),
                int(rng.integers(-40, 216)),
                int(rng.integers(65536)) * 0.01,
            ),
            Heartbeat(n, _state(rng)),
        ]
    return frames


# codec field -> DBC signal, per frame type
SIGNALS = {
    Estop: {"reason": "reason"},
    Sync: {"counter": "counter"},
    Emcy: {
        "code": "code",
        "error_register": "error_register",
        "state": "state",
        "fault_bits": "fault_bits",
        "stamp_ms": "stamp_ms",
    },
    Feedback: {
        "state": "state",
        "seq_echo": "seq_echo",
        "position_rad": "position",
        "velocity_rad_s": "velocity",
        "torque_nm": "torque",
    },
    Command: {
        "torque_nm": "torque",
        "enable": "enable",
        "fault_reset": "fault_reset",
        "seq": "seq",
        "damping_nms": "damping",
        "mode": "mode",
    },
    Status: {
        "fault_bits": "fault_bits",
        "warning_bits": "warning_bits",
        "temp_motor_c": "temp_motor",
        "temp_drive_c": "temp_drive",
        "bus_voltage_v": "bus_voltage",
    },
    Heartbeat: {"state": "state"},
    Position: {"position_rad": "position"},
    Session: {"session": "session", "action": "action"},
}


def _close(a: object, b: object) -> bool:
    # 48-bit positions at 1 urad: a float's rounding of 1.4e8 rad is about 3e-8
    return bool(np.isclose(float(a), float(b), rtol=1e-15, atol=1e-9))  # type: ignore[arg-type]


def test_crc8_sae_j1850_check_value() -> None:
    assert codec.crc8_j1850(b"123456789") == 0x4B


def test_codec_matches_dbc_both_ways(db: cantools.database.Database) -> None:
    for frame in _random_frames(np.random.default_rng(1)):
        fid = frame.arbitration_id
        msg = db.get_message_by_frame_id(fid)
        data = frame.encode()
        assert len(data) == msg.length
        signals = msg.decode(data, decode_choices=False)
        for field, sig in SIGNALS[type(frame)].items():
            assert _close(getattr(frame, field), signals[sig]), (frame, field, signals)
        if isinstance(frame, Estop):
            assert signals["magic"] == codec.ESTOP_MAGIC
        if isinstance(frame, Command | Feedback | Position | Session):
            assert signals["crc"] == codec.frame_crc(fid, data) == data[7]
        # the other way: cantools encodes, the codec decodes
        fresh = Decoder()
        back = fresh.decode(fid, msg.encode(signals))
        assert back is not None and type(back) is type(frame)
        for field in SIGNALS[type(frame)]:
            assert _close(getattr(back, field), getattr(frame, field)), (frame, back, field)
        assert not fresh.rejected


def test_codec_ids_and_lengths_are_the_dbcs(db: cantools.database.Database) -> None:
    ids = {m.frame_id: m.length for m in db.messages}
    assert len(ids) == 2 + 7 * 7
    for n in codec.NODE_IDS:
        for frame in (
            Emcy(n, 0, 0, DriveState.DISABLED, 0, 0),
            Feedback(n, DriveState.DISABLED, 0, 0, 0, 0),
            Command(n, 0, False, False, 0),
            Status(n, 0, 0, 0, 0, 0),
            Heartbeat(n, DriveState.DISABLED),
            Position(n, 0.0),
            Session(n, 0, SessionAction.CLAIM),
        ):
            assert ids[frame.arbitration_id] == len(frame.encode())


def test_feedback_position_wraps_and_position_frame_carries_it_whole() -> None:
    """FEEDBACK's 24-bit position wraps (the host unwraps it); velocity and torque saturate (a drive
    flags a velocity it cannot carry: EMCY 0x7300); POSITION carries 100 rad as 100 rad."""
    d = Decoder()
    fb = d.decode(0x181, Feedback(1, DriveState.ENABLED, 0, 100.0, -100.0, 1e6).encode())
    assert isinstance(fb, Feedback)
    assert fb.position_rad == pytest.approx(100.0 - 6 * codec.POSITION_WINDOW_RAD)
    assert fb.velocity_rad_s == pytest.approx(-(2**11) * codec.VELOCITY_RAD_S_PER_LSB)
    assert fb.torque_nm == pytest.approx((2**11 - 1) * codec.FEEDBACK_TORQUE_NM_PER_LSB)
    pos = d.decode(0x381, Position(1, 100.0).encode())
    assert isinstance(pos, Position) and pos.position_rad == pytest.approx(100.0, abs=1e-9)


def _cmd(seq: int, tau: float = 1.0) -> bytes:
    return Command(1, tau, True, False, seq).encode()


def _with_crc(fid: int, body: bytes) -> bytes:
    return body[:7] + bytes([codec.frame_crc(fid, body)])


def _fb_bits_flipped() -> bytes:
    data = bytearray(Feedback(1, DriveState.ENABLED, 3, 1.0, 0.0, 2.0).encode())
    data[2] ^= 0x10  # one position bit: 184 Nm or 8.4 rad off would pass without the CRC
    return bytes(data)


@pytest.mark.parametrize(
    ("fid", "data", "reason"),
    [
        (0x201, _cmd(1)[:7] + bytes([_cmd(1)[7] ^ 0x01]), RejectReason.BAD_CRC),
        (0x201, bytes([_cmd(1)[0] ^ 0x80]) + _cmd(1)[1:], RejectReason.BAD_CRC),
        (0x202, _cmd(1), RejectReason.BAD_CRC),  # CRC covers the id: node 1's frame replayed on node 2
        (0x201, _cmd(1)[:6], RejectReason.WRONG_LENGTH),
        (0x181, bytes(7), RejectReason.WRONG_LENGTH),
        (0x080, bytes(2), RejectReason.WRONG_LENGTH),
        (0x123, bytes(8), RejectReason.UNKNOWN_ID),
        (0x188, bytes(8), RejectReason.UNKNOWN_ID),  # node 8 does not exist
        (0x181, bytes(8), RejectReason.BAD_CRC),  # FEEDBACK carries a CRC too (protocol 3)
        (0x181, _fb_bits_flipped(), RejectReason.BAD_CRC),
        (0x182, Feedback(1, DriveState.ENABLED, 3, 1.0, 0.0, 2.0).encode(), RejectReason.BAD_CRC),
        (0x181, _with_crc(0x181, bytes([0x07]) + bytes(7)), RejectReason.BAD_VALUE),  # state 7 is not one
        (0x301, _with_crc(0x301, bytes(4) + bytes([9]) + bytes(3)), RejectReason.BAD_VALUE),  # action 9
        (0x381, bytes(8), RejectReason.BAD_CRC),
        (0x001, bytes([0x00, 0x01]), RejectReason.BAD_VALUE),  # ESTOP without its magic
    ],
)
def test_bad_frames_are_rejected_and_counted(fid: int, data: bytes, reason: RejectReason) -> None:
    d = Decoder()
    assert d.decode(fid, data) is None
    assert d.rejected == {reason: 1}
    assert d.accepted == 0


def test_stale_and_repeated_command_seq_rejected() -> None:
    d = Decoder()
    assert d.decode(0x201, _cmd(10)) is not None
    assert d.decode(0x201, _cmd(10, tau=5.0)) is None  # repeat
    assert d.decode(0x201, _cmd(9)) is None  # older
    assert d.decode(0x201, _cmd(11)) is not None
    assert d.decode(0x201, _cmd(255)) is None  # 244 behind, not ahead
    assert d.rejected == {RejectReason.STALE_SEQ: 3}
    d.reset_seq(1)
    assert d.decode(0x201, _cmd(3)) is not None
    for seq in range(4, 300):  # wraps mod 256
        assert d.decode(0x201, _cmd(seq & 0xFF)) is not None


def test_extended_id_is_unknown() -> None:
    d = Decoder()
    assert d.decode(0x201, _cmd(1), extended=True) is None
    assert d.rejected == {RejectReason.UNKNOWN_ID: 1}


def test_decoder_nodes_validated() -> None:
    with pytest.raises(ValueError, match="node id"):
        Decoder([0])


def test_batch_encoders_give_the_frames_bytes() -> None:
    """``CommandEncoder`` and ``messages`` (a cycle's frames in one call) encode as the frames do."""
    rng = np.random.default_rng(3)
    nodes = [1, 4, 7]
    enc = codec.CommandEncoder(nodes)
    for seq in range(300):
        tau = [float(x) for x in rng.uniform(-400, 400, 3)]
        enable, reset = [bool(x) for x in rng.integers(2, size=3)], [bool(x) for x in rng.integers(2, size=3)]
        msgs = enc.encode(tau, enable, reset, seq)
        frames = [Command(n, tau[i], enable[i], reset[i], seq) for i, n in enumerate(nodes)]
        assert [(m.arbitration_id, bytes(m.data)) for m in msgs] == [(f.arbitration_id, f.encode()) for f in frames]
        assert [bytes(m.data) for m in codec.messages(frames)] == [f.encode() for f in frames]


def test_crc_by_power_tables_equals_the_byte_loop() -> None:
    """The unrolled CRC (a sum of table powers) is the byte-by-byte J1850 CRC over id + body."""
    rng = np.random.default_rng(4)
    for _ in range(2000):
        fid = int(rng.integers(0x201, 0x208))
        body = bytes(rng.integers(256, size=8).tolist())
        assert codec.frame_crc(fid, body) == codec.crc8_j1850(fid.to_bytes(2, "little") + body[:7])


def test_feedback_encoder_and_command_fast_path_match_the_frames() -> None:
    rng = np.random.default_rng(5)
    nodes = [2, 3]
    enc = codec.FeedbackEncoder(nodes)
    for _ in range(200):
        rows = [(_state(rng), int(rng.integers(32)), *(float(x) for x in rng.uniform(-30, 30, 3))) for _ in nodes]
        frames = [Feedback(n, *row) for n, row in zip(nodes, rows)]
        assert [(m.arbitration_id, bytes(m.data)) for m in enc.encode(rows)] == [
            (f.arbitration_id, f.encode()) for f in frames
        ]
    fast, slow = Decoder([2]), Decoder([2])
    for seq in (1, 2, 2, 200, 3):  # a repeat and a jump back are stale on both paths
        data = Command(2, 1.5, True, False, seq, 0.25, 1).encode()
        back = slow.decode(0x202, data)
        assert fast.command(2, data) == _fields(back)
    assert fast.rejected == slow.rejected and fast.accepted == slow.accepted == 3
    bad = bytearray(Command(2, 1.5, True, False, 4).encode())
    bad[0] ^= 1
    assert fast.command(2, bad) is None and fast.rejected[RejectReason.BAD_CRC] == 1
    assert fast.command(2, bytes(7)) is None and fast.rejected[RejectReason.WRONG_LENGTH] == 1


def test_sync_fast_path_counts_as_decode() -> None:
    d = Decoder([1])
    assert d.sync(Sync(200).encode()) == 200 == d.decode(codec.SYNC_ID, Sync(200).encode()).counter  # type: ignore[union-attr]
    assert d.sync(b"\x01\x02") is None and d.rejected[RejectReason.WRONG_LENGTH] == 1
    assert d.accepted == 2
    msg = codec.sync_message(456)
    assert (msg.arbitration_id, bytes(msg.data)) == (Sync(456).arbitration_id, Sync(456).encode())


def _fields(cmd: codec.Frame | None) -> codec.CommandValues | None:
    if cmd is None:
        return None
    assert isinstance(cmd, Command)
    return (cmd.torque_nm, cmd.enable, cmd.fault_reset, cmd.seq, cmd.damping_nms, cmd.mode)


def test_data_frame_is_the_message_python_can_builds() -> None:
    built = codec.DataFrame(0x181, b"\x01\x02\x03")
    plain = can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False)
    slots = [s for cls in type(plain).__mro__ for s in getattr(cls, "__slots__", ()) if s != "__weakref__"]
    assert slots and all(getattr(built, s) == getattr(plain, s) for s in slots)
    assert built.equals(plain) and isinstance(built.data, bytearray)


def test_feedback_fast_path_counts_as_decode() -> None:
    d = Decoder([1])
    fb = Feedback(1, DriveState.ENABLED, 5, 0.25, -1.5, 3.2)
    assert d.feedback(0x181, fb.encode()) == (fb.state, fb.seq_echo, fb.position_rad, fb.velocity_rad_s, fb.torque_nm)
    assert d.decode(0x181, fb.encode()) == fb
    assert d.feedback(0x181, bytes(7)) is None and d.rejected[RejectReason.WRONG_LENGTH] == 1
    assert d.feedback(0x181, _fb_bits_flipped()) is None and d.rejected[RejectReason.BAD_CRC] == 1
    assert d.accepted == 2


def test_the_dbc_names_the_codec_protocol_version(db: cantools.database.Database) -> None:
    """Protocol 3 (FEEDBACK state in 3 bits, seq echo in 5, a CRC); the DBC's VERSION and attribute say so."""
    assert db.version == f"hilctl joint protocol {codec.PROTOCOL_VERSION}"
    assert db.dbc is not None and db.dbc.attributes["ProtocolVersion"].value == codec.PROTOCOL_VERSION
    fb = db.get_message_by_name("FEEDBACK_1")
    echo = fb.get_signal_by_name("seq_echo")
    assert (echo.start, echo.length) == (3, codec.SEQ_ECHO_BITS)
    assert fb.get_signal_by_name("state").length == 3
    assert fb.get_signal_by_name("crc").start == 56
