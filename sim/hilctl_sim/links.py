"""The virtual arm's link kinds: their options and registrations (the backends are in ``hilctl_sim.link``).

This module is light on purpose: the profile reads these options on every host, and only a
deployment that opens a sim link imports its backend (and MuJoCo with it). Both kinds stand for
the profile's virtual arm (``sim`` section) and speak the joint protocol's frames of a classic
1 Mbit/s bus, so ``validate`` judges their bus load as a real arm's.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from hilctl_drivers.can_link import Endpoint, check_endpoint, check_tls_scheme
from hilctl_drivers.link import LinkKind, LinkOptions, Wire, register_link


class SimInProcessLinkConfig(LinkOptions):
    """The virtual arm in the daemon's process on a copy-free bus, stepped in lock-step (simulated time)."""

    kind: Literal["sim-in-process"]


class SimOwnProcessLinkConfig(LinkOptions):
    """The virtual arm in its own process on its own clock, reached over the Zenoh CAN bus."""

    kind: Literal["sim-own-process"]
    # Zenoh channel (key prefix) of the bus
    channel: str = Field("hil0", min_length=1, max_length=64)
    # tls/ endpoints the arm listens on (the daemon connects to the first); None: a free loopback
    # port chosen per deployment, so parallel deployments never meet. The bus is always mutual
    # TLS with a CA made for the deployment (hilctl_drivers.tls)
    listen: tuple[Endpoint, ...] | None = None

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
