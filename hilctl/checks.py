"""Names and bits of the host watchdog checks, shared by the daemon, the recorder and the analysis.

A cycle record's ``watchdog_flags`` has a check's bit set when that check fired in that cycle
(policy warn, clamp or trip); ``analyze`` counts cycles per check by these names.
"""

from __future__ import annotations

import enum


class Check(enum.IntFlag):
    """One bit per host-side watchdog check."""

    TORQUE_BOUND = 1 << 0
    TORQUE_SLEW = 1 << 1
    JOINT_LIMIT = 1 << 2
    VELOCITY_LIMIT = 1 << 3
    TRACKING_ERROR = 1 << 4
    LINK_LOSS = 1 << 5
    OVERRUN = 1 << 6
    NON_FINITE = 1 << 7
    DRIVE_FAULT = 1 << 8
    FOREIGN_COMMANDER = 1 << 9

    @property
    def key(self) -> str:
        """The snake_case name used in profiles and in ``analyze`` output."""
        assert self.name is not None
        return self.name.lower()


ALL_CHECKS: tuple[Check, ...] = tuple(Check)
