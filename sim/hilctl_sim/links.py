"""The virtual arm's link kinds: their options and registrations (the backends are in ``hilctl_sim.link``).

This module is light on purpose: the profile reads these options on every host, and only a
deployment that opens a sim link imports its backend (and MuJoCo with it). Both kinds stand for
the profile's virtual arm (``sim`` section) and speak the joint protocol's frames of a classic
1 Mbit/s bus, so ``validate`` judges their bus load as a real arm's.
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import Field, field_validator, model_validator

from hilctl_drivers.can_link import Endpoint, check_tls_scheme
from hilctl_drivers.endpoints import check_endpoint
from hilctl_drivers.link import LinkKind, LinkOptions, Wire, register_link


class SimInProcessLinkConfig(LinkOptions):
    """The virtual arm in the daemon's process on a copy-free bus, stepped in lock-step (simulated time)."""

    kind: Literal["sim-in-process"]


_DIR_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")


class SimOwnProcessLinkConfig(LinkOptions):
    """The virtual arm in its own process on its own clock, reached over a cross-process CAN bus."""

    kind: Literal["sim-own-process"]
    # unix: the kernel-socket virtual CAN bus (datagram sockets in a 0700 directory of the
    # deployment, sender credentials checked; tens of us a round trip). zenoh: the Zenoh CAN bus
    # with mutual TLS + ACL, the transport of a remote arm behind `hilctl gateway` (hundreds of us)
    bus: Literal["unix", "zenoh"] = "unix"
    # the bus's channel: the Zenoh key prefix, or the name of the unix bus's directory
    channel: str = Field("hil0", min_length=1, max_length=64)
    # zenoh only: tls/ endpoints the arm listens on (the daemon connects to the first); None: a
    # free loopback port chosen per deployment, so parallel deployments never meet. The bus is
    # always mutual TLS with a CA made for the deployment (hilctl_drivers.tls)
    listen: tuple[Endpoint, ...] | None = None

    @model_validator(mode="after")
    def _listen_is_zenoh(self) -> SimOwnProcessLinkConfig:
        if self.listen is not None and self.bus != "zenoh":
            raise ValueError(f"listen: endpoints are for bus zenoh; bus {self.bus} takes none (null)")
        if self.bus == "unix" and not _DIR_NAME.fullmatch(self.channel):
            raise ValueError(f"channel: {self.channel!r} must be a plain directory name for bus unix ([A-Za-z0-9_.-])")
        return self

    @field_validator("listen")
    @classmethod
    def _endpoints(cls, v: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if v is not None and not v:
            raise ValueError("give at least one endpoint, or null for a free loopback port")
        if v is None:
            return None
        checked = tuple(check_endpoint(e) for e in v)
        check_tls_scheme(checked, tls=True)
        return checked


def _own_process_wire(options: SimOwnProcessLinkConfig) -> Wire:
    endpoints = (("link.listen", options.listen),) if options.listen is not None else ()
    return Wire("deployment.rate_hz", endpoints=endpoints)


register_link(
    LinkKind(
        options=SimInProcessLinkConfig,
        backend="hilctl_sim.link:InProcessSimLink",
        plant=True,
        simulated_time=True,
        wire=lambda options: Wire("deployment.rate_hz"),
    )
)
register_link(
    LinkKind(
        options=SimOwnProcessLinkConfig,
        backend="hilctl_sim.link:OwnProcessSimLink",
        plant=True,
        wire=_own_process_wire,
    )
)
