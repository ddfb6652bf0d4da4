"""No silent sensor limits: a position past the 24-bit field's 8.39 rad is carried whole, or flagged.

Protocol 2's FEEDBACK saturated at +-8.388607 rad, and the controller ran on a stuck position.
Protocol 3's field wraps, the host unwraps it anchored on the drive's POSITION frame, and a
drive whose encoder reads beyond its range sends EMCY 0x7300 and faults (a drive fault at the host).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from hilctl.config.profile import JointConfig, WatchdogsConfig
from hilctl.watchdogs import Watchdogs
from hilctl_drivers.base import DriveState
from hilctl_drivers.codec import POSITION_WINDOW_RAD, EmcyCode
from hilctl_drivers.supervision import DriveFault
from hilctl_sim.drive import SENSOR_FAULT_BIT

RigFactory = Callable[..., Any]


def _spin(rig: Any, cycles: int, torque_nm: float = 39.0) -> tuple[list[Any], list[Any]]:
    """Joint 1 driven round and round (gravity and all): its position runs on past several windows."""
    drv = rig.driver
    drv.open()
    drv.enable()
    rig.truth_at_sync.clear()
    samples = []
    for _ in range(cycles):
        s = rig.read()
        samples.append(s)
        if drv.state.value == "active":
            drv.write([torque_nm, 0.0])
    return samples, list(rig.truth_at_sync)


def test_a_multi_turn_position_is_reported_whole_from_the_start_and_through_every_wrap(
    lockstep: RigFactory,
) -> None:
    rig = lockstep(q0_rad=(-20.0, 0.5))  # starts beyond one window: only the POSITION frame can say so
    samples, truths = _spin(rig, 2500)  # to about 30 rad/s: a velocity the frames still carry
    q = np.array([s.q_rad for s in samples])
    q_true = np.array([t.q_rad for t in truths])
    assert q[0, 0] == -20.0  # anchored before the first fresh sample
    assert q_true[-1, 0] > -20.0 + 2 * POSITION_WINDOW_RAD  # it crossed at least two wraps
    assert np.abs(q - q_true).max() <= 0.5e-6 + 1e-9
    assert all(s.fresh.all() and s.events == [] for s in samples)


def test_a_position_beyond_the_encoder_range_is_a_drive_fault_0x7300(lockstep: RigFactory) -> None:
    rig = lockstep(q0_rad=(7.0, 0.5), drive={"encoder_range_rad": 8.5})
    samples, truths = _spin(rig, 3000)
    faults = [e for s in samples for e in s.events if isinstance(e, DriveFault)]
    assert [(e.node, e.code, e.name) for e in faults] == [(1, EmcyCode.SENSOR, "sensor")]
    drive = rig.arm.drives[0]
    assert drive.state is DriveState.FAULT and drive.fault_bits & SENSOR_FAULT_BIT and drive.estop_latched
    assert drive.tau_applied_nm == 0.0
    k = next(i for i, s in enumerate(samples) if any(isinstance(e, DriveFault) for e in s.events))
    # the FEEDBACK of the first SYNC beyond says FAULT; its EMCY is in the next sample's events
    assert samples[k - 1].states[0] is DriveState.FAULT
    assert truths[k - 1].q_rad[0] > 8.5 >= truths[k - 2].q_rad[0]
    # never a silently saturated reading: up to the fault the host read the truth
    q = np.array([s.q_rad[0] for s in samples[: k - 1]])
    assert np.abs(q - np.array([t.q_rad[0] for t in truths[: k - 1]])).max() <= 0.5e-6 + 1e-9
    # the host's watchdogs treat it as a drive fault
    joints = [
        JointConfig(
            name=f"j{i}",
            node_id=n,
            torque_limit_nm=40.0,
            position_min_rad=-30.0,
            position_max_rad=30.0,
            velocity_limit_rad_s=50.0,
        )
        for i, n in enumerate((1, 2))
    ]
    wd = Watchdogs(WatchdogsConfig(), joints, 1e-3)
    z = np.zeros(2)
    verdict = wd.check(z, z, z, z, sample=samples[k])
    assert verdict.trip is not None and verdict.trip.check == "drive_fault"
