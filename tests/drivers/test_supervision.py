"""Heartbeat supervision judges only the time the host was listening."""

from __future__ import annotations

from hilctl.drivers.supervision import HeartbeatLost, LinkSupervisor

MS = 1_000_000


def _cycle(sup: LinkSupervisor, t_ns: int) -> list[object]:
    return list(sup.end_cycle([True], [True], [0], [0], 0, t_ns))


def test_silent_heartbeat_is_lost_after_its_timeout() -> None:
    sup = LinkSupervisor((1,), heartbeat_timeout_s=0.35)
    sup.heartbeat(0, 0)
    lost = [t for t in range(0, 400 * MS, MS) if any(isinstance(e, HeartbeatLost) for e in _cycle(sup, t))]
    assert lost == [351 * MS]


def test_a_pause_of_the_host_itself_restarts_the_heartbeat_age() -> None:
    sup = LinkSupervisor((1,), heartbeat_timeout_s=0.35)
    sup.heartbeat(0, 0)
    assert _cycle(sup, 0) == []
    # the host did not run for 0.5 s (say, mlockall of its memory): it cannot blame the drive ...
    assert _cycle(sup, 500 * MS) == []
    # ... but a drive that stays silent once the host listens again is lost 0.35 s later
    lost = [t for t in range(501 * MS, 900 * MS, MS)
            if any(isinstance(e, HeartbeatLost) for e in _cycle(sup, t))]
    assert lost == [851 * MS]
