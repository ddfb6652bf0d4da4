"""The host driver's row path against its message path, on the lock-step in-process link.

``CanArmDriver`` takes SocketCAN rows on a bus that offers them (``send_rows``/``recv_rows``): a twin
driver told to use messages (``rows=False``) on a twin link, fed the very same scenario (torques,
skipped commands, SYNCs without a collect, frames of every kind from the arm's side, link faults),
must give the same samples, events and counters, and the arm must see the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hilctl_drivers import codec
from hilctl_drivers.base import DriveState, JointSample
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.codec import Feedback, RejectReason
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.supervision import ForeignFrame
from hilctl_drivers.unix_bus import CLASSIC_FRAME, pack, unpack_classic
from hilctl_sim import firmware as fw
from hilctl_sim.link import InProcessSimLink
from hilctl_sim.virtual_arm import VirtualArmConfig


def _frames(kind: str, sample: JointSample, cmds: int) -> list[can.Message]:
    """What the arm's side of the bus sends the host beside the arm's own answers."""
    fb = Feedback(1, DriveState.ENABLED, cmds & codec.SEQ_ECHO_MASK, float(sample.q_rad[0]), 0.0, 0.0).encode()
    if kind == "bad_crc":
        return [codec.DataFrame(codec.FEEDBACK_BASE + 1, fb[:7] + bytes([fb[7] ^ 0x5A]))]
    if kind == "short_feedback":
        return [codec.DataFrame(codec.FEEDBACK_BASE + 2, fb[:5])]
    if kind == "again":  # a second answer of node 1 (this cycle's echo, or one behind)
        return [codec.DataFrame(codec.FEEDBACK_BASE + 1, fb)]
    if kind == "foreign_command":
        return codec.CommandEncoder((1,)).encode([1.0], [True], [False], cmds + 3)
    if kind == "foreign_sync":
        return [codec.sync_message(7)]
    if kind == "emcy":
        return [codec.message(codec.Emcy(2, 0x2310, 1, DriveState.FAULT, 2, 5))]
    if kind == "status":
        return [codec.message(codec.Status(1, 0, 1, 30, 31, 47.5))]
    if kind == "extended":
        return [can.Message(arbitration_id=0x181, data=fb, is_extended_id=True)]
    if kind == "remote":
        return [can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8, is_extended_id=False)]
    if kind == "unknown":
        return [codec.DataFrame(0x555, b"\x01\x02")]
    if kind == "fd":
        return [can.Message(arbitration_id=0x182, data=bytes(12), is_fd=True, is_extended_id=False)]
    if kind == "error_feedback":  # an error frame with a FEEDBACK id and valid bytes
        return [can.Message(arbitration_id=0x181, data=fb, is_error_frame=True, is_extended_id=False)]
    if kind == "wide_standard":  # standard-flagged, bit 11 set: no row holds its id
        return [codec.DataFrame(0x800 | (codec.FEEDBACK_BASE + 1), fb)]
    if kind == "dlc_not_length":
        return [can.Message(arbitration_id=0x181, data=fb[:5], dlc=8, is_extended_id=False)]
    raise AssertionError(kind)


KINDS = (
    "bad_crc",
    "short_feedback",
    "again",
    "foreign_command",
    "foreign_sync",
    "emcy",
    "status",
    "extended",
    "remote",
    "unknown",
    "fd",
    "error_feedback",
    "wide_standard",
    "dlc_not_length",
)


@dataclass
class Twin:
    link: InProcessSimLink
    driver: CanArmDriver

    @property
    def arm_bus(self) -> InProcessBus:
        return self.link._arm_bus


def _twin(rows: bool, faults: dict[str, Any]) -> Twin:
    link = InProcessSimLink(VirtualArmConfig(faults=faults, seed=3))
    driver = CanArmDriver(
        link.bus, link.arm.config.joint_infos(), clock_ns=link.clock_ns, coalesce_commands=True, rows=rows
    )
    assert driver._rows is rows
    return Twin(link, driver)


def _seen(s: JointSample) -> tuple[Any, ...]:
    return (
        s.t_ns,
        s.seq,
        s.q_rad.tolist(),
        s.qdot_rad_s.tolist(),
        s.tau_nm.tolist(),
        s.fresh.tolist(),
        None if s.heard is None else s.heard.tolist(),
        s.states,
        [repr(e) for e in s.events],
    )


def _finish(t: Twin) -> tuple[Any, ...]:
    arm = t.link.arm
    return (
        t.driver.counters(),
        dict(t.driver.decoder.rejected),
        t.driver.decoder.accepted,
        dict(arm.decoder.rejected),
        arm.decoder.accepted,
        np.delete(arm._bank.I, fw.I_SESSION, axis=1).tolist(),  # the session value is drawn per enable()
        arm.arm.q.tolist(),
    )


step = st.one_of(
    st.tuples(st.just("cycle"), st.floats(-30, 30), st.floats(-30, 30)),
    st.tuples(st.just("skip_write"), st.just(0.0), st.just(0.0)),
    st.tuples(st.just("sync_twice"), st.just(0.0), st.just(0.0)),
    st.tuples(st.sampled_from(KINDS), st.just(0.0), st.just(0.0)),
)
FAULTS = (
    {},
    {"frames": [{"action": "delay", "direction": "tx", "frame": "feedback", "rate": 0.3, "delay_s": 0.0025}]},
    {"frames": [{"action": "drop", "direction": "rx", "frame": "command", "rate": 0.2}]},
    {"frames": [{"action": "delay", "direction": "rx", "frame": "sync", "rate": 0.3, "delay_s": 0.002}]},
    {"silent": [{"node": 2, "start_s": 0.01, "duration_s": 0.01}], "drive_faults": [{"node": 1, "at_s": 0.02}]},
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(step, min_size=5, max_size=60), faults=st.sampled_from(FAULTS))
def test_rows_and_messages_give_the_same_run(steps: list[tuple[str, float, float]], faults: dict[str, Any]) -> None:
    twins = [_twin(True, faults), _twin(False, faults)]
    try:
        for t in twins:
            t.driver.open()
            t.driver.enable()
        last = [t.driver.read() for t in twins]
        for kind, a, b in steps:
            seen = []
            for i, t in enumerate(twins):
                drv = t.driver
                if kind in KINDS:
                    t.arm_bus.send_batch(_frames(kind, last[i], drv._cmds))
                    continue
                if kind == "sync_twice":
                    drv.sync()
                drv.sync()
                sample = drv.collect()
                seen.append(_seen(sample))
                last[i] = sample.copy()
                if kind != "skip_write":
                    drv.write([a, b])
                t.link.timer(1e-3).wait()
            assert not seen or seen[0] == seen[1]
        assert _finish(twins[0]) == _finish(twins[1])
    finally:
        for t in twins:
            t.driver.close()
            t.link.close()


def test_the_row_path_puts_the_same_bytes_on_the_wire() -> None:
    """What the arm's end receives, frame by frame, is what the message path sends."""
    got = []
    for rows in (True, False):
        host, arm = InProcessBus.pair()
        drv = CanArmDriver(host, VirtualArmConfig().joint_infos(), coalesce_commands=True, rows=rows)
        drv._open()
        for k in range(40):
            drv._send_commands([0.37 * k - 5.0, 12.5 - k], [k % 3 != 0, True])
            drv._sync()
            drv._collecting = False
        drv._estop(9)
        got.append(pack(arm.recv_all()))
        host.shutdown()
        arm.shutdown()
    assert got[0] == got[1] and len(got[0]) == 16 * (40 * 3 + 1)


def test_bad_rows_are_counted_and_rejected(lockstep: Any) -> None:
    rig = lockstep(driver_options={"coalesce_commands": True})
    drv = rig.driver
    drv.open()
    drv.enable()
    good = rig.read()
    assert good.fresh.all()
    fb = Feedback(1, DriveState.ENABLED, drv._cmds & codec.SEQ_ECHO_MASK, 3.0, 1.0, 1.0).encode()
    rows = bytearray(
        pack(
            [
                codec.DataFrame(codec.FEEDBACK_BASE + 1, fb[:7] + bytes([fb[7] ^ 1])),  # bad CRC
                codec.DataFrame(codec.FEEDBACK_BASE + 2, fb[:6]),  # wrong length
                codec.DataFrame(codec.FEEDBACK_BASE + 1, bytes([fb[0] | 0x07]) + fb[1:]),  # state 7: CRC fails first
            ]
        )
    )
    rows += bytes(16)  # a row of id 0: an unknown id
    rig.link._arm_bus.send_rows(rows, 4)
    before = dict(drv.decoder.rejected)
    sample = rig.read()
    assert sample.fresh.all() and sample.q_rad[0] != pytest.approx(3.0)  # nothing of them applied
    added = {r: n - before.get(r, 0) for r, n in drv.decoder.rejected.items() if n != before.get(r, 0)}
    assert added == {RejectReason.BAD_CRC: 2, RejectReason.WRONG_LENGTH: 1, RejectReason.UNKNOWN_ID: 1}
    with pytest.raises(ValueError, match="not 2 frames"):
        rig.link._arm_bus.send_rows(rows, 2)


def test_a_foreign_row_is_reported(lockstep: Any) -> None:
    rig = lockstep(driver_options={"coalesce_commands": True})
    drv = rig.driver
    drv.open()
    drv.enable()
    rig.read()
    command = codec.CommandEncoder((2,)).encode([4.0], [True], [False], 99)
    rig.link._arm_bus.send_rows(pack([*command, codec.sync_message(3)]), 2)
    sample = rig.read()
    foreign = [e for e in sample.events if isinstance(e, ForeignFrame)]
    assert [(e.node, e.arbitration_id) for e in foreign] == [(2, codec.COMMAND_BASE + 2), (0, codec.SYNC_ID)]
    assert foreign[0].data_hex == bytes(command[0].data).hex()


def test_the_in_process_bus_keeps_order_across_rows_and_messages() -> None:
    host, arm = InProcessBus.pair()
    msgs = [codec.DataFrame(0x100 + k, bytes([k])) for k in range(6)]
    host.send(msgs[0])
    host.send_rows(pack(msgs[1:3]), 2)
    fd = can.Message(arbitration_id=0x7, data=bytes(16), is_fd=True, is_extended_id=False)
    host.send(fd)
    host.send_batch(msgs[3:])
    buf = memoryview(bytearray(16 * 2))
    assert arm.recv_rows(buf, 0.0) == 2  # as many as the buffer holds
    assert bytes(buf) == pack(msgs[:2])
    assert arm.recv_rows(buf, 0.0) == 1 and bytes(buf[:16]) == pack(msgs[2:3])  # stops before the FD frame
    assert arm.recv_rows(buf, 0.0) == 0 and arm.pending_frames
    assert arm.recv() is fd
    assert [(m.arbitration_id, bytes(m.data)) for m in arm.recv_all()] == [
        (0x103, b"\x03"),
        (0x104, b"\x04"),
        (0x105, b"\x05"),
    ]
    host.send_rows(pack(msgs), 6)
    assert [m.arbitration_id for m in iter(lambda: arm.recv(0.0), None)] == [m.arbitration_id for m in msgs]
    host.shutdown()
    arm.shutdown()


def test_the_pump_skips_an_idle_arm_only_when_nothing_can_be_due() -> None:
    """A quiet arm is pumped only when it was sent something; one whose frame faults hold frames back
    is pumped on every empty receive (a delayed frame falls due without a new one)."""
    quiet = InProcessSimLink(VirtualArmConfig())
    held = InProcessSimLink(
        VirtualArmConfig(faults={"frames": [{"action": "delay", "frame": "sync", "delay_s": 0.002}]})
    )
    try:
        assert not quiet.bus.pump_idle and held.bus.pump_idle
        calls: list[str] = []
        quiet.bus.pump = lambda: calls.append("pumped")
        assert quiet.bus.recv(0.0) is None and not calls
        quiet.bus.send(codec.sync_message(1))
        assert quiet.bus.recv(0.0) is None and calls == ["pumped"]
    finally:
        quiet.close()
        held.close()


def _answers_with_a_long_length_byte(t: Twin) -> None:
    """The arm's answers as one block, node 2's FEEDBACK with a length byte of 9 (it leaves the hot
    path but still decodes as a FEEDBACK), node 1's answer again behind it."""
    host, answer = t.driver._bus, t.driver._bus.pump
    assert isinstance(host, InProcessBus) and answer is not None

    def pump() -> None:
        answer()
        rows = []
        while host._inbox:
            item = host._inbox.popleft()
            items = [item] if type(item) is not bytes else unpack_classic(item, "", 0.0)
            rows += [[m.arbitration_id, len(m.data), bytes(m.data).ljust(8, b"\0")] for m in items]
        rows += [list(r) for r in rows if r[0] == codec.FEEDBACK_BASE + 1]
        for r in rows:
            if r[0] == codec.FEEDBACK_BASE + 2:
                r[1] = 9
        host._inbox.append(b"".join(CLASSIC_FRAME.pack(*r) for r in rows))

    host.pump = pump


def test_collect_stops_when_a_feedback_off_the_hot_path_makes_every_joint_fresh() -> None:
    """Rows behind the cycle's last fresh answer wait for the next drain on both paths (a second
    answer then counts late in both), whichever way that answer was decoded."""
    twins = [_twin(True, {}), _twin(False, {})]
    try:
        for t in twins:
            t.driver.open()
            t.driver.enable()
            t.driver.read()
            _answers_with_a_long_length_byte(t)
        seen: list[list[tuple[Any, ...]]] = [[], []]
        for _ in range(4):
            for i, t in enumerate(twins):
                t.driver.sync()
                seen[i].append(_seen(t.driver.collect()))
                t.driver.write([1.0, -1.0])
                t.link.timer(1e-3).wait()
        assert seen[0] == seen[1]
        assert twins[0].driver.counters()["late_feedback"] > 0
        assert _finish(twins[0]) == _finish(twins[1])
    finally:
        for t in twins:
            t.driver.close()
            t.link.close()
