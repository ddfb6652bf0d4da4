"""A real arm on socketcan: the same driver path as every other bus (skipped without HILCTL_HARDWARE=1)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from hilctl_drivers.base import DriveState, JointInfo
from hilctl_drivers.bus import open_bus
from hilctl_drivers.can_driver import CanArmDriver

pytestmark = pytest.mark.hardware


def test_real_arm_reports_and_holds_zero_torque() -> None:
    bus = open_bus("socketcan", os.environ.get("HILCTL_CAN_CHANNEL", "can0"))
    joints = tuple(JointInfo(f"joint{n}", n, 5.0, -np.pi, np.pi) for n in (1, 2))
    with CanArmDriver(bus, joints, feedback_timeout_s=0.005, own_bus=True) as drv:
        drv.enable()
        for _ in range(100):
            s = drv.read()
            assert s.fresh.all() and s.states == (DriveState.ENABLED,) * 2
            drv.write(np.zeros(2))
