"""The realtime arm's compiled bus path (``firmware.serve_rows`` on the unix bus's row port) keeps the bus's contract.

A member is checked once by Python, then answered without it; a sender of another uid, one that
is not a member, an abstract socket and a cut datagram are refused or counted as the bus's own
receive does and never answered; a full peer queue drops and counts; a member gone without
cleaning up is forgotten. Real kernel sockets, the arm's realtime loop in a thread, strangers as
real processes (``tests/drivers/test_unix_bus.py`` holds the same checks on the bus's Python paths).
"""

from __future__ import annotations

import array
import os
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from hilctl_drivers import codec
from hilctl_drivers.unix_bus import IO_NAMELEN, RESCAN_S, TRUSTED_IDS, UnixCanBus, pack
from hilctl_sim import firmware as fw
from hilctl_sim.virtual_arm import (
    SYNC_EXPECTED_PERIODS,
    SYNC_QUIET_AFTER_NS,
    SYNC_QUIET_BEFORE_NS,
    VirtualArm,
    VirtualArmConfig,
)
from tests.drivers.unix_peers import raw_frame, stranger

NODES = (1, 2)
NOBODY = 65534
FEEDBACK = {codec.FEEDBACK_BASE + n for n in NODES}


SYNC = raw_frame(codec.SYNC_ID, b"\x07")


class Arm:
    """A virtual arm's realtime loop in a thread on its own bus in ``channel``."""

    def __init__(self, channel: Path, members: list[int] | None = None) -> None:
        self.bus = UnixCanBus(str(channel), members=members)
        self.arm = VirtualArm(VirtualArmConfig(node_ids=NODES), self.bus)
        self.errors: list[BaseException] = []
        self._stop = threading.Event()
        self._loop = threading.Thread(target=self._run, daemon=True)
        self._loop.start()

    def _run(self) -> None:
        try:
            self.arm.run_realtime(self._stop)
        except BaseException as e:  # the tests assert the loop never dies
            self.errors.append(e)

    def close(self) -> None:
        self._stop.set()
        self._loop.join(5.0)
        self.bus.shutdown()
        assert not self._loop.is_alive() and not self.errors


@pytest.fixture
def channel(tmp_path: Path) -> Path:
    return tmp_path / "can"


@pytest.fixture
def arm(channel: Path) -> Iterator[Arm]:
    a = Arm(channel)
    try:
        yield a
    finally:
        a.close()


def _member(channel: Path) -> UnixCanBus:
    """A host joining the bus, once the arm has had the time to find it (``RESCAN_S``)."""
    host = UnixCanBus(str(channel))
    time.sleep(3 * RESCAN_S)
    return host


def _answered(host: UnixCanBus, within_s: float = 2.0) -> set[int]:
    """The ids of the frames ``host`` hears until both FEEDBACKs came or ``within_s`` passed."""
    got: set[int] = set()
    deadline = time.monotonic() + within_s
    while not got >= FEEDBACK and time.monotonic() < deadline:
        m = host.recv(0.05)
        if m is not None:
            got.add(m.arbitration_id)
    return got


def _wait(cond: Callable[[], bool], within_s: float = 2.0) -> bool:
    deadline = time.monotonic() + within_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.005)
    return cond()


def test_a_member_is_checked_once_and_then_answered_without_python(arm: Arm, channel: Path) -> None:
    host = _member(channel)
    try:
        for _ in range(5):
            host._send_datagram(SYNC, 1)
            assert _answered(host) >= FEEDBACK
        port = arm.bus._port
        assert port is not None
        (row,) = port.trusted_len.nonzero()[0]  # the one sender, as the kernel names it, with its pid and uid
        address = port.trusted[row, 2 : port.trusted_len[row]].tobytes().rstrip(b"\0")
        assert address.endswith(b"/" + os.fsencode(os.path.basename(host.socket_path)))
        assert struct.unpack_from("=iI", port.trusted[row].tobytes(), 112) == (os.getpid(), os.geteuid())
        assert arm.arm.syncs == 5 and arm.bus.foreign_dropped == 0
    finally:
        host.shutdown()


def test_the_trusted_senders_are_forgotten_when_the_directory_changes(arm: Arm, channel: Path) -> None:
    """A member that left may have its pid reused by a stranger: every sender is checked again."""
    host = _member(channel)
    try:
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK
        port = arm.bus._port
        assert port is not None and port.trusted_len.nonzero()[0].size == 1
        newcomer = UnixCanBus(str(channel))  # kept to the end: the directory changes once
        try:
            assert _wait(lambda: not port.trusted_len.any())
            host._send_datagram(SYNC, 1)
            assert _answered(host) >= FEEDBACK and port.trusted_len.nonzero()[0].size == 1
        finally:
            newcomer.shutdown()
    finally:
        host.shutdown()


@pytest.mark.skipif(os.geteuid() != 0, reason="sending as another uid needs root (setuid after connect)")
def test_a_sender_of_another_uid_is_refused_counted_and_kept_never_answered(arm: Arm, channel: Path) -> None:
    host = _member(channel)
    try:
        host._send_datagram(SYNC, 1)  # a member first: the compiled loop trusts it from here on
        assert _answered(host) >= FEEDBACK
        stranger(arm.bus.socket_path, bind=str(channel / "PID-0.sock"), uid=NOBODY, payload=SYNC, autobind=True)
        assert _wait(lambda: arm.bus.foreign_dropped == 1)
        (refused,) = arm.bus.take_foreign()
        assert refused.uid == NOBODY and f"uid {NOBODY}" in refused.reason and refused.arbitration_id == codec.SYNC_ID
        assert arm.arm.syncs == 1  # its SYNC was not handled
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK and arm.arm.syncs == 2
    finally:
        host.shutdown()


@pytest.mark.parametrize(
    ("bind", "reason"),
    [
        (None, "abstract socket"),  # unbound, asking for credentials: the kernel autobinds an abstract name
        ("OUTSIDE", "is not in the bus directory"),
        ("1-0.sock", "sends from another member's socket"),
    ],
    ids=["abstract", "outside-the-directory", "posing-as-another-pid"],
)
def test_a_sender_that_is_no_member_is_refused_by_the_compiled_loop(
    arm: Arm, channel: Path, tmp_path: Path, bind: str | None, reason: str
) -> None:
    where = {None: None, "OUTSIDE": str(tmp_path / "PID-0.sock"), "1-0.sock": str(channel / "1-0.sock")}[bind]
    stranger(arm.bus.socket_path, bind=where, payload=SYNC, autobind=True)
    assert _wait(lambda: arm.bus.foreign_dropped == 1)
    (refused,) = arm.bus.take_foreign()
    assert reason in refused.reason and arm.arm.syncs == 0


def test_only_the_pids_given_are_members(channel: Path) -> None:
    strict = Arm(channel, members=[os.getpid() + 1])
    host = _member(channel)
    try:
        host._send_datagram(SYNC, 1)
        assert _wait(lambda: strict.bus.foreign_dropped == 1)
        assert "is not a member" in strict.bus.take_foreign()[0].reason and strict.arm.syncs == 0
    finally:
        host.shutdown()
        strict.close()


def test_a_cut_datagram_from_a_member_is_counted_and_not_handled(arm: Arm, channel: Path) -> None:
    """Cut to the input rows, 289.5 frames (a SYNC among them) would look like 288 whole ones."""
    host = _member(channel)
    try:
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK
        host._send_datagram(SYNC * 289 + b"\xaa" * 8, 289)
        assert _wait(lambda: arm.bus.bad_datagrams == 1)
        host._send_datagram(b"\x00" * 10, 1)  # no whole frame
        assert _wait(lambda: arm.bus.bad_datagrams == 2)
        assert arm.arm.syncs == 1 and arm.bus.foreign_dropped == 0
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK and arm.arm.syncs == 2
    finally:
        host.shutdown()


def test_a_full_peer_queue_drops_and_counts_the_answers(arm: Arm, channel: Path) -> None:
    host = _member(channel)
    try:
        for _ in range(40):  # nobody reads the host meanwhile: its queue holds 10 datagrams
            host._send_datagram(SYNC, 1)
            time.sleep(0.002)
        assert _wait(lambda: arm.arm.syncs == 40) and arm.bus.overruns > 0
        while host.recv(0.0) is not None:
            pass
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK  # the bus goes on once the peer reads again
    finally:
        host.shutdown()


def test_a_member_gone_without_cleaning_up_is_forgotten(arm: Arm, channel: Path) -> None:
    gone, host = UnixCanBus(str(channel)), _member(channel)
    try:
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK
        assert gone._sock is not None
        gone._sock.close()  # its socket file stays: a send to it is refused
        port = arm.bus._port
        assert port is not None and len(port.peers) == 2
        assert _wait(lambda: host._send_datagram(SYNC, 1) or len(port.peers) == 1)
    finally:
        host.shutdown()
        gone.shutdown()


def test_the_compiled_check_wants_the_address_and_the_credentials_of_a_trustedraw_frame(channel: Path) -> None:
    """A trusted row with the sender's address but another pid (a pid reused at a member's path) is
    no match: the datagram goes to Python. With its pid and uid it is handled and answered at once."""
    bus = UnixCanBus(str(channel))
    arm = VirtualArm(VirtualArmConfig(node_ids=NODES), bus)
    code = textwrap.dedent(
        f"""
        import os, socket, sys
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        s.bind({str(channel)!r} + f"/{{os.getpid()}}-0.sock")
        s.settimeout(5.0)
        for _ in sys.stdin:
            s.sendto({SYNC!r}, {bus.socket_path!r})
            print(len(s.recv(4096)) if _.strip() == "answer" else 0, flush=True)
        """
    )
    sender = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert sender.stdin is not None and sender.stdout is not None
    port, bank = bus.row_port(), arm._bank

    def serve() -> int:
        bus.refresh_port()
        return fw.serve_rows(
            port.fd, time.monotonic_ns() + 300_000_000, arm._scratch, port.name, port.control, port.trusted,
            port.trusted_len, port.peers, port.peer_len, port.io, bank.rows, 0.0, arm._qpos, arm._qvel, bank.I, bank.F,
        )  # fmt: skip

    try:
        sender.stdin.write("once\n")
        sender.stdin.flush()
        assert serve() == fw.SERVE_ADMIT and sender.stdout.readline().strip() == "0"
        address = port.name[: port.io[IO_NAMELEN]].copy()
        time.sleep(3 * RESCAN_S)
        bus.refresh_port()  # the sender found as a member; its directory's change empties the table once
        for pid, handled in ((sender.pid + 1, False), (sender.pid, True)):
            port.trusted_len[:] = 0
            port.trusted[0, : len(address)] = address
            port.trusted[0, TRUSTED_IDS:] = np.frombuffer(struct.pack("=iI", pid, os.geteuid()), np.uint8)
            port.trusted_len[0] = len(address)
            sender.stdin.write("answer\n" if handled else "once\n")
            sender.stdin.flush()
            syncs = arm.syncs
            if handled:  # handled and answered inside: the call runs on to its deadline
                assert serve() == fw.SERVE_DEADLINE and arm.syncs == syncs + 1
                assert int(sender.stdout.readline()) > 0
            else:
                assert serve() == fw.SERVE_ADMIT and arm.syncs == syncs
                assert sender.stdout.readline().strip() == "0"
    finally:
        sender.stdin.close()
        sender.wait(10)
        bus.shutdown()


def test_a_step_due_beside_the_hosts_next_sync_waits_until_the_sync_was_read(channel: Path) -> None:
    """The arm shares the host's CPU above its priority: a step right before an expected SYNC would
    hold its answer, one right after it the host's reading of it. Such a step moves past the quiet
    window (by at most the window); any other deadline, or one while the host is silent, stays."""
    bus = UnixCanBus(str(channel))
    try:
        arm = VirtualArm(VirtualArmConfig(node_ids=NODES), bus)
        period, last = 1_000_000, 10_000_000_000
        expected = last + period
        for deadline in (expected - SYNC_QUIET_BEFORE_NS, expected, expected + SYNC_QUIET_AFTER_NS - 1):
            assert arm._clear_of_sync(deadline, last) == expected + SYNC_QUIET_AFTER_NS
        for deadline in (expected - SYNC_QUIET_BEFORE_NS - 1, expected + SYNC_QUIET_AFTER_NS, expected + period // 2):
            assert arm._clear_of_sync(deadline, last) == deadline
        assert arm._clear_of_sync(expected + 2 * period, last) == expected + 2 * period + SYNC_QUIET_AFTER_NS
        silent = last + (SYNC_EXPECTED_PERIODS + 1) * period
        assert arm._clear_of_sync(silent, last) == silent and arm._clear_of_sync(expected, 0) == expected
    finally:
        bus.shutdown()


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_descriptors_passed_with_a_datagram_never_land_in_the_arm(arm: Arm, channel: Path) -> None:
    """SCM_RIGHTS from a member (answered) or from a stranger (refused): the receive has room for
    the credentials only, so the kernel installs none of the passed descriptors in the arm."""
    host = _member(channel)
    stranger = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    passed = [os.open(os.devnull, os.O_RDONLY) for _ in range(4)]
    try:
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK  # the member is trusted: its next datagrams go compiled
        before = _open_fds()
        rights = [(socket.SOL_SOCKET, socket.SCM_RIGHTS, array.array("i", passed))]
        for i in range(1, 11):
            host._sock.sendmsg([SYNC], rights, 0, arm.bus.socket_path)  # type: ignore[union-attr]
            stranger.sendmsg([SYNC], rights, 0, arm.bus.socket_path)
            assert _wait(lambda i=i: arm.bus.foreign_dropped >= i and arm.arm.syncs > i)
        assert _open_fds() == before
    finally:
        for fd in passed:
            os.close(fd)
        stranger.close()
        host.shutdown()


def test_frames_left_as_messages_are_handled_before_any_newer_datagram(arm: Arm, channel: Path) -> None:
    """A datagram of CAN FD frames goes to Python as messages; the classic datagram behind it, a SYNC
    its last row, is handled after them and at once, and nothing stays queued."""
    host = _member(channel)
    try:
        host._send_datagram(SYNC, 1)
        assert _answered(host) >= FEEDBACK
        fd = pack([can.Message(arbitration_id=0x123, is_extended_id=False, is_fd=True, data=bytes(12))])
        host._sock.sendmsg([fd], [], 0, arm.bus.socket_path)  # type: ignore[union-attr]
        host._sock.sendmsg([raw_frame(0x123, b"\0") * 79 + SYNC], [], 0, arm.bus.socket_path)  # type: ignore[union-attr]
        assert _wait(lambda: arm.arm.syncs == 2)
        assert arm.bus.pending_frames == 0
    finally:
        host.shutdown()
