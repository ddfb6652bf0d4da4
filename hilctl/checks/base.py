"""The parts of a watchdog check: its options model, its registry entry and its evaluator shapes.

A check's evaluator is built once at start (``CheckKind.build``) from its options and the arm's
limits, with ``fire``, the core's callback that sets the check's bit, keeps its first message of
the cycle and, for policy ``trip``, latches the trip. Evaluators run on Python floats: for 2..7
joints that is several times faster than numpy calls.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict

if TYPE_CHECKING:
    from hilctl.config.profile import Profile
    from hilctl_drivers.base import JointSample

Policy = Literal["off", "warn", "clamp", "trip"]
"""off: not checked; warn: flag only; clamp: flag and limit the torque; trip: flag, latch, safe state."""
FlagPolicy = Literal["off", "warn", "trip"]
"""For checks where limiting the torque means nothing (tracking error, link, overruns, drive faults)."""

Fire = Callable[[int | None, float, float, str], None]
"""``fire(joint, value, bound, detail)``: the check fired (joint index, or None for the whole arm)."""

Finding = tuple[Literal["error", "warning"], str, str]
"""(severity, field path, message): what ``validate`` reports of a check."""


class CheckOptions(BaseModel):
    """A check's profile section: ``policy`` (each check narrows its choices) and its own fields."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    policy: str


O = TypeVar("O", bound=CheckOptions)


class WatchdogsFields(BaseModel):
    """The base of the profile's ``watchdogs`` section (``hilctl.checks.section_model``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    def of(self, kind: CheckKind[O]) -> O:
        """The options of ``kind``, typed as its model."""
        options: O = getattr(self, kind.key)
        return options


@dataclass(frozen=True)
class ArmFacts:
    """What a check knows of the arm: per-joint limits (in bus order) and the control period."""

    torque_limit_nm: tuple[float, ...]
    position_min_rad: tuple[float, ...]
    position_max_rad: tuple[float, ...]
    velocity_limit_rad_s: tuple[float, ...]
    node_ids: tuple[int, ...]
    period_s: float

    @property
    def n(self) -> int:
        return len(self.node_ids)

    def joint_of(self, node: int | None) -> int | None:
        """The joint index of CAN node ``node`` (None when no joint has it)."""
        return self.node_ids.index(node) if node in self.node_ids else None


class Stateful:
    """An evaluator's state hook: ``Watchdogs.reset`` calls it (most checks hold no state)."""

    def reset(self) -> None:
        """Forget what earlier cycles left."""


class GuardCheck(Stateful, ABC):
    """Explains a cycle whose inputs are not finite or not one per joint; that cycle sends zero."""

    @abstractmethod
    def explain(self, q: Any, qdot: Any, e: Any, tau: Any) -> None:
        """Fire with what is wrong (called only on such a cycle)."""


class ArmCheck(Stateful, ABC):
    """Judges the whole arm, but only on a cycle in which something happened (a link event in the
    sample, an overrun, a drive not enabled) or the cycle after any arm check returned True. A quiet
    cycle calls no arm check: one that must see every cycle returns True each time it is called,
    which keeps every arm check called every cycle (each such cycle pays for their calls)."""

    @abstractmethod
    def __call__(self, sample: JointSample | None, overruns_in_a_row: int) -> bool:
        """Fire if due; True to be called next cycle too (it holds a condition that persists)."""


Input = Literal["q", "qdot", "e", "tau", "slew"]
"""What a joint check bounds: position, velocity estimate, tracking error, torque (as it reaches
the check), or slew (torque minus the torque sent last cycle)."""


@dataclass(frozen=True)
class Bound:
    """A joint check is quiet on a joint while ``lower[i] <= input_i <= upper[i]``."""

    input: Input
    lower: tuple[float, ...]
    upper: tuple[float, ...]


class JointCheck(Stateful, ABC):
    """Judges each joint's torque, in a chain: ``joint`` returns the torque the next check sees.

    ``bounds`` says when the check is quiet; ``joint`` must fire exactly when the torque or input it
    sees is outside them, and change the torque only when it fires. The core tests every check's
    bounds on all joints at once (a cycle within them costs no call), and calls ``joint`` only on a
    joint outside some bound.
    """

    @abstractmethod
    def bounds(self) -> Sequence[Bound]:
        """The check's quiet region, fixed at start."""

    @abstractmethod
    def joint(self, i: int, tau: float, q: list[float], qdot: list[float], e: list[float], prev: list[float]) -> float:
        """Judge joint ``i`` with torque ``tau`` (as the checks before left it); return it, clamped or not."""


Evaluator = GuardCheck | ArmCheck | JointCheck


@dataclass(frozen=True, eq=False)
class CheckKind(Generic[O]):
    """What hilctl knows of one watchdog check."""

    # the profile's field under ``watchdogs`` and ``analyze``'s name
    key: str
    # its bit in ``watchdog_flags``: ``Check`` for the built-in ones, one of ``FREE_BITS`` otherwise
    bit: int
    # its profile section (a ``policy`` and its fields); every field needs a default
    options: type[O]
    # evaluation order within its shape (built-in: 10 .. 90 in steps of 10, torque_bound last at 100)
    order: int
    # its evaluator for these options and this arm; called once at start, never for policy off
    build: Callable[[O, ArmFacts, Fire], Evaluator]
    # what ``validate`` says of these options in this profile (none by default)
    lint: Callable[[O, Profile], Iterable[Finding]] | None = None

    def findings(self, options: O, profile: Profile) -> Sequence[Finding]:
        return tuple(self.lint(options, profile)) if self.lint is not None else ()
