"""One commander (issue 9 item 2, issue 19 item 2): a second commander is detected within 2 cycles,
in lock-step (the realtime case: ``test_latch.py``).

On the in-process link a frame sent through the arm's end of the bus is what a third party on the
wire shows the host; one sent through the host's end reaches the drives as if a second host with
the deployment's credentials sent it. Cycles are counted from the injection to the sample that
carries the event.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import can
import numpy as np
import pytest

from hilctl.checks import Check
from hilctl.config.profile import JointConfig, WatchdogsConfig
from hilctl.daemon.endings import hold_safe, ramp_down_and_disable
from hilctl.exit_codes import EXIT_FAULT, EXIT_UNSAFE
from hilctl.recorder.process import Recorder
from hilctl.watchdogs import Watchdogs
from hilctl_drivers.base import DriveState, JointSample
from hilctl_drivers.codec import Command, Estop, Session, SessionAction, Sync
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.supervision import CommandMismatch, ForeignCommand, ForeignEnable, ForeignFrame
from tests.sim.conftest import Rig, lockstep  # noqa: F401  (the fixture)

BOUND_CYCLES = 1  # measured: every case shows in the first sample after the injection (issue bound: 2)


def _msg(frame: Command | Estop | Sync | Session) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.encode(), is_extended_id=False)


def _running(lockstep: Callable[..., Rig], cycles: int = 5) -> Rig:  # noqa: F811
    rig = lockstep()
    rig.driver.open()
    rig.driver.enable()
    for _ in range(cycles):
        rig.read()
        rig.driver.write([0.0, 0.0])
    return rig


def _arm_end(rig: Rig) -> InProcessBus:
    peer = rig.host_bus._peer
    assert peer is not None
    return peer


def _cycles_until(rig: Rig, kind: type, limit: int = 10) -> tuple[int, JointSample]:
    for k in range(1, limit + 1):
        sample = rig.read()
        if any(isinstance(e, kind) for e in sample.events):
            return k, sample
        if rig.driver.state.value == "active":
            rig.driver.write([0.0, 0.0])
    raise AssertionError(f"no {kind.__name__} within {limit} cycles")


def _watchdogs() -> Watchdogs:
    joints = [
        JointConfig(
            name=f"j{i}",
            node_id=n,
            torque_limit_nm=40.0,
            position_min_rad=-3.0,
            position_max_rad=3.0,
            velocity_limit_rad_s=10.0,
        )
        for i, n in enumerate((1, 2))
    ]
    return Watchdogs(WatchdogsConfig(), joints, 1e-3)


def _verdict(wd: Watchdogs, sample: JointSample) -> int:
    z = np.zeros(2)
    v = wd.check(z, z, z, z, sample=sample)
    assert v.trip is not None and v.trip.check == "foreign_commander", v.trip
    return v.flags


@pytest.mark.parametrize(
    "frame",
    [Command(1, 300.0, True, False, 77), Estop(3), Sync(9), Session(2, 12345, SessionAction.RESET)],
    ids=["command", "estop", "sync", "session"],
)
def test_a_frame_on_the_wire_the_host_did_not_send(lockstep: Callable[..., Rig], frame: Any) -> None:  # noqa: F811
    rig = _running(lockstep)
    _arm_end(rig).send(_msg(frame))  # on the wire, from a third sender
    k, sample = _cycles_until(rig, ForeignFrame)
    assert k <= BOUND_CYCLES
    ev = next(e for e in sample.events if isinstance(e, ForeignFrame))
    assert ev.arbitration_id == frame.arbitration_id and ev.data_hex == frame.encode().hex()
    assert _verdict(_watchdogs(), sample) & Check.FOREIGN_COMMANDER


def test_a_latched_command_the_host_never_sent(lockstep: Callable[..., Rig]) -> None:  # noqa: F811
    rig = _running(lockstep)
    seq = rig.driver._cmds + 5  # a second host's seq, ahead of ours: the drive takes it
    rig.host_bus.send(_msg(Command(1, 40.0, True, False, seq & 0xFF)))
    k, sample = _cycles_until(rig, ForeignCommand)
    assert k <= BOUND_CYCLES
    assert _verdict(_watchdogs(), sample) & Check.FOREIGN_COMMANDER


def _reenable(rig: Rig, node: int, session: int) -> None:
    """A second commander that read the owner's session off the wire (the documented limit of a
    raw bus): reset, claim, then enable, latched by a SYNC."""
    rig.host_bus.send(_msg(Session(node, session, SessionAction.RESET)))
    rig.host_bus.send(_msg(Session(node, 99, SessionAction.CLAIM)))
    rig.host_bus.send(_msg(Command(node, 30.0, True, False, 200)))
    rig.host_bus.send(_msg(Sync(0)))
    rig.arm.handle_frames()


def test_an_echo_following_commander_is_detected_within_2_cycles(lockstep: Callable[..., Rig]) -> None:  # noqa: F811
    """It reads each FEEDBACK and sends the host's next seq first, with its own torque: the drive
    latches it and drops the host's as a repeat. Its echo is the host's own; the torque is not."""
    rig = _running(lockstep)
    cycles = 0
    while cycles < 10:
        cycles += 1
        rig.host_bus.send(_msg(Command(1, -40.0, True, False, (rig.driver._cmds + 1) & 0xFF)))
        rig.driver.write([0.0, 0.0])
        sample = rig.read()
        if any(isinstance(e, CommandMismatch) for e in sample.events):
            break
    assert cycles <= BOUND_CYCLES  # latched at this SYNC, reported by its FEEDBACK
    ev = next(e for e in sample.events if isinstance(e, CommandMismatch))
    assert (ev.node, ev.sent_nm) == (1, 0.0) and ev.applied_nm == pytest.approx(-40.0, abs=0.1)
    assert _verdict(_watchdogs(), sample) & Check.FOREIGN_COMMANDER


def test_the_owner_clears_the_latch_by_its_reset_handshake(lockstep: Callable[..., Rig]) -> None:  # noqa: F811
    rig = _running(lockstep)
    rig.driver.estop(1)
    rig.read()
    rig.driver.disable()  # the owner's stream goes on: DISABLED while still latched
    assert all(d.estop_latched for d in rig.arm.drives)
    rig.driver.enable()  # fault reset with the next seq, then enable
    assert all(d.state is DriveState.ENABLED and not d.estop_latched for d in rig.arm.drives)


class _Log:
    def __init__(self) -> None:
        self.events: list[tuple[str, dict[str, Any]]] = []

    def event(self, kind: str, **fields: Any) -> None:
        self.events.append((kind, fields))


def test_a_drive_re_enabled_after_the_estop_is_detected_and_ends_unsafe(lockstep: Callable[..., Rig]) -> None:  # noqa: F811
    rig = _running(lockstep)
    rig.driver.estop(1)
    for _ in range(3):
        rig.read()
    assert rig.arm.drives[0].state is DriveState.SAFE_HOLD
    # a second commander that read the session off the wire does get through (a raw bus's limit)
    _reenable(rig, 1, rig.arm.drives[0].session or 0)
    assert rig.arm.drives[0].state is DriveState.ENABLED
    k, _ = _cycles_until(rig, ForeignEnable)
    assert k <= BOUND_CYCLES


def test_hold_safe_reports_a_drive_re_enabled_during_the_listen(lockstep: Callable[..., Rig]) -> None:  # noqa: F811
    rig = _running(lockstep)
    log = _Log()
    attacked = False

    def wait() -> None:
        nonlocal attacked
        rig.timer.wait()
        if not attacked and rig.arm.drives[0].state is DriveState.SAFE_HOLD:
            attacked = True
            _reenable(rig, 1, rig.arm.drives[0].session or 0)

    timer = cast(Any, type("T", (), {"wait": staticmethod(wait), "period_s": rig.timer.period_s})())
    code = hold_safe(rig.driver, cast(Recorder, log), timer, 20, 1)
    assert attacked and code == EXIT_UNSAFE
    kind, fields = log.events[-1]
    assert kind == "state" and fields["state"] == "re-enabled after the safe state"
    assert fields["reenabled_drives"] == ["joint1"]


def test_hold_safe_without_an_attacker_stays_a_fault(lockstep: Callable[..., Rig]) -> None:  # noqa: F811
    rig = _running(lockstep)
    log = _Log()
    assert hold_safe(rig.driver, cast(Recorder, log), rig.timer, 20, 1) == EXIT_FAULT
    assert log.events[-1][1]["state"] == "safe"


def test_a_clean_end_that_cannot_disable_the_drives_estops_them(lockstep: Callable[..., Rig]) -> None:  # noqa: F811
    """A second commander keeps its enable latched ahead of the host's disables (a seq 60 ahead
    makes the host's stale): the clean end ESTOPs, and the latch holds against its next enables."""
    rig = _running(lockstep)
    log = _Log()

    def wait() -> None:
        rig.timer.wait()
        rig.host_bus.send(_msg(Command(1, 0.0, True, False, (rig.driver._cmds + 60) & 0xFF)))

    timer = cast(Any, type("T", (), {"wait": staticmethod(wait), "period_s": rig.timer.period_s})())
    code = ramp_down_and_disable(rig.driver, cast(Recorder, log), timer, rig.timer.period_s)
    assert code == EXIT_FAULT  # ESTOPped, then seen safe
    fault = next(f for k, f in log.events if k == "fault")
    assert fault["drive_states"][0] == "enabled" and "ESTOP" in fault["cause"]
    assert log.events[-1][0] == "state" and log.events[-1][1]["state"] == "safe"
    assert all(d.estop_latched and d.state is DriveState.SAFE_HOLD for d in rig.arm.drives)
    assert rig.arm.drives[0].refused_commands > 0  # its enables after the ESTOP: refused
