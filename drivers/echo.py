"""Which command a joint's 4-bit seq echo names, unwrapped against the host's command count.

FEEDBACK carries no SYNC counter, only the low 4 bits of the seq of the command the drive latched
at the SYNC it answers. Frames keep their order, so the host can follow the echo per joint:

- unchanged: it names the same command as before. Commands sent meanwhile make it *held*; held
  twice in a row is a drive that does not get its commands (once can be timing: no command went
  out between two SYNCs). It never passes for fresh when the count wraps past it (every 16).
- moving: it advances by as little as its low bits allow, so an answer that comes late (a burst
  after a stall) never looks newer than it is.
- the first answer, and one that moves again after being held: the newest command with those low
  bits (the drive gets commands again).
- after 16 or more answers went missing the least advance can fall a multiple of 16 behind for
  good; two on-time answers in a row whose low bits match the last command re-anchor it (a burst
  of late answers never has two such: their bits differ by one from frame to frame).
Ages of 16 commands or more cannot be told from 4 bits; supervision trips on staleness before.
"""

from __future__ import annotations

ECHO_MASK = 0x0F
#: data ages (in commands) the echo tells apart: 0..15
MAX_ECHO_AGE = ECHO_MASK


class EchoTracker:
    """One joint's echo; ``answer()`` for each FEEDBACK, in arrival order."""

    def __init__(self) -> None:
        self.echoed = 0  # the command count the newest answer echoes
        self.stuck = False  # held twice or more
        self._raw: int | None = None
        self._held = 0
        self._cmds_at_answer = 0
        self._wrapped = 0  # on-time answers in a row matching the last command while 16+ behind

    def answer(self, echo: int, cmds: int, on_time: bool) -> int:
        """Account an answer echoing ``echo`` when ``cmds`` commands have been sent (``on_time``: it
        came while the host waited for this SYNC's); return the command count it echoes."""
        sent = cmds > self._cmds_at_answer
        wrapped = on_time and echo == cmds & ECHO_MASK and cmds - self.echoed >= ECHO_MASK + 1
        self._wrapped = self._wrapped + 1 if wrapped else 0
        if self._raw is None or (self.stuck and echo != self._raw) or self._wrapped >= 2:
            echoed, held = cmds - ((cmds - echo) & ECHO_MASK), 0
        elif echo == self._raw:
            echoed, held = self.echoed, self._held + (1 if sent else 0)
        else:
            echoed, held = self.echoed + ((echo - self._raw) & ECHO_MASK), 0
        # never a command not sent yet, never back (a drive from before this host echoes anything)
        self.echoed = min(max(echoed, self.echoed), cmds)
        self._raw, self._held, self.stuck, self._cmds_at_answer = echo, held, held >= 2, cmds
        return self.echoed
