"""Feedback that comes late: matched to its SYNC by the seq echo, counted as alive, never as this cycle's.

The rig is the lock-step one, but once the drives are enabled the arm stops answering inside the
host's ``recv``: the test services it itself (``service``: handle what arrived, then one period of
physics), before the next SYNC (one cycle late) or between ``sync()`` and ``collect()``, so each
timing case is exact and repeatable.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from hilctl_drivers.base import JointSample
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.supervision import CommLoss, LateFeedback, SeqGap
from hilctl_sim.link import InProcessSimLink
from hilctl_sim.virtual_arm import VirtualArm, VirtualArmConfig


@dataclass
class ManualRig:
    link: InProcessSimLink
    driver: CanArmDriver

    @property
    def arm(self) -> VirtualArm:
        return self.link.arm

    def service(self) -> None:
        """The arm handles what has arrived (answering SYNCs), then steps one period."""
        self.arm.handle_frames()
        self.arm.advance()


@pytest.fixture
def rigs() -> Iterator[Callable[..., ManualRig]]:
    """``rigs(seq_lag_limit=...)``: an enabled arm that no longer answers inside the host's ``recv``."""
    made: list[ManualRig] = []

    def make(seq_lag_limit: int = 0) -> ManualRig:
        link = InProcessSimLink(VirtualArmConfig())
        driver = CanArmDriver(
            link.bus,
            link.arm.config.joint_infos(),
            clock_ns=link.clock_ns,
            missing_limit=3,
            stale_limit=10,
            seq_lag_limit=seq_lag_limit,
        )
        rig = ManualRig(link, driver)
        made.append(rig)
        driver.open()
        driver.enable()
        assert isinstance(link.bus, InProcessBus)
        link.bus.pump = None  # from here on the test decides when the arm answers
        return rig

    yield make
    for rig in made:
        rig.driver.close()
        rig.link.close()


@pytest.fixture
def manual(rigs: Callable[..., ManualRig]) -> ManualRig:
    return rigs()


def _events(samples: list[JointSample], kind: type) -> list:
    return [e for s in samples for e in s.events if isinstance(e, kind)]


def test_the_answer_with_the_current_echo_wins_over_a_late_one(manual: ManualRig) -> None:
    drv, _arm = manual.driver, manual.arm
    missed = drv.read()  # nobody answers this SYNC in time
    assert not missed.fresh.any()
    drv.write(np.array([1.0, -1.0]))
    # the arm catches up while the host waits: it answers the old SYNC, then this one
    drv.sync()
    manual.service()
    sample = drv.collect()
    assert sample.fresh.all()
    # the sample holds the second answer: it echoes the command just written, the first one an
    # older command (it was counted late, not taken as this SYNC's)
    assert [drv._cmds - e.echoed for e in drv._echoes] == [0, 0]
    assert drv.late_feedback == 2
    assert _events([missed, sample], SeqGap) == [] and _events([missed, sample], CommLoss) == []


def test_an_arm_that_answers_one_cycle_late_is_late_not_lost_and_its_data_follows(manual: ManualRig) -> None:
    drv, arm = manual.driver, manual.arm
    samples, truth = [], []
    for _k in range(40):
        samples.append(drv.read())
        drv.write(10.0 * np.ones(2))  # the arm moves: frozen data would show
        manual.service()  # answers after the host stopped waiting: the next read() drains it as late
        truth.append(arm.truth().q_rad)
    assert not any(s.fresh.any() for s in samples)
    assert drv.late_feedback >= 2 * 38
    # each sample holds the answer to the previous SYNC: the arm's state one service earlier
    q = np.array([s.q_rad for s in samples[2:]])
    q_prev = np.array(truth[:-2])  # state sampled at SYNC k-1 = after service k-2
    assert np.ptp(q[:, 0]) > 1e-3 and np.abs(q - q_prev).max() < 1e-5
    # alive (never silent) and old by one command only (below the stale limit): one late episode
    # per joint is all the supervision reports
    assert [(type(e), e.node) for s in samples for e in s.events] == [(LateFeedback, 1), (LateFeedback, 2)]


def test_a_silent_arm_is_lost_after_three_syncs(manual: ManualRig) -> None:
    drv = manual.driver
    samples = [drv.read() for _ in range(4)]
    lost = _events(samples, CommLoss)
    assert sorted(e.node for e in lost) == [1, 2]
    assert all(not e.late and e.missed_cycles == 3 for e in lost)
    assert [i for i, s in enumerate(samples) if s.events] == [2]


def test_a_burst_of_answers_twenty_syncs_late_never_looks_newer_than_it_is(manual: ManualRig) -> None:
    drv, _arm = manual.driver, manual.arm
    samples = []
    for _ in range(20):  # the arm is stalled: 20 SYNCs and commands queue up unanswered
        samples.append(drv.read())
        drv.write(np.zeros(2))
    manual.service()  # it wakes up and answers all 20 at once
    late = drv.late_feedback
    after = drv.read()  # drains the burst before its SYNC: none of it answers this SYNC
    assert drv.late_feedback == late + 2 * 20
    assert not after.fresh.any()
    # the newest answer echoes the command before the 20th SYNC: one command old, exactly
    assert [drv._cmds - e.echoed for e in drv._echoes] == [1, 1]
    lost = [e for s in [*samples, after] for e in s.events if isinstance(e, CommLoss)]
    assert sorted((e.node, e.late) for e in lost) == [(1, False), (2, False)]  # silent from the 3rd SYNC
