"""A lock-step rig: a virtual arm and a host driver on one in-process ``virtual`` bus."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import can
import pytest

from hilctl.drivers.can_driver import CanArmDriver
from hilctl.sim.truth import ArmTruth
from hilctl.sim.virtual_arm import VirtualArm, VirtualArmConfig

_channels = itertools.count()


@dataclass
class Rig:
    arm: VirtualArm
    driver: CanArmDriver
    host_bus: can.BusABC
    arm_bus: can.BusABC
    truth_at_sync: list[ArmTruth] = field(default_factory=list)


@pytest.fixture
def lockstep() -> Iterator[Callable[..., Rig]]:
    """``lockstep(**config)`` builds a rig; every bus and driver is closed after the test."""
    rigs: list[Rig] = []

    def make(**cfg: Any) -> Rig:
        channel = f"lockstep-{next(_channels)}"
        arm_bus = can.Bus(interface="virtual", channel=channel)
        host_bus = can.Bus(interface="virtual", channel=channel)
        arm = VirtualArm(VirtualArmConfig(**cfg), arm_bus)
        rig: Rig

        def after_sync() -> None:
            rig.truth_at_sync.append(arm.truth())  # the state the drives sample at this SYNC
            arm.service()

        driver = CanArmDriver(host_bus, arm.config.joint_infos(), after_sync=after_sync, clock_ns=arm.time_ns)
        rig = Rig(arm, driver, host_bus, arm_bus)
        rigs.append(rig)
        return rig

    yield make
    for r in rigs:
        r.driver.close()
        r.arm.close()
        r.host_bus.shutdown()
        r.arm_bus.shutdown()
