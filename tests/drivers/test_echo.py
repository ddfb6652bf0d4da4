"""The 5-bit seq echo unwrapped: never fresher than it is, never stuck for good."""

from __future__ import annotations

import pytest

from hilctl_drivers.echo import ECHO_MASK, MAX_ECHO_AGE, EchoTracker


def _follow(tracker: EchoTracker, answers: list[tuple[int, int, bool]]) -> list[int]:
    """(command the drive echoes, commands sent, on time) -> lag the tracker reports, per answer."""
    return [cmds - tracker.answer(echoed & ECHO_MASK, cmds, on_time) for echoed, cmds, on_time in answers]


def test_in_step_answers_are_current() -> None:
    assert _follow(EchoTracker(), [(k, k, True) for k in range(40)]) == [0] * 40


def test_a_stuck_echo_ages_past_the_wrap_and_recovers_when_it_moves() -> None:
    t = EchoTracker()
    lags = _follow(t, [(10, 10, True)] + [(10, 10 + k, True) for k in range(1, 41)] + [(51, 51, True), (52, 52, True)])
    assert lags[1:41] == list(range(1, 41))  # 16 and 32 commands on it is not taken for current
    # moving again: by the least advance first (32 behind), re-anchored by the second on-time match
    assert t.stuck is False and lags[-2:] == [32, 0]


def test_an_unchanged_echo_never_reanchors() -> None:
    t = EchoTracker()
    _follow(t, [(k, k, True) for k in range(5)])
    # 16 commands lost, then the same old echo twice on time (a hold-safe with no commands, say)
    lags = _follow(t, [(4, 4 + k, True) for k in range(1, 17)] + [(4, 20, True), (4, 20, True)])
    assert lags[-3:] == [16, 16, 16]


def test_a_drive_echoing_an_earlier_host_is_reanchored_when_its_echo_first_moves() -> None:
    t = EchoTracker()
    # the drive still echoes 9 (an earlier host's command); our first answer is lost, the next
    # ones echo our commands 1, 2, 3
    lags = _follow(t, [(9, 0, True), (1, 2, False), (2, 2, True), (3, 3, True)])
    assert lags == [0, 1, 0, 0]


def test_a_burst_of_late_answers_is_as_old_as_it_is() -> None:
    t = EchoTracker()
    _follow(t, [(k, k, True) for k in range(5)])
    # 20 SYNCs went unanswered; then their answers arrive at once, while the host is at command 24
    lags = _follow(t, [(k, 24, True) for k in range(4, 24)])
    assert lags == list(range(20, 0, -1))


def test_after_thirty_two_lost_answers_two_on_time_ones_reanchor() -> None:
    t = EchoTracker()
    _follow(t, [(k, k, True) for k in range(5)])
    # feedback lost for 36 cycles (commands still arrive); the least advance lands 32 behind ...
    lags = _follow(t, [(k, k, True) for k in range(41, 46)])
    assert lags == [32, 0, 0, 0, 0]  # ... until a second answer in a row matches the last command on time


def test_late_matches_do_not_reanchor() -> None:
    t = EchoTracker()
    _follow(t, [(k, k, True) for k in range(5)])
    lags = _follow(t, [(k, k, False) for k in range(41, 46)])
    assert lags == [32] * 5


@pytest.mark.parametrize("late", [16, 32])
def test_an_answer_16_or_32_commands_late_is_never_fresh(late: int) -> None:
    """Protocol 1's 4-bit echo aliased at exactly 16; with 5 bits neither 16 nor 32 passes for 0."""
    t = EchoTracker()
    _follow(t, [(k, k, True) for k in range(5)])
    # the drive stops taking commands at 4: its echo is held while the host goes on
    lags = _follow(t, [(4, 4 + k, True) for k in range(1, late + 1)])
    assert lags[-1] == late and t.stuck
    if late > MAX_ECHO_AGE:
        return  # a steady 32 behind is indistinguishable: comm loss (at most 31) has tripped by then
    # a burst of answers each exactly ``late`` commands late: as old as it is, never 0
    t2 = EchoTracker()
    _follow(t2, [(k, k, True) for k in range(5)])
    lags2 = _follow(t2, [(k, k + late, True) for k in range(5, 5 + late)])
    assert 0 not in lags2


def test_a_drive_from_before_this_host_is_anchored_on_its_first_answer() -> None:
    t = EchoTracker()
    # it echoes 4 from an earlier host and then takes none of our commands: held, a gap
    lags = _follow(t, [(4, 0, True), (4, 1, True), (4, 2, True), (4, 3, True)])
    assert lags == [0, 1, 2, 3] and t.stuck
