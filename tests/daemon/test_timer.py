"""LoopTimer deadline arithmetic on an injected clock (no wall-clock asserts), LockstepTimer, and
the best-effort realtime helpers that run beside the timer."""

from __future__ import annotations

import gc
import os
import sys
from pathlib import Path

import pytest

from hilctl.config.profile import RealtimeConfig
from hilctl_drivers.realtime import SIDE_PRIORITY, gc_frozen, realtime_section, set_sched_fifo, set_timer_slack
from hilctl_drivers.timer import LockstepTimer, LoopTimer


class FakeClock:
    """A monotonic ns clock that moves only when the timer sleeps or spins, or a test jumps it."""

    def __init__(self, start_ns: int = 1_000_000_000, spin_step_ns: int = 1_000) -> None:
        self.now = start_ns
        self.spin_step_ns = spin_step_ns
        self.sleeps: list[float] = []

    def clock_ns(self) -> int:
        self.now += self.spin_step_ns  # every read costs a little, like a real spin
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += int(s * 1e9)


def make(period_s: float = 0.001, spin_s: float = 200e-6) -> tuple[LoopTimer, FakeClock]:
    fc = FakeClock()
    return LoopTimer(period_s, spin_s=spin_s, clock_ns=fc.clock_ns, sleep=fc.sleep), fc


def test_deadlines_stay_on_the_grid_over_many_cycles() -> None:
    timer, fc = make(period_s=1 / 3000)  # a period that is not a whole number of ns
    timer.start()
    start = timer.start_ns
    assert start is not None
    for k in range(1, 10_001):
        late = timer.wait()
        assert 0 <= late < 5e-6  # woke within a few spin steps of the deadline
        assert timer.next_deadline_ns == start + (k + 1) * timer.period_ns
        assert fc.now >= start + k * timer.period_ns
    assert timer.cycle == timer.waits == 10_000
    assert timer.overruns == 0 and timer.missed == 0
    assert timer.t_ns == 10_000 * timer.period_ns


def test_sleep_stops_short_of_the_deadline_by_the_spin_time() -> None:
    timer, fc = make(period_s=0.001, spin_s=200e-6)
    timer.start()
    timer.wait()
    assert fc.sleeps and fc.sleeps[0] == pytest.approx(800e-6, abs=5e-6)


def test_overrun_is_counted_and_lateness_measured() -> None:
    timer, fc = make(period_s=0.001)
    timer.start()
    timer.wait()
    fc.now += 1_300_000  # the cycle's work took 1.3 ms: past the next deadline by ~0.3 ms
    late = timer.wait()
    assert late == pytest.approx(0.3e-3 + timer._min_block_s, abs=5e-6)  # it blocked before it went on
    assert timer.overruns == 1 and timer.overruns_in_a_row == 1 and timer.missed == 0
    fc.now += 1_300_000
    timer.wait()
    assert timer.overruns_in_a_row == 2
    timer.wait()  # on time again
    assert timer.overruns == 2 and timer.overruns_in_a_row == 0


def test_falling_whole_periods_behind_skips_deadlines_without_drift() -> None:
    timer, fc = make(period_s=0.001)
    timer.start()
    start = timer.start_ns
    assert start is not None
    timer.wait()
    fc.now += 3_500_000  # stalled 3.5 ms
    timer.wait()
    assert timer.missed == 2  # woke 2.5 ms after deadline 2: grid cycles 2 and 3 are skipped
    assert timer.cycle == 4 and timer.waits == 2
    assert timer.next_deadline_ns == start + 5 * timer.period_ns
    timer.wait()
    assert timer.overruns_in_a_row == 0
    assert timer.next_deadline_ns == start + 6 * timer.period_ns


def test_wait_before_start_starts_the_timer() -> None:
    timer, _ = make()
    assert not timer.started
    timer.wait()
    assert timer.started and timer.cycle == 1


def test_lockstep_advances_simulated_time_without_sleeping() -> None:
    timer = LockstepTimer(0.001)
    timer.start()
    for _ in range(20_000):
        assert timer.wait() == 0.0
    assert timer.cycle == 20_000 and timer.t_s == pytest.approx(20.0)
    assert timer.overruns == 0 and timer.busy_s() == 0.0


@pytest.mark.parametrize("period", [0.0, -1.0])
def test_bad_period_is_rejected(period: float) -> None:
    with pytest.raises(ValueError, match="period_s"):
        LockstepTimer(period)


def test_spin_longer_than_period_is_rejected() -> None:
    with pytest.raises(ValueError, match="spin_s"):
        LoopTimer(0.001, spin_s=0.002)


def test_gc_is_frozen_inside_and_restored_after() -> None:
    assert gc.isenabled()
    with gc_frozen():
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_realtime_section_warns_instead_of_failing_and_restores_the_process() -> None:
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    cfg = RealtimeConfig(sched_fifo=True, priority=10, mlockall=True, cpu_affinity=(0,))
    with realtime_section(cfg) as warnings:
        assert all(isinstance(w, str) and w for w in warnings)  # refused settings are reported
        assert not gc.isenabled()
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    assert gc.isenabled()


def test_unknown_cpu_is_a_warning() -> None:
    with realtime_section(RealtimeConfig(cpu_affinity=(1023,))) as warnings:
        assert any("affinity" in w for w in warnings)


def test_sched_fifo_priority_is_range_checked() -> None:
    with pytest.raises(ValueError, match="1..99"):
        set_sched_fifo(0)


def test_sched_fifo_puts_the_loop_thread_above_the_process_s_other_threads() -> None:
    """Linux schedules threads: the loop's thread runs FIFO at the profile's priority; another thread
    of the process (the status publisher, a Zenoh runtime thread) shares its GIL, so it runs FIFO at
    the lowest priority (never preempted by the machine's other work while holding the GIL); both
    are as before afterwards."""
    import threading

    ready, release, tid = threading.Event(), threading.Event(), []

    def other_thread() -> None:
        tid.append(threading.get_native_id())
        ready.set()
        release.wait(5.0)

    t = threading.Thread(target=other_thread, daemon=True)
    t.start()
    ready.wait(5.0)
    try:
        before = (os.sched_getscheduler(0), os.sched_getscheduler(tid[0]))
        with realtime_section(RealtimeConfig(sched_fifo=True, priority=10, mlockall=False)) as warnings:
            if warnings:
                pytest.skip(f"SCHED_FIFO refused here: {warnings}")
            assert os.sched_getscheduler(0) == os.sched_getscheduler(tid[0]) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 10
            assert os.sched_getparam(tid[0]).sched_priority == SIDE_PRIORITY
        assert (os.sched_getscheduler(0), os.sched_getscheduler(tid[0])) == before
    finally:
        release.set()
        t.join()


def test_fifo_is_refused_while_rt_throttling_is_off(tmp_path: Path) -> None:
    """With sched_rt_runtime_us = -1 a FIFO thread could take a core for good: the guard says so."""
    from hilctl_drivers.realtime import rt_throttling_off

    knob = tmp_path / "sched_rt_runtime_us"
    knob.write_text("-1\n")
    assert rt_throttling_off(knob)
    knob.write_text("950000\n")
    assert not rt_throttling_off(knob)
    assert not rt_throttling_off()  # this host keeps it on (never changed by the project)


def test_a_late_wait_still_blocks_once() -> None:
    """A FIFO loop that overruns every cycle still gives the CPU up every cycle (``min_block_s``)."""
    timer, fc = make(period_s=0.001)
    timer.start()
    for _ in range(50):
        fc.now += 1_500_000  # every cycle's work takes longer than a period
        n = len(fc.sleeps)
        timer.wait()
        assert len(fc.sleeps) == n + 1 and fc.sleeps[-1] > 0
    assert timer.overruns == 50


def test_the_spin_margin_follows_how_late_sleeps_wake() -> None:
    """Sleeps that wake on time leave no spin; sleeps that wake 60 us late teach a margin near 60 us."""
    on_time, _ = make(period_s=0.001, spin_s=200e-6)
    on_time.start()
    for _ in range(3000):
        on_time.wait()
    assert on_time.spin_margin_s < 5e-6

    class LateSleep(FakeClock):
        def sleep(self, s: float) -> None:
            super().sleep(s)
            self.now += 60_000

    late_fc = LateSleep()
    late = LoopTimer(0.001, spin_s=200e-6, clock_ns=late_fc.clock_ns, sleep=late_fc.sleep)
    late.start()
    for _ in range(3000):
        late.wait()
    assert 50e-6 < late.spin_margin_s < 75e-6
    assert late.lateness_s < 10e-6  # the spin absorbs what the sleep overshoots


def _slack_ns() -> int:
    """The calling thread's timer slack (prctl PR_GET_TIMERSLACK)."""
    import ctypes

    return int(ctypes.CDLL(None).prctl(30, 0, 0, 0, 0))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux timer slack")
def test_timer_slack_is_set_inherited_and_restored() -> None:
    """The loop thread's sleeps (the bus's receive polls) get the profile's slack; threads it starts
    inherit it; leaving the section restores the thread's own."""
    import threading

    before = _slack_ns()
    seen: list[int] = []
    with realtime_section(RealtimeConfig(timer_slack_ns=1000)) as warnings:
        assert warnings == []
        assert _slack_ns() == 1000
        t = threading.Thread(target=lambda: seen.append(_slack_ns()))
        t.start()
        t.join()
    assert seen == [1000] and _slack_ns() == before
    with realtime_section(RealtimeConfig(timer_slack_ns=None)):
        assert _slack_ns() == before
    with pytest.raises(ValueError, match=">= 1 ns"):
        set_timer_slack(0)
