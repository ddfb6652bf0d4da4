"""Link supervision on its own: data age, stuck echoes, and heartbeats judged only while listening."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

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


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.booleans(), st.booleans(), st.integers(0, 12), st.booleans(), st.integers(0, 400), st.booleans()),
        min_size=1,
        max_size=60,
    )
)
def test_the_quiet_cycle_ends_as_end_cycle_would(steps: list[tuple[bool, bool, int, bool, int, bool]]) -> None:
    """``end_fresh_cycle`` (taken when it applies) and ``end_cycle`` alone give the same events."""
    both = [LinkSupervisor((1, 2), heartbeat_timeout_s=0.35) for _ in range(2)]
    t_ns = 0
    for fresh, heard, lag, stuck, step_ms, beat in steps:
        t_ns += step_ms * MS
        fresh_all, heard_all = [fresh, True], [heard or fresh, True]
        lags = [0 if fresh else lag, 0]
        got = []
        for k, sup in enumerate(both):
            sup.listen(t_ns)
            if beat:
                sup.heartbeat(1, t_ns)
            ended = sup.end_fresh_cycle(t_ns) if k == 1 and all(fresh_all) else None
            if ended is None:
                ended = sup.end_cycle(fresh_all, heard_all, lags, [stuck, False], t_ns)
            got.append(ended)
        assert got[0] == got[1]
