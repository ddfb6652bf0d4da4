"""One contract for every link kind, wired as the daemon wires it (``open_link`` + ``link.driver``).

In-process always; the arm in its own process (on the unix bus and on Zenoh) is ``slow``; a real arm on SocketCAN runs
only with ``HILCTL_HARDWARE=1`` (the ``hardware`` marker, see ``conftest.py``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hilctl.config.loader import load_profile
from hilctl.config.profile import LOCKSTEP_OVERRIDES, Profile
from hilctl.daemon.deployment import supervision_of
from hilctl.exceptions import DriverStateError
from hilctl_drivers.base import ArmDriver, DriverState, DriveState, JointSample
from hilctl_drivers.link import ArmLink, LinkContext, open_link
from hilctl_drivers.timer import CycleTimer

SAFE = {DriveState.SAFE_HOLD, DriveState.TORQUE_OFF}
CHANNEL = os.environ.get("HILCTL_CAN_CHANNEL", "can0")
KINDS = [
    pytest.param(("sim-nominal", LOCKSTEP_OVERRIDES), id="sim-in-process"),
    pytest.param(("sim-nominal", ()), id="sim-own-process", marks=pytest.mark.slow),
    pytest.param(("sim-nominal", ("link.bus=zenoh",)), id="sim-own-process-zenoh", marks=pytest.mark.slow),
    pytest.param(("kinova-gen2", (f"link.bus.channel={CHANNEL}",)), id="can", marks=pytest.mark.hardware),
]


@dataclass
class Wired:
    profile: Profile
    link: ArmLink
    driver: ArmDriver
    timer: CycleTimer

    def cycle(self, tau: np.ndarray | None = None) -> JointSample:
        """One cycle as the loop runs it: SYNC and feedback, the command, the link's timer."""
        sample = self.driver.read()
        if tau is not None:
            self.driver.write(tau)
        self.timer.wait()
        return sample


@pytest.fixture(params=KINDS)
def wired(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Wired]:
    name, overrides = request.param
    profile = load_profile(name, overrides).profile
    link = open_link(profile, LinkContext(f"contract-{request.node.callspec.id}", tmp_path))
    driver = link.driver(supervision_of(profile))
    try:
        yield Wired(profile, link, driver, link.timer(profile.deployment.period_s))
    finally:
        driver.close()
        link.close()
        link.close()  # idempotent


def test_enable_stream_and_disable(wired: Wired) -> None:
    drv = wired.driver
    drv.open()
    with pytest.raises(DriverStateError):
        drv.write(np.zeros(2))  # not enabled yet
    drv.enable()
    assert drv.state is DriverState.ACTIVE
    # on simulated time every answer is this SYNC's; on a loaded machine a realtime answer may be
    # late, and a stall past the drive watchdog takes a drive to its safe hold: safe, not a failure
    ok = {DriveState.ENABLED} if wired.link.simulated else {DriveState.ENABLED, *SAFE}
    fresh_cycles = 0
    for _ in range(200):
        sample = wired.cycle(np.zeros(2))
        assert set(sample.states) <= ok
        assert np.all(np.isfinite(sample.q_rad))
        fresh_cycles += bool(sample.fresh.all())
    assert fresh_cycles == 200 if wired.link.simulated else fresh_cycles > 0
    assert drv.counts.commands == 200 and drv.counts.syncs == 200
    drv.close()
    assert drv.state is DriverState.CLOSED
    drv.close()  # idempotent


def test_torque_beyond_the_limit_is_clamped_on_the_wire(wired: Wired) -> None:
    drv = wired.driver
    drv.open()
    drv.enable()
    limit = min(j.torque_limit_nm for j in wired.profile.arm.joints)
    applied = [wired.cycle(np.array([1e6, 1e6])).tau_nm for _ in range(5)]
    assert drv.counts.clamped_commands == 5
    # the drives report what they apply: the clamped command (once latched), never more than tau_N
    assert np.abs(np.array(applied)).max() <= limit
    if wired.link.simulated:  # and exactly the clamped command, once latched
        assert np.abs(applied[-1]).max() == pytest.approx(limit, abs=0.01)
    wired.cycle(np.array([np.nan, -np.inf]))
    assert drv.counts.non_finite_commands == 2


def test_estop_ends_in_the_safe_state(wired: Wired) -> None:
    drv = wired.driver
    drv.open()
    drv.enable()
    wired.cycle(np.zeros(2))
    drv.estop(1)
    with pytest.raises(DriverStateError):
        drv.write(np.zeros(2))
    seen: tuple[DriveState, ...] = ()
    for _ in range(round(0.8 / wired.profile.deployment.period_s)):  # safe-hold lasts 0.5 s
        seen = wired.cycle().states
    assert set(seen) <= SAFE


def test_truth_when_the_link_knows_it(wired: Wired) -> None:
    drv = wired.driver
    drv.open()
    drv.enable()
    q = wired.cycle(np.zeros(2)).q_rad
    truth = wired.link.truth()
    if wired.link.simulated:
        assert truth is not None and np.abs(truth.q_rad - q).max() <= 0.5e-6 + 1e-12
    else:
        assert truth is None  # an arm on its own clock saves its truth to a file, paired by analyze
