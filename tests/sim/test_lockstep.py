"""In-process lock-step: the host driver runs the virtual arm through CAN frames only."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest

from hilctl.control.model import TwoLinkModel
from hilctl.exceptions import DriverStateError
from hilctl_drivers.base import DriverState, DriveState, JointInfo
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.codec import FEEDBACK_TORQUE_NM_PER_LSB, VELOCITY_RAD_S_PER_LSB, Command
from hilctl_drivers.echo import MAX_ECHO_AGE
from hilctl_drivers.supervision import CommLoss, DriveFault, HeartbeatLost

RigFactory = Callable[..., Any]


def _gravity_plus_wave(model: TwoLinkModel, q: np.ndarray, t: float) -> np.ndarray:
    return model.G(q) + 3.0 * np.array([math.sin(2 * math.pi * t), math.cos(3 * math.pi * t)])


def test_stream_torque_2s_feedback_matches_mujoco_within_resolution(lockstep: RigFactory) -> None:
    rig = lockstep(q0_rad=(0.3, -0.2))
    drv, arm = rig.driver, rig.arm
    model = TwoLinkModel()
    drv.open()
    drv.enable()
    assert drv.state is DriverState.ACTIVE and arm.states == (DriveState.ENABLED,) * 2
    rig.truth_at_sync.clear()
    q_fb, q_true, qd_fb, qd_true, tau_fb, tau_true = [], [], [], [], [], []
    for k in range(2000):
        s = rig.read()
        truth = rig.truth_at_sync[-1]
        assert s.fresh.all() and s.events == [] and s.states == (DriveState.ENABLED,) * 2
        q_fb.append(s.q_rad), q_true.append(truth.q_rad)
        qd_fb.append(s.qdot_rad_s), qd_true.append(truth.qdot_rad_s)
        tau_fb.append(s.tau_nm), tau_true.append(truth.tau_applied_nm)
        drv.write(_gravity_plus_wave(model, s.q_rad, k * 1e-3))
    assert arm.arm.time_s == pytest.approx(2.0, abs=1e-9)  # enabling moves no simulated time
    q_true_a = np.array(q_true)
    assert np.ptp(q_true_a, axis=0).min() > 0.05  # the arm really moved
    assert np.abs(np.array(q_fb) - q_true_a).max() <= 0.5e-6 + 1e-12
    assert np.abs(np.array(qd_fb) - np.array(qd_true)).max() <= VELOCITY_RAD_S_PER_LSB / 2 + 1e-12
    # FEEDBACK k reports the torque applied from SYNC k on: the truth over the period after it
    tau_err = np.array(tau_fb[:-1]) - np.array(tau_true[1:])
    assert np.abs(tau_err).max() <= FEEDBACK_TORQUE_NM_PER_LSB / 2 + 1e-12
    assert not drv.decoder.rejected and not arm.decoder.rejected


def test_command_acts_one_period_after_write(lockstep: RigFactory) -> None:
    rig = lockstep()
    drv, arm = rig.driver, rig.arm
    drv.open()
    drv.enable()
    rig.read()
    drv.write(np.array([1.25, -2.5]))
    assert np.all(arm.truth().tau_applied_nm == 0.0)  # not yet latched
    rig.read()  # SYNC latches it; the arm steps with it
    assert arm.truth().tau_applied_nm == pytest.approx([1.25, -2.5])


def test_coalesced_commands_ride_with_the_sync_and_change_nothing(lockstep: RigFactory) -> None:
    """``coalesce_commands``: write() sends nothing, the next SYNC carries the COMMANDs ahead of it in
    one hand-over, and the arm sees exactly the run it sees with commands sent at write()."""
    plain, joined = lockstep(), lockstep(driver_options={"coalesce_commands": True})
    for rig in (plain, joined):
        rig.driver.open()
        rig.driver.enable()
    for k in range(300):
        tau = np.array([3.0 * math.sin(0.01 * k), -2.0 * math.cos(0.013 * k)])
        a, b = plain.read(), joined.read()
        assert np.array_equal(a.q_rad, b.q_rad) and np.array_equal(a.tau_nm, b.tau_nm) and a.fresh.all()
        assert plain.arm.truth().q_rad.tolist() == joined.arm.truth().q_rad.tolist()
        plain.driver.write(tau)
        joined.driver.write(tau)
    bus = joined.host_bus
    before = bus.sent
    joined.driver.sync()
    assert bus.sent == before + 3  # two COMMANDs and the SYNC
    joined.driver.collect()
    joined.driver.write(np.array([1.0, 1.0]))
    assert bus.sent == before + 3  # held for the next SYNC
    joined.driver.estop(1)
    assert bus.sent == before + 4  # the ESTOP alone: held torque never follows it


def test_torque_never_exceeds_limit(lockstep: RigFactory) -> None:
    rig = lockstep(drive={"torque_limit_nm": 10.0})
    drv, arm = rig.driver, rig.arm
    drv.open()
    drv.enable()
    for tau in ([1e3, -1e3], [np.inf, np.nan], [-55.0, 9.99]):
        rig.read()
        drv.write(np.array(tau))
        rig.read()
        assert np.all(np.abs(arm.truth().tau_applied_nm) <= 10.0)
    assert drv.counts.clamped_commands == 3
    # the drive's own limit holds against a host that does not clamp: a raw frame of 300 Nm
    rig.host_bus.send(
        can.Message(arbitration_id=0x201, data=Command(1, 300.0, True, False, 200).encode(), is_extended_id=False)
    )
    rig.read()
    assert abs(arm.truth().tau_applied_nm[0]) == pytest.approx(10.0)


def test_bad_frames_to_the_arm_are_counted_and_never_applied(lockstep: RigFactory) -> None:
    rig = lockstep()
    drv, arm = rig.driver, rig.arm
    drv.open()
    drv.enable()
    rig.read()
    drv.write(np.array([2.0, 2.0]))
    rig.read()
    seq = drv._cmds & 0xFF  # the last seq the host sent
    good = Command(1, 30.0, True, False, (seq + 1) & 0xFF).encode()
    bad = [
        (0x201, good[:7] + bytes([good[7] ^ 0xFF])),  # bad CRC
        (0x201, Command(1, 30.0, True, False, seq).encode()),  # stale seq (already used)
        (0x201, good[:5]),  # wrong length
        (0x20A, good),  # unknown id
    ]
    for fid, data in bad:
        rig.host_bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    rig.read()
    assert arm.truth().tau_applied_nm[0] == pytest.approx(2.0)
    assert {r.value: c for r, c in arm.decoder.rejected.items()} == {
        "bad_crc": 1,
        "stale_seq": 1,
        "wrong_length": 1,
        "unknown_id": 1,
    }


def test_lifecycle_guards(lockstep: RigFactory) -> None:
    drv = lockstep().driver
    with pytest.raises(DriverStateError):
        drv.write(np.zeros(2))
    drv.open()
    with pytest.raises(DriverStateError):
        drv.write(np.zeros(2))
    with pytest.raises(ValueError, match="needs 2 values"):
        drv.enable()
        drv.write(np.zeros(3))
    drv.close()
    drv.close()
    assert drv.state is DriverState.CLOSED


def test_host_stops_sending_watchdog_safe_hold_torque_off_then_recover(lockstep: RigFactory) -> None:
    rig = lockstep(
        q0_rad=(0.4, 0.1), drive={"watchdog_timeout_s": 0.02, "safe_hold_time_s": 0.2, "safe_hold_torque_cap_nm": 4.0}
    )
    drv, arm = rig.driver, rig.arm
    model = TwoLinkModel()
    drv.open()
    drv.enable()
    for _ in range(100):
        s = rig.read()
        drv.write(model.G(s.q_rad))
    t_last_cmd = arm.arm.time_s  # the last command arrives with the next SYNC, at this time
    trip_t = None
    faults: list[DriveFault] = []
    hold_tau = []
    for _ in range(400):  # host keeps reading (SYNC) but sends no command
        s = rig.read()
        faults += [e for e in s.events if isinstance(e, DriveFault)]
        if trip_t is None and DriveState.SAFE_HOLD in arm.states:
            trip_t = arm.arm.time_s
        if DriveState.SAFE_HOLD in arm.states:
            hold_tau.append(arm.truth().tau_applied_nm)
    assert trip_t is not None
    assert trip_t - t_last_cmd <= 0.02 + 1e-3 + 1e-9
    assert trip_t - t_last_cmd > 0.02
    assert {(f.node, f.name) for f in faults} == {(1, "watchdog"), (2, "watchdog")}
    assert np.abs(np.array(hold_tau)).max() <= 4.0 and np.abs(np.array(hold_tau)).max() > 0
    assert arm.states == (DriveState.TORQUE_OFF,) * 2 and s.states == (DriveState.TORQUE_OFF,) * 2
    assert np.all(arm.truth().tau_applied_nm == 0.0)
    # no auto-resume: commands alone do nothing
    for _ in range(5):
        drv.write(np.ones(2))
        rig.read()
    assert arm.states == (DriveState.TORQUE_OFF,) * 2
    # fault reset + enable recovers
    drv.disable()
    drv.enable()
    assert arm.states == (DriveState.ENABLED,) * 2
    rig.read()
    drv.write(np.array([1.0, 1.0]))
    rig.read()
    assert arm.truth().tau_applied_nm == pytest.approx([1.0, 1.0])


def test_silent_drive_detected_within_3_cycles(lockstep: RigFactory) -> None:
    rig = lockstep(faults={"silent": [{"node": 2, "start_s": 0.1}]})
    drv, _arm = rig.driver, rig.arm
    drv.open()
    drv.enable()
    first_missing = None
    loss: list[tuple[int, CommLoss]] = []
    hb_lost: list[HeartbeatLost] = []
    for k in range(600):
        s = rig.read()
        drv.write(np.zeros(2))
        if first_missing is None and not s.fresh[1]:
            first_missing = k
        assert s.fresh[0]
        loss += [(k, e) for e in s.events if isinstance(e, CommLoss)]
        hb_lost += [e for e in s.events if isinstance(e, HeartbeatLost)]
    assert first_missing is not None
    assert len(loss) == 1
    k, event = loss[0]
    assert event.node == 2 and event.missed_cycles == 3
    assert k - first_missing + 1 <= 3
    assert [e.node for e in hb_lost] == [2]


def test_estop_ends_in_torque_off(lockstep: RigFactory) -> None:
    rig = lockstep(drive={"safe_hold_time_s": 0.05})
    drv, arm = rig.driver, rig.arm
    drv.open()
    drv.enable()
    rig.read()
    drv.write(np.array([3.0, 3.0]))
    drv.estop(7)
    assert drv.state is DriverState.FAULT
    with pytest.raises(DriverStateError):
        drv.write(np.zeros(2))
    for _ in range(60):
        rig.read()
    assert arm.states == (DriveState.TORQUE_OFF,) * 2


def test_clamp_limit_is_on_the_codec_grid_so_rounding_never_exceeds_it(lockstep: RigFactory) -> None:
    rig = lockstep()
    joints = (JointInfo("a", 1, 0.015, -1, 1), JointInfo("b", 2, 0.015, -1, 1))
    drv = CanArmDriver(rig.host_bus, joints, clock_ns=rig.link.clock_ns)
    drv.open()
    drv.enable()
    drv.write(np.array([1.0, -1.0]))
    drv.read()
    rig.timer.wait()
    assert np.all(np.abs(rig.arm.truth().tau_applied_nm) <= 0.015)
    assert rig.arm.truth().tau_applied_nm == pytest.approx([0.01, -0.01])
    drv.close()


@pytest.mark.parametrize("last_echo", [1, 9])
def test_a_second_host_enables_a_drive_that_still_echoes_the_first_ones_seq(
    lockstep: RigFactory, last_echo: int
) -> None:
    rig = lockstep()
    first = rig.driver
    first.open()
    first.enable()
    while (first._cmds + 1) % (MAX_ECHO_AGE + 1) != last_echo:  # close() sends one more (disabling) command
        first.read()
        first.write(np.zeros(2))
    first.close()
    assert [d._echo for d in rig.arm.drives] == [last_echo] * 2
    second = CanArmDriver(rig.host_bus, rig.arm.config.joint_infos(), clock_ns=rig.link.clock_ns, enable_timeout_s=0.3)
    second.open()
    second.enable()  # the old echo names none of its commands: provisional, re-anchored when it moves
    s = second.read()
    assert s.fresh.all() and s.states == (DriveState.ENABLED,) * 2
    second.close()
