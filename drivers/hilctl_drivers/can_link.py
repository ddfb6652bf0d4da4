"""The ``can`` link kind: a real arm (or a gateway to one) on a python-can bus, nothing else behind it.

Its options (``link: {kind: can, bus: {...}}``), its backend (``CanLink``, a ``BusLink`` whose
driver is ``CanArmDriver``) and its wire (the bus's bit rate, and Zenoh endpoints a bus over
Zenoh reaches) register here as one ``LinkKind``. The endpoint rules (``check_endpoint``,
``hilctl_drivers.endpoints``) and the TLS scheme rule are shared with every link kind that reaches a
Zenoh bus.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from hilctl_drivers.bus import open_bus
from hilctl_drivers.endpoints import check_endpoint
from hilctl_drivers.link import BusLink, LinkContext, LinkKind, LinkOptions, Wire, register_link
from hilctl_drivers.tls import TlsFiles

if TYPE_CHECKING:
    from hilctl.config.profile import Profile


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Endpoint = Annotated[str, Field(min_length=1)]


class ZenohTlsConfig(_Model):
    """The daemon's own mutual-TLS credentials for a gateway's bus (docs/safety.md: the bus and who drives the arm)."""

    # CA certificate (PEM) the gateway's certificate must chain to
    root_ca_certificate: str = Field(min_length=1)
    # the daemon's certificate (PEM), signed by that CA
    certificate: str = Field(min_length=1)
    # the daemon's private key (PEM); must not be readable by group or others
    private_key: str = Field(min_length=1)
    # common name of the gateway's certificate: the only identity whose feedback is accepted
    peer_common_name: str = Field("hilctl-drives", min_length=1, max_length=256)


def check_tls_scheme(endpoints: tuple[str, ...], tls: bool) -> None:
    """A mutual-TLS bus uses only ``tls/`` endpoints, an unauthenticated one none."""
    for e in endpoints:
        if e.startswith("tls/") != tls:
            raise ValueError(f"{e!r}: " + ("give a tls/ endpoint" if tls else "tls/ endpoints need the tls section"))


class ZenohConfig(_Model):
    """Where the Zenoh CAN bus session listens and connects (multicast scouting is always off)."""

    # endpoints this side listens on (the virtual arm usually listens, the daemon connects)
    listen: tuple[Endpoint, ...] = ()
    # endpoints this side connects to; loopback by default
    connect: tuple[Endpoint, ...] = ("tcp/127.0.0.1:7447",)
    # mutual TLS + access control with these credentials; null: unauthenticated (anyone who
    # reaches the endpoints drives the arm)
    tls: ZenohTlsConfig | None = None

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(check_endpoint(e) for e in v)

    @model_validator(mode="after")
    def _tls_endpoints(self) -> ZenohConfig:
        check_tls_scheme(self.listen + self.connect, self.tls is not None)
        return self


class BusConfig(_Model):
    """The python-can bus the driver opens."""

    # python-can interface: virtual (in-process), zenoh (across processes), socketcan (a real arm)
    interface: Literal["virtual", "zenoh", "socketcan", "socketcand"]
    # bus/channel name: "can0" for socketcan, any shared name for virtual and zenoh
    channel: str = Field("hil0", min_length=1, max_length=64)
    # nominal (arbitration) bit rate; classic CAN tops out at 1 Mbit/s
    bitrate: int = Field(1_000_000, ge=10_000, le=1_000_000)
    # CAN FD frames: refused until the broadcast COMMAND frame exists (docs/protocol.md)
    fd: bool = False
    # Zenoh session endpoints (interface zenoh only)
    zenoh: ZenohConfig = ZenohConfig()
    # socketcand daemon address (interface socketcand only)
    host: str = "127.0.0.1"
    # socketcand daemon port
    port: int = Field(29536, ge=1, le=65535)

    @field_validator("fd")
    @classmethod
    def _classic_can(cls, v: bool) -> bool:
        if v:
            raise ValueError(
                "the broadcast CAN FD COMMAND frame is not implemented; "
                "use classic CAN (fd: false) at a rate the bus carries"
            )
        return v


class CanLinkConfig(LinkOptions):
    """A real arm (or a gateway to one) on a python-can bus."""

    kind: Literal["can"]
    # the bus under the driver
    bus: BusConfig


class CanLink(BusLink):
    """The profile's python-can bus, nothing else behind it."""

    @classmethod
    def open(cls, profile: Profile, context: LinkContext) -> CanLink:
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


def _wire(options: CanLinkConfig) -> Wire:
    bus = options.bus
    endpoints: tuple[tuple[str, tuple[str, ...]], ...] = ()
    warnings: tuple[tuple[str, str], ...] = ()
    if bus.interface == "zenoh":
        endpoints = (("link.bus.zenoh.listen", bus.zenoh.listen), ("link.bus.zenoh.connect", bus.zenoh.connect))
        if bus.zenoh.tls is None:
            warnings = (("link.bus.zenoh.tls", _UNAUTHENTICATED),)
    return Wire("link.bus", bus.bitrate, bus.fd, endpoints, warnings)


_UNAUTHENTICATED = (
    "null: the bus is unauthenticated; any process that reaches its endpoints can command the arm "
    "and hear its feedback (docs/safety.md, trust boundaries)"
)


register_link(LinkKind(options=CanLinkConfig, backend="hilctl_drivers.can_link:CanLink", wire=_wire))
