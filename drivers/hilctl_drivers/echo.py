"""Which command a joint's 5-bit seq echo names, unwrapped against the host's command count.

FEEDBACK carries no SYNC counter, only the low 5 bits of the seq of the command the drive
latched at the SYNC it answers. Frames keep their order on every bus here, so the host can follow
the echo per joint:

- unchanged: it names the same command as before. Commands sent meanwhile make it *held*; held
  twice in a row is a drive that does not get its commands (once can be timing: no command went
  out between two SYNCs). It never passes for fresh when the count wraps past it (every 32).
- moving forward: by as little as its low bits allow, so an answer that comes late (a burst after
  a stall) never looks newer than it is.
- moving back (by at most ``REORDER_WINDOW``): an answer older than one already seen, overtaken on
  the way: ``reordered``; it changes nothing (its data is older than what the host has).
- moving past the newest command sent: ``foreign`` (a second commander's seq latched by the drive).
- the first answer names the newest command with its low bits; one that names none of ours yet (a
  drive that still echoes an earlier host) is provisional until its echo first moves.

When the echo moves while 32 or more commands went by since the one it named, its bits cannot
tell how far it moved: the count is then ``uncertain`` (the least advance is kept, so the data
looks as old as it can be, never fresher) and the answer is never fresh. Bits alone never restore
it: an answer 32 or 64 commands late has the same bits as a current one. The driver restores it
with ``anchor()`` when the torque the drive reports applying matches the torque sent with exactly
one of the candidate commands (``candidates()``): the data then proves its own age. The same
check keeps an answer whose bits read as ahead of the newest command (or whose torque does not
match) from being called foreign when its torque is one the host sent with those bits.
"""

from __future__ import annotations

from hilctl_drivers.codec import SEQ_ECHO_MASK

ECHO_MASK = SEQ_ECHO_MASK
#: data ages (in commands) the echo tells apart: 0..31
MAX_ECHO_AGE = ECHO_MASK
#: an echo this many commands behind the newest one seen (or fewer) is a reordered answer
REORDER_WINDOW = 15
#: how far back a lost count is searched for the command an answer names (``candidates``)
MAX_CANDIDATE_AGE = 255


class EchoTracker:
    """One joint's echo; ``answer()`` for each FEEDBACK, in arrival order."""

    def __init__(self) -> None:
        self.echoed = 0  # the command count the newest answer echoes
        self.stuck = False  # held twice or more
        self.certain = True  # ``echoed`` is the command the drive latched, not only its least advance
        self.foreign = False  # the last answer's echo named a command past the newest one sent
        self.reordered = False  # the last answer was older than one already seen
        self._raw: int | None = None
        self._held = 0
        self._cmds_at_answer = 0
        self._provisional = False  # the first answer named none of our commands

    def answer(self, echo: int, cmds: int) -> int:
        """Account an answer echoing ``echo`` when ``cmds`` commands have been sent; return the
        command count it echoes (for a reordered answer: the older command it names)."""
        raw = self._raw
        self.foreign = self.reordered = False
        if raw is None or (self._provisional and echo != raw):
            newest = cmds - ((cmds - echo) & ECHO_MASK)
            self._provisional = raw is None and newest < 0
            self.echoed, self._held, self.certain = max(newest, 0), 0, True
        elif echo == raw:
            self._held += 1 if cmds > self._cmds_at_answer else 0
        else:
            step = (echo - raw) & ECHO_MASK
            if self.echoed + step > cmds:
                back = ECHO_MASK + 1 - step
                if back <= REORDER_WINDOW:
                    self.reordered = True
                    return self.echoed - back
                self.foreign = True  # the drive latched a seq past the newest one sent
                return self.echoed + step
            if cmds - self.echoed > MAX_ECHO_AGE:
                self.certain = False  # it may have moved 32 more (or 64, ...) than its bits say
            self.echoed += step
            self._held = 0
        self._raw, self.stuck, self._cmds_at_answer = echo, self._held >= 2, cmds
        return self.echoed

    @staticmethod
    def candidates(cmds: int, echo: int) -> range:
        """The commands (up to ``MAX_CANDIDATE_AGE`` back, newest first) whose seq has these low bits."""
        newest = cmds - ((cmds - echo) & ECHO_MASK)
        return range(newest, max(newest - MAX_CANDIDATE_AGE, 1) - 1, -(ECHO_MASK + 1))

    def anchor(self, count: int) -> None:
        """The last answer is proved to name command ``count``: the count is certain again."""
        self.echoed, self.certain = count, True
