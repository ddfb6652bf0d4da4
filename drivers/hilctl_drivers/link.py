"""What sits behind the bus, as one seam: a real CAN bus, or a virtual arm in-process or in its own process.

The daemon talks to one ``ArmLink`` whatever answers on the wire. A link owns:

- ``bus``: the host's end of the python-can bus the ``CanArmDriver`` runs on;
- ``clock_ns``: the drives' clock, which link supervision and the log read (the monotonic clock
  for a real or own-process arm, simulated time for a lock-step one: a stalled host then changes
  nothing but wall time);
- ``timer(period_s)``: the timer that paces the loop (a lock-step timer advances the arm);
- ``truth()``: the plant's state at the instant the drives sampled the last SYNC, when known;
- ``close()``: idempotent; stops an arm process, saves its ground truth.

Backends are named by the profile's ``link.kind`` and found in a lazy table, extensible through the
``hilctl.link`` entry-point group (``name = "package.module:Class"``); a backend's class is built
with ``Class.open(profile, context)``. The daemon never imports ``hilctl_sim``: the sim backends
are entries of the table like any plugin.
"""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import can
import numpy as np
from numpy.typing import NDArray

from hilctl.exceptions import DriverNotAvailableError
from hilctl_drivers.base import DriveState
from hilctl_drivers.bus import open_bus
from hilctl_drivers.tls import TlsFiles

if TYPE_CHECKING:
    from hilctl.config.profile import Profile
    from hilctl.daemon.timer import CycleTimer

ENTRY_POINT_GROUP = "hilctl.link"

#: built-in backends: link.kind -> "module:Class" (imported only when used)
BUILTIN_LINKS: dict[str, str] = {
    "can": "hilctl_drivers.link:CanLink",
    "sim-in-process": "hilctl_sim.link:InProcessSimLink",
    "sim-own-process": "hilctl_sim.link:OwnProcessSimLink",
}


@dataclass(frozen=True)
class LinkContext:
    """What a backend may need of the deployment besides its profile."""

    deployment_id: str
    out_dir: Path


@dataclass(frozen=True)
class Truth:
    """The plant's state at the drives' last sample (views: copy what you keep)."""

    q_rad: NDArray[np.float64]
    qdot_rad_s: NDArray[np.float64]


class ArmLink(ABC):
    """The host's bus plus everything about the arm behind it that is not a frame."""

    #: True when the arm runs on simulated time (lock-step): the log's time axis is then simulated
    simulated: ClassVar[bool] = False
    #: True when a cycle's frames are best one write on this bus (a Zenoh sample, an in-process
    #: hand-over): the driver then sends a cycle's COMMANDs with the next SYNC, in order, instead of
    #: at ``write()``. The drives latch on that SYNC either way; a real CAN bus keeps them apart
    coalesce_commands: ClassVar[bool] = False

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._closed = False

    @classmethod
    @abstractmethod
    def open(cls, profile: Profile, context: LinkContext) -> ArmLink:
        """Open the bus (start the arm) the profile describes; raise ``DriverNotAvailableError``."""

    def clock_ns(self) -> int:
        """The drives' clock in ns (monotonic unless simulated)."""
        return time.monotonic_ns()

    def timer(self, period_s: float) -> CycleTimer:
        """The timer that paces the loop on this link's clock."""
        from hilctl.daemon.timer import LoopTimer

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
        """Release the bus (and stop the arm); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._close()

    def _close(self) -> None:
        self.bus.shutdown()

    def __enter__(self) -> ArmLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CanLink(ArmLink):
    """A real arm (or a gateway to one): the profile's python-can bus, nothing else behind it."""

    @classmethod
    def open(cls, profile: Profile, context: LinkContext) -> CanLink:
        from hilctl.config.profile import CanLinkConfig

        link = profile.link
        assert isinstance(link, CanLinkConfig)
        bus_cfg = link.bus
        kwargs: dict[str, object] = {"bitrate": bus_cfg.bitrate, "fd": bus_cfg.fd}
        if bus_cfg.interface == "zenoh":
            z = bus_cfg.zenoh
            kwargs = {"connect": list(z.connect), "listen": list(z.listen), "role": "host"}
            if z.tls is not None:
                t = z.tls
                paths = (Path(t.root_ca_certificate), Path(t.certificate), Path(t.private_key))
                kwargs["tls"] = TlsFiles(*paths, peer_cn=t.peer_common_name)
        elif bus_cfg.interface == "socketcand":
            kwargs.update(host=bus_cfg.host, port=bus_cfg.port)
        return cls(open_bus(bus_cfg.interface, bus_cfg.channel, **kwargs))


def link_class(kind: str) -> type[ArmLink]:
    """The backend class of ``kind``: built-in table first, then the entry-point group."""
    target = BUILTIN_LINKS.get(kind)
    if target is None:
        found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == kind]
        if not found:
            known = sorted({*BUILTIN_LINKS, *(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))})
            raise DriverNotAvailableError(f"no arm link of kind {kind!r}; known: {', '.join(known)}")
        target = found[0].value
    module_name, _, attr = target.partition(":")
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as e:
        raise DriverNotAvailableError(f"arm link {kind!r} ({target}) is not available: {e}") from None
    if not (isinstance(cls, type) and issubclass(cls, ArmLink)):
        raise DriverNotAvailableError(f"arm link {kind!r} ({target}) is not an ArmLink")
    return cls


def open_link(profile: Profile, context: LinkContext) -> ArmLink:
    """Open the link ``profile.link.kind`` names."""
    return link_class(profile.link.kind).open(profile, context)
