"""What sits behind the wire, as one seam: a real CAN bus, a virtual arm, or any arm a plugin reaches.

The daemon talks to one ``ArmLink`` whatever answers. A link owns:

- ``driver(supervision, wrap_bus)``: the ``ArmDriver`` the loop runs on (a ``BusLink`` builds the
  ``CanArmDriver`` on its python-can bus; a link without a CAN bus brings its own driver);
- ``clock_ns``: the drives' clock, which link supervision and the log read (the monotonic clock
  for a real or own-process arm, simulated time for a lock-step one: a stalled host then changes
  nothing but wall time);
- ``timer(period_s)``: the timer that paces the loop (a lock-step timer advances the arm);
- ``truth()``: the plant's state at the instant the drives sampled the last SYNC, when known;
- ``close()``: idempotent; stops an arm process, saves its ground truth.

Link kinds are registered by name (``register_link(LinkKind(...))``), one module per kind: its
options model (the profile's ``link`` section, whose ``kind`` literal names it), the
``module:Class`` of its backend (imported only when a link of that kind opens), whether a virtual
arm (the profile's ``sim`` section) or simulated time stand behind it, and the wire ``validate``
judges (bus load and endpoints: only where there is a CAN bus). The profile's ``link`` union and
``validate`` read this table; ``link.kind`` is looked up here and nowhere else. The built-in kinds'
modules are in ``BUILTIN``; another package adds a kind through the ``hilctl.link`` entry-point
group (``name = "package.module"``, a module that registers).
"""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, get_args

import can
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from hilctl.exceptions import DriverNotAvailableError
from hilctl.kinds import KindTable
from hilctl_drivers.base import ArmDriver, DriveState, JointInfo
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.timer import CycleTimer, LoopTimer

if TYPE_CHECKING:
    from hilctl.config.profile import Profile  # a type only: the link layer sits below the profile

ENTRY_POINT_GROUP = "hilctl.link"

#: the modules of the built-in kinds (each registers itself); the one list to extend for a new one
BUILTIN = ("hilctl_drivers.can_link", "hilctl_sim.links")


class LinkOptions(BaseModel):
    """Base of every link kind's profile section."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # the kind's name; each kind's model narrows it to a literal
    kind: str


if TYPE_CHECKING:
    LinkConfig = LinkOptions
    """The profile's ``link``: at run time the discriminated union of every registered kind's options."""


@dataclass(frozen=True)
class Wire:
    """The CAN bus a link's frames cross, as ``validate`` judges it."""

    # the profile field a bus-load problem names
    field: str
    bitrate: int = 1_000_000
    fd: bool = False
    # (profile field, endpoints) of the bus's network endpoints: a non-loopback one is warned about
    endpoints: tuple[tuple[str, tuple[str, ...]], ...] = ()
    # (profile field, message): risks of this bus ``validate`` reports as warnings
    warnings: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class LinkKind:
    """What hilctl knows of one link kind."""

    # pydantic model of its profile section
    options: type[LinkOptions]
    # "module:Class" of its ``ArmLink``, imported when a link of this kind opens
    backend: str
    # the arm behind it is the profile's virtual arm (``sim`` section required, else refused)
    plant: bool = False
    # the arm runs on simulated time, stepped by the loop (lock-step)
    simulated_time: bool = False
    # the CAN bus its frames cross (bus load, endpoints); None: no CAN bus, nothing to judge
    wire: Callable[[Any], Wire | None] = field(default=lambda options: None)

    @property
    def kind(self) -> str:
        names = get_args(self.options.model_fields["kind"].annotation)
        if len(names) != 1 or not isinstance(names[0], str):
            raise TypeError(f"{self.options.__name__}.kind needs one literal string (the kind's name)")
        return names[0]

    def backend_class(self) -> type[ArmLink]:
        """The backend, imported now; ``DriverNotAvailableError`` when it cannot be."""
        module_name, _, attr = self.backend.partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as e:
            raise DriverNotAvailableError(f"arm link {self.kind!r} ({self.backend}) is not available: {e}") from None
        if not (isinstance(cls, type) and issubclass(cls, ArmLink)):
            raise DriverNotAvailableError(f"arm link {self.kind!r} ({self.backend}) is not an ArmLink")
        return cls


_TABLE: KindTable[LinkKind] = KindTable(
    "link kind", BUILTIN, ENTRY_POINT_GROUP, lambda entry: entry.kind, DriverNotAvailableError
)


def register_link(entry: LinkKind) -> LinkKind:
    """Add a kind (at import of its module); a second kind of the same name is refused."""
    return _TABLE.register(entry)


def link_kinds() -> Mapping[str, LinkKind]:
    """Every registered kind, the built-in ones and the entry points' imported on the first call."""
    return _TABLE.entries()


def link_kind(kind: str) -> LinkKind:
    """The registered ``kind``; ``DriverNotAvailableError`` naming the known ones."""
    return _TABLE.get(kind)


def options_union() -> Any:
    """The profile's ``link`` type: the registered options models, discriminated by ``kind``."""
    return _TABLE.union(lambda entry: entry.options)


def __getattr__(name: str) -> Any:
    if name == "LinkConfig":
        return options_union()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class LinkContext:
    """What a backend may need of the deployment besides its profile."""

    deployment_id: str
    out_dir: Path


@dataclass(frozen=True)
class Supervision:
    """What the daemon asks of any driver: the joints, and when to call the link lost."""

    joints: tuple[JointInfo, ...]
    # the longest ``collect()`` waits for a joint's feedback
    feedback_timeout_s: float
    # comm loss after this many SYNCs in a row a joint did not answer
    missing_limit: int = 3
    # comm loss once a joint's newest data is this many commands old
    stale_limit: int = 10
    # a seq echo lagging by more than this is a sequence gap
    seq_lag_limit: int = 2
    # a drive silent this long is reported lost
    heartbeat_timeout_s: float = 0.35


@dataclass(frozen=True)
class Truth:
    """The plant's state at the drives' last sample (views: copy what you keep)."""

    q_rad: NDArray[np.float64]
    qdot_rad_s: NDArray[np.float64]


#: wraps a link's bus (the daemon's frame recorder) before the driver runs on it
BusWrap = Callable[[can.BusABC], can.BusABC]


class ArmLink(ABC):
    """Everything about the arm behind the wire that is not a joint sample."""

    #: True when the arm runs on simulated time (lock-step): the log's time axis is then simulated
    simulated: ClassVar[bool] = False

    def __init__(self) -> None:
        self._closed = False

    @classmethod
    @abstractmethod
    def open(cls, profile: Profile, context: LinkContext) -> ArmLink:
        """Open the wire (start the arm) the profile's ``link`` describes; raise ``DriverNotAvailableError``."""

    @abstractmethod
    def driver(self, supervision: Supervision, wrap_bus: BusWrap | None = None) -> ArmDriver:
        """The driver on this link (not yet open); ``wrap_bus`` taps a CAN bus's frames, if there is one."""

    def clock_ns(self) -> int:
        """The drives' clock in ns (monotonic unless simulated)."""
        return time.monotonic_ns()

    def timer(self, period_s: float) -> CycleTimer:
        """The timer that paces the loop on this link's clock."""
        return LoopTimer(period_s)

    def truth(self) -> Truth | None:
        """The plant's state the drives sampled at the last SYNC; None for a real arm."""
        return None

    def true_states(self) -> tuple[DriveState, ...] | None:
        """What the drives really are (a simulated arm knows); None for a real arm."""
        return None

    def info(self) -> dict[str, Any]:
        """Facts for the log's metadata (e.g. the arm process's pid)."""
        return {}

    def close(self) -> None:
        """Release the wire (and stop the arm); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._close()

    @abstractmethod
    def _close(self) -> None: ...

    def __enter__(self) -> ArmLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BusLink(ArmLink):
    """A link whose arm speaks the joint protocol on a python-can bus: the driver is ``CanArmDriver``."""

    #: True when a cycle's frames are best one write on this bus (a Zenoh sample, an in-process
    #: hand-over): the driver then sends a cycle's COMMANDs with the next SYNC, in order, instead of
    #: at ``write()``. The drives latch on that SYNC either way; a real CAN bus keeps them apart
    coalesce_commands: ClassVar[bool] = False

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__()
        self.bus = bus

    def driver(self, supervision: Supervision, wrap_bus: BusWrap | None = None) -> CanArmDriver:
        s = supervision
        return CanArmDriver(
            self.bus if wrap_bus is None else wrap_bus(self.bus),
            s.joints,
            clock_ns=self.clock_ns,
            feedback_timeout_s=s.feedback_timeout_s,
            missing_limit=s.missing_limit,
            stale_limit=s.stale_limit,
            seq_lag_limit=s.seq_lag_limit,
            heartbeat_timeout_s=s.heartbeat_timeout_s,
            coalesce_commands=self.coalesce_commands,
        )

    def _close(self) -> None:
        self.bus.shutdown()


def open_link(profile: Profile, context: LinkContext) -> ArmLink:
    """Open the link ``profile.link.kind`` names."""
    return link_kind(profile.link.kind).backend_class().open(profile, context)
