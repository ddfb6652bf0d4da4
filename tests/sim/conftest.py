"""A lock-step rig built as the daemon builds it: the in-process sim link, its timer and a ``CanArmDriver``."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

from hilctl_drivers.base import JointSample
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.timer import CycleTimer
from hilctl_sim.link import InProcessSimLink
from hilctl_sim.truth import ArmTruth
from hilctl_sim.virtual_arm import VirtualArm, VirtualArmConfig


@dataclass
class Rig:
    link: InProcessSimLink
    driver: CanArmDriver
    timer: CycleTimer
    truth_at_sync: list[ArmTruth] = field(default_factory=list)

    @property
    def arm(self) -> VirtualArm:
        return self.link.arm

    @property
    def host_bus(self) -> InProcessBus:
        assert isinstance(self.link.bus, InProcessBus)
        return self.link.bus

    def read(self) -> JointSample:
        """One lock-step cycle's bus part: SYNC and feedback, the truth the drives sampled, then one period."""
        sample = self.driver.read()
        self.truth_at_sync.append(self.arm.truth())
        self.timer.wait()
        return sample


@pytest.fixture
def lockstep() -> Iterator[Callable[..., Rig]]:
    """``lockstep(**config)`` builds a rig; every link and driver is closed after the test."""
    rigs: list[Rig] = []

    def make(driver_options: dict[str, Any] | None = None, **cfg: Any) -> Rig:
        link = InProcessSimLink(VirtualArmConfig(**cfg))
        driver = CanArmDriver(link.bus, link.arm.config.joint_infos(), clock_ns=link.clock_ns, **(driver_options or {}))
        rig = Rig(link, driver, link.timer(link.arm.config.period_s))
        rigs.append(rig)
        return rig

    yield make
    for r in rigs:
        r.driver.close()
        r.link.close()
