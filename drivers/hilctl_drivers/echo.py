"""Which command a joint's 5-bit seq echo names, unwrapped against the host's command count.

FEEDBACK carries no SYNC counter, only the low 5 bits (protocol 2; 4 in protocol 1) of the seq
of the command the drive latched at the SYNC it answers. Frames keep their order, so the host
can follow the echo per joint:

- unchanged: it names the same command as before. Commands sent meanwhile make it *held*; held
  twice in a row is a drive that does not get its commands (once can be timing: no command went
  out between two SYNCs). It never passes for fresh when the count wraps past it (every 32).
- moving: it advances by as little as its low bits allow, so an answer that comes late (a burst
  after a stall) never looks newer than it is.
- the first answer names the newest command with its low bits; one that names none of ours yet (a
  drive that still echoes an earlier host) is provisional until its echo first moves.
- after 32 or more answers or commands went missing, the least advance can fall a multiple of 32
  behind for good; two on-time answers in consecutive cycles whose echo moved to the last
  command's low bits re-anchor it (a burst of late answers never has two: their bits differ by
  one from frame to frame, and an unchanged echo never counts).
Ages of 32 commands or more cannot be told from 5 bits; supervision trips on staleness before
(``stale_feedback_cycles`` is at most 31), so an answer 16 or 32 commands late never passes for fresh.

An echo that moves past the newest command sent names a command the host never sent: ``foreign``
says so for that answer (a second commander's seq latched by the drive).
"""

from __future__ import annotations

from hilctl_drivers.codec import SEQ_ECHO_MASK

ECHO_MASK = SEQ_ECHO_MASK
#: data ages (in commands) the echo tells apart: 0..31
MAX_ECHO_AGE = ECHO_MASK


class EchoTracker:
    """One joint's echo; ``answer()`` for each FEEDBACK, in arrival order."""

    def __init__(self) -> None:
        self.echoed = 0  # the command count the newest answer echoes
        self.stuck = False  # held twice or more
        self._raw: int | None = None
        self._held = 0
        self._cmds_at_answer = 0
        self._wrapped = 0  # consecutive on-time moving answers matching the last command, 16+ behind
        self._provisional = False  # the first answer named none of our commands
        self.foreign = False  # the last answer's echo named a command past the newest one sent

    def answer(self, echo: int, cmds: int, on_time: bool) -> int:
        """Account an answer echoing ``echo`` when ``cmds`` commands have been sent (``on_time``: it
        came while the host waited for this SYNC's); return the command count it echoes."""
        moved = self._raw is not None and echo != self._raw
        newest = cmds - ((cmds - echo) & ECHO_MASK)
        if on_time and moved and echo == cmds & ECHO_MASK and cmds - self.echoed > MAX_ECHO_AGE:
            self._wrapped = self._wrapped + 1 if cmds == self._cmds_at_answer + 1 else 1
        else:
            self._wrapped = 0
        if self._raw is None or (self._provisional and moved) or self._wrapped >= 2:
            self._provisional = self._raw is None and newest < 0
            echoed, held, self._wrapped = max(newest, 0), 0, 0
        elif not moved:
            echoed = self.echoed
            held = self._held + (1 if cmds > self._cmds_at_answer else 0)
        else:
            echoed, held = self.echoed + ((echo - self._raw) & ECHO_MASK), 0
        self.foreign = echoed > cmds
        self.echoed = max(newest, 0) if self.foreign else echoed  # never a command not sent yet
        self._raw, self._held, self.stuck, self._cmds_at_answer = echo, held, held >= 2, cmds
        return self.echoed
