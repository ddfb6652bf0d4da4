"""Link supervision on its own: data age, stuck echoes, and heartbeats judged only while listening."""

from __future__ import annotations

from hilctl_drivers.supervision import CommLoss, CommRestored, HeartbeatLost, LateFeedback, LinkSupervisor, SeqGap

MS = 1_000_000


def _cycle(
    sup: LinkSupervisor, t_ns: int, *, fresh: bool = True, heard: bool = True, lag: int = 0, stuck: bool = False
) -> list[object]:
    sup.listen(t_ns)
    return list(sup.end_cycle([fresh], [heard], [lag], [stuck], t_ns))


def test_silent_heartbeat_is_lost_after_its_timeout() -> None:
    sup = LinkSupervisor((1,), heartbeat_timeout_s=0.35)
    sup.heartbeat(0, 0)
    lost = [t for t in range(0, 400 * MS, MS) if any(isinstance(e, HeartbeatLost) for e in _cycle(sup, t))]
    assert lost == [351 * MS]


def test_a_pause_of_the_host_itself_restarts_the_heartbeat_age() -> None:
    sup = LinkSupervisor((1,), heartbeat_timeout_s=0.35)
    sup.listen(0)  # open(): a heartbeat is drained ...
    sup.heartbeat(0, 0)
    # ... then the host does not read for 0.5 s (say, mlockall of its memory): no verdict on the drive
    assert _cycle(sup, 500 * MS) == []
    # but a drive that stays silent once the host listens again is lost 0.35 s later
    lost = [t for t in range(501 * MS, 900 * MS, MS) if any(isinstance(e, HeartbeatLost) for e in _cycle(sup, t))]
    assert lost == [851 * MS]


def test_late_data_is_lost_by_its_age_and_restored_when_fresh() -> None:
    sup = LinkSupervisor((1,), missing_limit=3, stale_limit=10)
    # answers keep coming, one SYNC late: old by one command, never stale; one late episode
    assert _cycle(sup, 0, fresh=False, lag=1) == [LateFeedback(1, 1, 0)]
    assert all(_cycle(sup, k * MS, fresh=False, lag=1) == [] for k in range(1, 50))
    events = [_cycle(sup, (50 + k) * MS, fresh=False, lag=k) for k in range(12)]
    assert [(k, e) for k, ev in enumerate(events) for e in ev] == [(10, CommLoss(1, 10, 60 * MS, late=True))]
    assert _cycle(sup, 70 * MS) == [CommRestored(1, 70 * MS)]


def test_a_stuck_echo_is_a_sequence_gap_once_it_lags_beyond_the_limit() -> None:
    sup = LinkSupervisor((1,), seq_lag_limit=2)
    events = [e for k in range(1, 6) for e in _cycle(sup, k * MS, fresh=False, lag=k, stuck=True)]
    assert events == [LateFeedback(1, 1, 1 * MS), SeqGap(1, 3, 3 * MS)]
