"""Host watchdog checks by name: one module per check (or family) registers the check and its options.

A check's module calls ``register(CheckKind(...))`` at import with its key (the profile's field
under ``watchdogs`` and ``analyze``'s name), its bit in a cycle record's ``watchdog_flags``, its
options model (a ``policy`` and the check's own fields: its profile section), where it runs
(``order``) and ``build``, which turns the options and the arm into an evaluator once, at start.
``hilctl.watchdogs.Watchdogs`` composes the evaluators of every check whose policy is not ``off``
into one lean per-cycle pass; the profile's ``watchdogs`` section (``section_model``), ``validate``
(each kind's ``lint``) and ``analyze`` all read this table; nothing else lists the checks.

Evaluators come in three shapes (``hilctl.checks.base``): a ``GuardCheck`` explains a cycle whose
inputs are not finite (that cycle always sends zero), an ``ArmCheck`` judges the whole arm once a
cycle (link events, drive states, overruns) and a ``JointCheck`` judges one joint's torque in a
chain, where a clamp hands the next check the limited torque. A joint check declares the bounds it
is quiet within, so a cycle in which nothing fires costs one test for all the checks together.

The built-in modules are in ``BUILTIN``; another package adds a check through the
``hilctl.check`` entry-point group (``name = "package.module"``), with a bit from ``FREE_BITS``.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from typing import Any

from pydantic import create_model

from hilctl.checks.base import (
    ArmCheck,
    ArmFacts,
    CheckKind,
    CheckOptions,
    Fire,
    FlagPolicy,
    GuardCheck,
    JointCheck,
    Policy,
    WatchdogsFields,
)
from hilctl.kinds import KindTable

__all__ = [
    "ArmCheck",
    "ArmFacts",
    "Check",
    "CheckKind",
    "CheckOptions",
    "Fire",
    "FlagPolicy",
    "GuardCheck",
    "JointCheck",
    "Policy",
    "WatchdogsFields",
    "get",
    "kinds",
    "register",
    "section_model",
]

ENTRY_POINT_GROUP = "hilctl.check"

BUILTIN = (
    "hilctl.checks.non_finite",
    "hilctl.checks.link",
    "hilctl.checks.overrun",
    "hilctl.checks.tracking_error",
    "hilctl.checks.torque_slew",
    "hilctl.checks.joint_limit",
    "hilctl.checks.velocity_limit",
    "hilctl.checks.torque_bound",
)


class Check(enum.IntFlag):
    """The built-in checks' bits in ``watchdog_flags``: a log format, so a bit never moves."""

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


FREE_BITS = tuple(1 << b for b in range(10, 32))
"""Bits a check of another package may take (``watchdog_flags`` is 32 bits wide)."""


def _unknown(message: str) -> Exception:
    return ValueError(message)


class _Table(KindTable[CheckKind[Any]]):
    def register(self, entry: CheckKind[Any]) -> CheckKind[Any]:
        if entry.bit not in (*Check, *FREE_BITS):
            raise ValueError(f"check {entry.key!r}: bit {entry.bit:#x} is not one bit of the 32 of watchdog_flags")
        clash = next((k for k in self._entries.values() if k.bit == entry.bit and k.key != entry.key), None)
        if clash is not None:
            raise ValueError(f"check {entry.key!r}: bit {entry.bit:#x} is check {clash.key!r}'s")
        return super().register(entry)


_TABLE = _Table("watchdog check", BUILTIN, ENTRY_POINT_GROUP, lambda entry: entry.key, _unknown)


def register(entry: CheckKind[Any]) -> CheckKind[Any]:
    """Add a check (at import of its module); a second check of the same key or bit is refused."""
    return _TABLE.register(entry)


def kinds() -> Mapping[str, CheckKind[Any]]:
    """Every registered check in the order of their bits (events, summaries and the profile's
    section list them so; ``Watchdogs`` evaluates them by ``order``)."""
    return {k.key: k for k in sorted(_TABLE.entries().values(), key=lambda k: k.bit)}


def get(key: str) -> CheckKind[Any]:
    """The registered check ``key``; ``ValueError`` naming the known ones."""
    return _TABLE.get(key)


def section_model() -> type[WatchdogsFields]:
    """The profile's ``watchdogs`` section: one field per registered check, named by its key."""
    fields: dict[str, Any] = {k.key: (k.options, k.options()) for k in kinds().values()}
    model: type[WatchdogsFields] = create_model(
        "WatchdogsConfig",
        __base__=WatchdogsFields,
        __doc__="One entry per registered check (``hilctl.checks``), field name = the check's key.",
        **fields,
    )
    return model
