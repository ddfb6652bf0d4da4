"""The kernel-socket virtual CAN bus (``interface="unix"``): layout, broadcast, access, credentials, queues.

Real kernel sockets throughout; strangers are real processes (one of them drops to another uid
after it connected, so the kernel stamps that uid on its datagrams).
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from hilctl_drivers.base import JointInfo
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.supervision import ForeignFrame
from hilctl_drivers.unix_bus import MAX_DATAGRAM, RESCAN_S, UnixCanBus, pack
from tests.drivers.unix_peers import raw_frame, stranger

SYNC = can.Message(arbitration_id=0x080, data=b"\x07", is_extended_id=False)
NOBODY = 65534


@pytest.fixture
def channel(tmp_path: Path) -> Path:
    return tmp_path / "can"


@pytest.fixture
def pair(channel: Path) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    a = can.Bus(interface="unix", channel=str(channel))
    b = can.Bus(interface="unix", channel=str(channel))
    try:
        yield a, b
    finally:
        a.shutdown()
        b.shutdown()


def test_registered_as_a_python_can_interface_and_frames_round_trip(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    assert isinstance(a, UnixCanBus)
    frames = [
        SYNC,
        can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF, data=b"\x01\x02", is_extended_id=True),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
    ]
    for m in frames:
        a.send(m)
    got = [b.recv(1.0) for _ in frames]
    for sent, rx in zip(frames, got):
        assert rx is not None and rx.equals(sent, timestamp_delta=None, check_channel=False, check_direction=False)
    fd = can.Message(arbitration_id=0x7FF, data=bytes(range(48)), is_fd=True, bitrate_switch=True, is_extended_id=False)
    a.send_batch([fd, fd])
    for _ in range(2):
        rx = b.recv(1.0)
        assert rx is not None and rx.is_fd and rx.bitrate_switch and bytes(rx.data) == bytes(range(48))
    assert b.recv(0.0) is None and a.recv(0.0) is None  # own frames are never heard


def test_the_bytes_are_socketcan_frames(channel: Path) -> None:
    """A plain datagram socket in the directory reads 16-byte can_frame / 72-byte canfd_frame bytes."""
    bus = UnixCanBus(str(channel))
    raw = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        raw.bind(str(channel / f"{os.getpid()}-raw.sock"))
        bus.send(can.Message(arbitration_id=0x181, data=b"\xaa\xbb\xcc", is_extended_id=False))
        frame = raw.recv(1024)
        can_id, length, data = struct.unpack("=IB3x8s", frame)  # can_id, len, __pad/__res0/len8_dlc, data
        assert len(frame) == 16 and (can_id, length, data[:3]) == (0x181, 3, b"\xaa\xbb\xcc")
        bus.send(can.Message(arbitration_id=0x12345, data=b"\x01", is_extended_id=True))
        assert raw.recv(1024)[:4] == struct.pack("=I", 0x12345 | 0x80000000)  # CAN_EFF_FLAG
        bus.send(can.Message(arbitration_id=0x10, data=bytes(12), is_fd=True, is_extended_id=False))
        fd = raw.recv(1024)
        assert len(fd) == 72 and fd[4] == 12 and fd[5] & 0x04  # len, CANFD_FDF
    finally:
        raw.close()
        bus.shutdown()


def test_a_send_reaches_every_other_member(channel: Path) -> None:
    buses = [UnixCanBus(str(channel)) for _ in range(3)]
    try:
        buses[0].send(SYNC)
        assert [b.recv(1.0) is not None for b in buses[1:]] == [True, True]
        assert buses[0].recv(0.0) is None
        buses[2].shutdown()  # a member that leaves takes its socket with it
        buses[1].send(SYNC)
        assert buses[0].recv(1.0) is not None
        assert sorted(p.name for p in channel.iterdir()) == sorted(b._name for b in buses[:2])
    finally:
        for b in buses:
            b.shutdown()


def test_a_member_gone_without_cleaning_up_is_forgotten(channel: Path) -> None:
    a, b = UnixCanBus(str(channel)), UnixCanBus(str(channel))
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    dead.bind(str(channel / "999999-0.sock"))
    dead.close()  # its file stays: sends to it are refused by the kernel
    try:
        a.send(SYNC)
        a.send(SYNC)
        assert b.recv(1.0) is not None and b.recv(1.0) is not None
        assert a.overruns == 0
    finally:
        a.shutdown()
        b.shutdown()


def test_the_channel_directory_is_private(tmp_path: Path) -> None:
    bus = UnixCanBus(str(tmp_path / "fresh"))
    bus.shutdown()
    assert (tmp_path / "fresh").stat().st_mode & 0o777 == 0o700
    (tmp_path / "open").mkdir(mode=0o755)
    os.chmod(tmp_path / "open", 0o755)
    with pytest.raises(can.CanInitializationError, match="mode 755: only its user may enter it"):
        UnixCanBus(str(tmp_path / "open"))
    (tmp_path / "link").symlink_to(tmp_path / "fresh")
    with pytest.raises(can.CanInitializationError, match="not a directory"):
        UnixCanBus(str(tmp_path / "link"))
    if os.geteuid() == 0:
        (tmp_path / "theirs").mkdir(mode=0o700)
        os.chown(tmp_path / "theirs", NOBODY, NOBODY)
        with pytest.raises(can.CanInitializationError, match=f"belongs to uid {NOBODY}"):
            UnixCanBus(str(tmp_path / "theirs"))


@pytest.mark.skipif(os.geteuid() != 0, reason="sending as another uid needs root (setuid after connect)")
def test_a_frame_from_another_uid_is_dropped_counted_and_reported(channel: Path) -> None:
    bus = UnixCanBus(str(channel))
    try:
        stranger(bus.socket_path, bind=str(channel / "PID-0.sock"), uid=NOBODY, payload=raw_frame(0x080, b"\x01"))
        assert bus.recv(0.2) is None
        assert bus.foreign_dropped == 1
        (refused,) = bus.take_foreign()
        assert refused.uid == NOBODY and f"uid {NOBODY}" in refused.reason and refused.arbitration_id == 0x080
        assert bus.take_foreign() == ()
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    ("bind", "reason"),
    [
        (None, "(unbound) is not in the bus directory"),
        ("OUTSIDE", "is not in the bus directory"),
        ("1-0.sock", "sends from another member's socket"),
    ],
    ids=["unbound", "outside-the-directory", "posing-as-another-pid"],
)
def test_a_process_that_is_not_a_member_is_refused(
    channel: Path, tmp_path: Path, bind: str | None, reason: str
) -> None:
    bus = UnixCanBus(str(channel))
    where = {None: None, "OUTSIDE": str(tmp_path / "PID-0.sock"), "1-0.sock": str(channel / "1-0.sock")}[bind]
    try:
        stranger(bus.socket_path, bind=where, payload=raw_frame(0x201, bytes(8)))
        assert bus.recv(0.2) is None
        (refused,) = bus.take_foreign()
        assert reason in refused.reason and refused.arbitration_id == 0x201
    finally:
        bus.shutdown()


def test_members_admit_only_the_pids_given(channel: Path) -> None:
    strict = UnixCanBus(str(channel), members=[os.getpid() + 1])
    other = UnixCanBus(str(channel))
    try:
        other.send(SYNC)  # this process is not among strict's members
        assert strict.recv(0.2) is None and "is not a member" in strict.take_foreign()[0].reason
    finally:
        strict.shutdown()
        other.shutdown()


def test_a_datagram_that_is_no_whole_frame_is_counted_and_dropped(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    assert isinstance(a, UnixCanBus) and isinstance(b, UnixCanBus)
    a._sock.sendto(b"\x00" * 10, b.socket_path)  # type: ignore[union-attr]
    a.send(SYNC)
    rx = b.recv(1.0)
    assert rx is not None and rx.arbitration_id == 0x080 and b.bad_datagrams == 1


def test_receive_blocks_in_the_kernel(pair: tuple[can.BusABC, can.BusABC]) -> None:
    """A quiet bus's timed receive returns None when the timeout is over and burns no CPU meanwhile."""
    _, b = pair
    cpu, wall = time.thread_time(), time.monotonic()
    assert b.recv(0.2) is None
    assert time.monotonic() - wall >= 0.2
    assert time.thread_time() - cpu < 0.02  # a sleep-and-poll loop would spin through it


def test_send_never_blocks_a_full_peer_queue_drops_and_counts(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    assert isinstance(a, UnixCanBus)
    sent = 200
    for _ in range(sent):
        a.send(SYNC)  # nobody reads b meanwhile
    received = 0
    while b.recv(0.0) is not None:
        received += 1
    assert a.overruns > 0 and received + a.overruns == sent
    a.send(SYNC)
    assert b.recv(1.0) is not None  # the bus goes on once the peer reads again


@pytest.mark.skipif(os.geteuid() != 0, reason="sending as another uid needs root (setuid after connect)")
def test_the_driver_reports_a_refused_sender_as_a_foreign_frame(channel: Path) -> None:
    """What the bus refused reaches the host's link events, where the foreign_commander check sees it."""
    bus = UnixCanBus(str(channel))
    driver = CanArmDriver(bus, (JointInfo("j1", 1, 40.0, -3.0, 3.0),), feedback_timeout_s=0.001, own_bus=True)
    try:
        driver.open()
        stranger(bus.socket_path, bind=str(channel / "PID-0.sock"), uid=NOBODY, payload=raw_frame(0x201, bytes(8)))
        deadline = time.monotonic() + 5
        events: list[object] = []
        while not events and time.monotonic() < deadline:
            events = [e for e in driver.read().events if isinstance(e, ForeignFrame)]
        assert events and events[0].arbitration_id == 0x201 and events[0].node == 1
    finally:
        driver.close()


def test_a_directory_deeper_than_a_socket_path_works(tmp_path: Path) -> None:
    """AF_UNIX paths hold 107 bytes; the bus names its sockets through the directory's descriptor."""
    deep = tmp_path / ("d" * 60) / ("e" * 60)
    deep.parent.mkdir()
    a, b = UnixCanBus(str(deep)), UnixCanBus(str(deep))
    try:
        assert len(a.socket_path) > 107
        a.send(SYNC)
        assert b.recv(1.0) is not None and b.foreign_dropped == 0
    finally:
        a.shutdown()
        b.shutdown()
    assert list(deep.iterdir()) == []


def _rows_buffer() -> memoryview:
    return memoryview(bytearray(MAX_DATAGRAM))


def test_the_raw_row_path_carries_classic_frames_as_struct_can_frame_rows(
    pair: tuple[can.BusABC, can.BusABC],
) -> None:
    """``send_batch`` of messages lands in ``recv_rows`` as the very bytes; ``send_rows`` of rows
    reaches ``recv()`` as messages; frames of another kind (FD) wait for ``recv()``, in order."""
    a, b = pair
    assert isinstance(a, UnixCanBus) and isinstance(b, UnixCanBus)
    buf = _rows_buffer()
    frames = [SYNC, can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False)]
    a.send_batch(frames)
    assert b.recv_rows(buf, 1.0) == 2
    assert bytes(buf[:32]) == pack(frames) == raw_frame(0x080, b"\x07") + raw_frame(0x201, bytes(range(8)))
    rows = memoryview(bytearray(raw_frame(0x181, bytes(8)) + raw_frame(0x1ABCDEF | 0x80000000, b"\x01")))
    b.send_rows(rows, 2)
    got = [a.recv(1.0), a.recv(1.0)]
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got if m is not None] == [
        (0x181, False, bytes(8)),
        (0x1ABCDEF, True, b"\x01"),
    ]
    a.send(can.Message(arbitration_id=0x201, data=bytes(12), is_fd=True, is_extended_id=False))
    a.send(SYNC)
    assert b.recv_rows(buf, 1.0) == 0 and b.pending_frames == 1  # the FD frame is left as a message
    assert b.recv_rows(buf, 0.0) == 0  # ... and nothing is read past it
    fd = b.recv(0.0)
    assert fd is not None and fd.is_fd and len(fd.data) == 12
    assert b.recv_rows(buf, 1.0) == 1 and bytes(buf[:16]) == raw_frame(0x080, b"\x07")
    assert b.recv_rows(buf, 0.0) == 0 and b.recv(0.0) is None


def test_the_raw_row_path_checks_senders_and_lengths_as_recv_does(channel: Path) -> None:
    bus = UnixCanBus(str(channel))
    peer = UnixCanBus(str(channel))
    buf = _rows_buffer()
    try:
        stranger(bus.socket_path, bind=str(channel / "PID-0.sock"), uid=NOBODY, payload=raw_frame(0x080, b"\x01"))
        assert bus.recv_rows(buf, 0.5) == 0 and bus.foreign_dropped == 1
        (refused,) = bus.take_foreign()
        assert f"uid {NOBODY}" in refused.reason and refused.arbitration_id == 0x080
        peer._sock.sendto(b"\x00" * 10, bus.socket_path)  # type: ignore[union-attr]
        assert bus.recv_rows(buf, 0.5) == 0 and bus.bad_datagrams == 1 and bus.pending_frames == 0
        cpu, wall = time.thread_time(), time.monotonic()
        assert bus.recv_rows(buf, 0.2) == 0  # a quiet bus: blocks in the kernel for the timeout
        assert time.monotonic() - wall >= 0.2 and time.thread_time() - cpu < 0.02
        with pytest.raises(ValueError, match="buf holds 16 bytes"):
            bus.recv_rows(memoryview(bytearray(16)), 0.0)
    finally:
        bus.shutdown()
        peer.shutdown()


def test_send_rows_never_blocks_a_full_peer_queue_drops_and_counts(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    assert isinstance(a, UnixCanBus)
    rows = memoryview(bytearray(raw_frame(0x080, b"\x07") * 3))
    for _ in range(100):
        a.send_rows(rows, 3)
    received = 0
    while b.recv(0.0) is not None:
        received += 1
    assert a.overruns > 0 and received + a.overruns == 300


def test_a_sender_on_an_abstract_socket_is_refused_not_a_crash(channel: Path) -> None:
    """An unbound sender that asks for credentials is autobound by the kernel to an abstract name
    (bytes, not a path): refused and counted by both receive paths."""
    bus = UnixCanBus(str(channel))
    frame = raw_frame(0x080, bytes([7]))
    code = textwrap.dedent(
        f"""
        import socket
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        s.sendto({frame!r}, {bus.socket_path!r})
        """
    )
    try:
        for receive in (lambda: bus.recv(1.0), lambda: bus.recv_rows(memoryview(bytearray(MAX_DATAGRAM)), 1.0)):
            subprocess.run([sys.executable, "-c", code], check=True, timeout=30)
            assert not receive()
        refused = bus.take_foreign()
        assert bus.foreign_dropped == 2 and all("abstract socket" in r.reason for r in refused)
    finally:
        bus.shutdown()


def test_a_datagram_longer_than_a_read_is_counted_and_dropped(pair: tuple[can.BusABC, can.BusABC]) -> None:
    """Cut to the buffer, 289.5 frames would look like 288 whole ones: the kernel's MSG_TRUNC says otherwise."""
    a, b = pair
    assert isinstance(a, UnixCanBus) and isinstance(b, UnixCanBus)
    too_long = raw_frame(0x201, bytes(8)) * 289 + b"\xaa" * 8
    a._send_datagram(too_long, 289)
    assert b.recv_rows(memoryview(bytearray(MAX_DATAGRAM)), 1.0) == 0 and b.bad_datagrams == 1
    a._send_datagram(too_long, 289)
    a.send(SYNC)
    rx = b.recv(1.0)
    assert rx is not None and rx.arbitration_id == 0x080 and b.bad_datagrams == 2


def test_frames_never_follow_a_channel_path_that_was_swapped(channel: Path, tmp_path: Path) -> None:
    """Members are addressed by the channel's path only while it names the directory bound at start:
    renamed away and replaced by a symlink elsewhere, sends keep reaching the real peers."""
    a, b = UnixCanBus(str(channel)), UnixCanBus(str(channel))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    spy = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        a.send(SYNC)
        assert b.recv(1.0) is not None
        channel.rename(tmp_path / "moved")
        channel.symlink_to(elsewhere)
        spy.bind(str(elsewhere / os.path.basename(b.socket_path)))
        spy.setblocking(False)
        time.sleep(2 * RESCAN_S)
        a.send(SYNC)
        assert b.recv(1.0) is not None
        with pytest.raises(BlockingIOError):
            spy.recv(64)
    finally:
        spy.close()
        a.shutdown()
        b.shutdown()
