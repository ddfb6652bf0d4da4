"""The 5-bit seq echo unwrapped: never fresher than it is, reordered never foreign, no aliasing."""

from __future__ import annotations

import pytest

from hilctl_drivers.echo import ECHO_MASK, MAX_ECHO_AGE, REORDER_WINDOW, EchoTracker


def _follow(tracker: EchoTracker, answers: list[tuple[int, int]]) -> list[int]:
    """(command the drive echoes, commands sent) -> lag the tracker reports, per answer."""
    return [cmds - tracker.answer(echoed & ECHO_MASK, cmds) for echoed, cmds in answers]


def test_in_step_answers_are_current() -> None:
    t = EchoTracker()
    assert _follow(t, [(k, k) for k in range(40)]) == [0] * 40
    assert t.certain and not t.foreign and not t.reordered


def test_a_stuck_echo_ages_past_the_wrap_and_its_count_turns_uncertain_when_it_moves() -> None:
    t = EchoTracker()
    lags = _follow(t, [(10, 10)] + [(10, 10 + k) for k in range(1, 41)] + [(51, 51), (52, 52)])
    assert lags[1:41] == list(range(1, 41))  # 16 and 32 commands on it is not taken for current
    # moving again after 41 commands: its bits cannot tell 9 from 41: as old as it can be, uncertain
    assert t.stuck is False and lags[-2:] == [32, 32] and not t.certain
    assert list(t.candidates(52, t.echoed & ECHO_MASK)) == [52, 20]
    t.anchor(52)  # the driver proved it (the applied torque matched command 52 alone)
    assert t.certain and _follow(t, [(53, 53)]) == [0]


def test_an_unchanged_echo_never_reanchors() -> None:
    t = EchoTracker()
    _follow(t, [(k, k) for k in range(5)])
    # 16 commands lost, then the same old echo twice (a hold-safe with no commands, say)
    lags = _follow(t, [(4, 4 + k) for k in range(1, 17)] + [(4, 20), (4, 20)])
    assert lags[-3:] == [16, 16, 16]


def test_a_drive_echoing_an_earlier_host_is_reanchored_when_its_echo_first_moves() -> None:
    t = EchoTracker()
    # the drive still echoes 9 (an earlier host's command); the next answers echo our 1, 2, 3
    lags = _follow(t, [(9, 0), (1, 2), (2, 2), (3, 3)])
    assert lags == [0, 1, 0, 0]


def test_a_burst_of_late_answers_is_as_old_as_it_is() -> None:
    t = EchoTracker()
    _follow(t, [(k, k) for k in range(5)])
    # 20 SYNCs went unanswered; then their answers arrive at once, while the host is at command 24
    lags = _follow(t, [(k, 24) for k in range(4, 24)])
    assert lags == list(range(20, 0, -1)) and t.certain


@pytest.mark.parametrize("late", [32, 64, 96])
def test_answers_a_multiple_of_the_echo_period_late_are_never_fresh(late: int) -> None:
    """A link that delays by 32, 64 or 96 cycles: the bits match the newest command every time,
    and no number of on-time matches makes the data fresh (the old rule re-anchored after two)."""
    t = EchoTracker()
    _follow(t, [(k, k) for k in range(5)])
    # ``late`` SYNCs unanswered (the delay starts), then one answer per SYNC, each ``late`` old
    lags = _follow(t, [(k, k + late) for k in range(5, 5 + 200)])
    assert 0 not in lags and not t.certain
    assert all(lag >= MAX_ECHO_AGE for lag in lags)


def test_reordered_answers_are_reordered_never_foreign() -> None:
    t = EchoTracker()
    _follow(t, [(k, k) for k in range(10)])
    # the answer to 11 overtakes the one to 10; a late 8 comes after the newest
    out = []
    for echoed, cmds in [(11, 11), (10, 11), (8, 11), (12, 12)]:
        count = t.answer(echoed & ECHO_MASK, cmds)
        out.append((count, t.reordered, t.foreign))
    assert out == [(11, False, False), (10, True, False), (8, True, False), (12, False, False)]
    assert t.echoed == 12 and t.certain


def test_an_echo_past_the_newest_command_is_foreign() -> None:
    t = EchoTracker()
    _follow(t, [(k, k) for k in range(10)])
    ahead = ECHO_MASK - REORDER_WINDOW  # the farthest seq ahead that cannot be a reordered one
    t.answer((9 + ahead) & ECHO_MASK, 10)
    assert t.foreign and not t.reordered
    assert t.echoed == 9  # never a command that was not sent


def test_a_drive_from_before_this_host_is_anchored_on_its_first_answer() -> None:
    t = EchoTracker()
    # it echoes 4 from an earlier host and then takes none of our commands: held, a gap
    lags = _follow(t, [(4, 0), (4, 1), (4, 2), (4, 3)])
    assert lags == [0, 1, 2, 3] and t.stuck
