"""The arm's raw datagram path on the kernel-socket bus against its per-frame path: same answers, same counts.

A datagram of classic frames lands in the firmware kernel's input rows as it is
(``UnixCanBus.recv_rows``) and the out rows leave as one datagram (``send_rows``). A twin arm that
gets the same frames as messages (the path frame faults and the lock-step bus take) must send the
very same frames and count the same rejections.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

import can
import numpy as np

from hilctl_drivers import codec
from hilctl_drivers.base import DriveState
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.unix_bus import UnixCanBus
from hilctl_sim.virtual_arm import VirtualArm, VirtualArmConfig

NODES = (1, 2)


def _cycle(seq: int, session: int) -> list[can.Message]:
    """A cycle as a host sends it, plus what the kernel leaves to Python: an extended id, a remote
    frame, a frame of another node, a COMMAND with a bad CRC."""
    frames = [codec.message(codec.Session(n, session, codec.SessionAction.CLAIM)) for n in NODES] if seq == 1 else []
    frames += codec.CommandEncoder(NODES).encode([1.5, -2.0], [True, True], [False, False], seq)
    bad = bytearray(frames[-1].data)
    bad[0] ^= 1
    frames += [
        codec.DataFrame(frames[-1].arbitration_id, bad),
        can.Message(arbitration_id=0x1ABCDEF, data=b"\x01", is_extended_id=True),
        can.Message(arbitration_id=0x080, is_remote_frame=True, dlc=1, is_extended_id=False),
        codec.DataFrame(codec.COMMAND_BASE + 5, bytes(8)),
        codec.sync_message(seq),
    ]
    return frames


def test_the_raw_path_sends_what_the_per_frame_path_sends(tmp_path: Path) -> None:
    channel = str(tmp_path / "can")
    host, arm_bus = UnixCanBus(channel), UnixCanBus(channel)
    twin_host, twin_bus = InProcessBus.pair()
    cfg = VirtualArmConfig(node_ids=NODES)
    raw, twin = VirtualArm(cfg, arm_bus), VirtualArm(cfg, twin_bus)
    try:
        for seq in range(1, 40):
            frames = _cycle(seq, 0x1234)
            host.send_batch(frames)
            n = arm_bus.recv_rows(raw._bank.rows_view, 1.0)
            assert n == len(frames)
            raw._raw_out = True
            raw._kernel(n, raw.arm.time_s, None)
            twin_host.send_batch(frames)
            twin.handle_frames()
            got = []
            while (m := host.recv(0.2 if not got else 0.0)) is not None:
                got.append((m.arbitration_id, bytes(m.data)))
            expected = [(m.arbitration_id, bytes(m.data)) for m in twin_host.recv_all()]
            assert got == expected and any(i == codec.FEEDBACK_BASE + 1 for i, _ in got)
            raw.advance()
            twin.advance()
            assert raw.arm.q.tolist() == twin.arm.q.tolist()
        assert raw.decoder.rejected == twin.decoder.rejected and raw.decoder.accepted == twin.decoder.accepted
        assert raw.decoder.rejected[codec.RejectReason.BAD_CRC] == 39
        assert raw.decoder.rejected[codec.RejectReason.UNKNOWN_ID] == 2 * 39  # the extended and the other node
        assert np.all(raw._bank.I == twin._bank.I)
        assert [d.state for d in raw.drives] == [DriveState.ENABLED] * 2
    finally:
        for bus in (host, arm_bus, twin_host, twin_bus):
            bus.shutdown()


def test_the_realtime_raw_loop_leaves_odd_rows_to_python_and_answers(tmp_path: Path) -> None:
    """A member's datagram with a SYNC, then an extended frame whose pad byte is set (no FD flag in a
    classic row): the arm's realtime loop counts the frame it does not know, answers the SYNC and runs on."""
    channel = str(tmp_path / "can")
    host, arm_bus = UnixCanBus(channel), UnixCanBus(channel)
    arm = VirtualArm(VirtualArmConfig(node_ids=NODES), arm_bus)
    stop, errors = threading.Event(), []
    loop = threading.Thread(target=lambda: _run(arm, stop, errors), daemon=True)
    loop.start()
    try:
        odd = struct.pack("=IBBBB8s", 0x1ABCDEF | 0x80000000, 1, 0x04, 0, 0, b"\x01")
        host._send_datagram(struct.pack("=IBBBB8s", codec.SYNC_ID, 1, 0, 0, 0, b"\x07") + odd, 2)
        answered, deadline = set(), time.monotonic() + 5.0
        while not {codec.FEEDBACK_BASE + n for n in NODES} <= answered and time.monotonic() < deadline:
            m = host.recv(0.1)
            if m is not None:
                answered.add(m.arbitration_id)
        assert {codec.FEEDBACK_BASE + n for n in NODES} <= answered
        assert loop.is_alive() and not errors
        assert arm.decoder.rejected[codec.RejectReason.UNKNOWN_ID] == 1
    finally:
        stop.set()
        loop.join(5.0)
        host.shutdown()
        arm_bus.shutdown()


def _run(arm: VirtualArm, stop: threading.Event, errors: list[BaseException]) -> None:
    try:
        arm.run_realtime(stop)
    except BaseException as e:  # the test asserts the loop never dies
        errors.append(e)
