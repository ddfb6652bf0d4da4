"""Every spelling of the unspecified, broadcast and multicast addresses is refused; real ones pass."""

from __future__ import annotations

import pytest

from hilctl.config import load_profile
from hilctl.exceptions import ProfileError
from hilctl_drivers.endpoints import check_endpoint

WILDCARD = [
    "tcp/0.0.0.0:7447",
    "tcp/0:7447",
    "tcp/0x0:7447",
    "tcp/0.0:7447",
    "tcp/0.0.0:7447",
    "tcp/00:7447",
    "tcp/000.000.000.000:7447",
    "tcp/0x0.0x0.0x0.0x0:7447",
    "tcp/0X00000000:7447",
    "udp/0:7447",
    "tcp/[::]:7447",
    "tcp/[0:0:0:0:0:0:0:0]:7447",
    "tcp/[::0]:7447",
    "tcp/[::ffff:0.0.0.0]:7447",
    "tcp/[::ffff:0:0]:7447",
    "tcp/[0::ffff:0.0.0.0]:7447",
    "tcp/[::0.0.0.0]:7447",
]
MULTICAST = [
    "udp/224.0.0.224:7446",
    "udp/239.255.255.250:7446",
    "udp/0xe0000001:7446",
    "udp/3758096385:7446",
    "udp/0340.0.0.1:7446",
    "udp/[ff02::1]:7446",
    "udp/[::ffff:224.0.0.224]:7446",
    "udp/255.255.255.255:7446",
    "udp/0xffffffff:7446",
]
ACCEPTED = [
    "tcp/127.0.0.1:7447",
    "tcp/127.1:7447",
    "tcp/localhost:7447",
    "tcp/[::1]:7447",
    "tcp/[::ffff:127.0.0.1]:7447",
    "tcp/192.168.1.20:7447",
    "tcp/arm-controller.lan:7447",
]


@pytest.mark.parametrize("endpoint", WILDCARD)
def test_every_spelling_of_the_unspecified_address_is_refused(endpoint: str) -> None:
    with pytest.raises(ValueError, match="binds every interface"):
        check_endpoint(endpoint)


@pytest.mark.parametrize("endpoint", MULTICAST)
def test_multicast_and_broadcast_are_refused(endpoint: str) -> None:
    with pytest.raises(ValueError, match="multicast or broadcast"):
        check_endpoint(endpoint)


@pytest.mark.parametrize("endpoint", ACCEPTED)
def test_explicit_addresses_and_names_pass(endpoint: str) -> None:
    assert check_endpoint(endpoint) == endpoint


def test_bad_ipv6_is_refused() -> None:
    with pytest.raises(ValueError, match="not an IPv6 address"):
        check_endpoint("tcp/[1:2:3]:7447")


@pytest.mark.parametrize(
    "profile, key",
    [
        ("kinova-gen2", "link.bus.zenoh.connect"),
        ("kinova-gen2", "link.bus.zenoh.listen"),
        ("sim-nominal", "link.listen"),
    ],
)
def test_profile_names_the_field(profile: str, key: str) -> None:
    with pytest.raises(ProfileError, match=rf"{key}: 'tcp/0x0:7447' binds every interface"):
        load_profile(profile, [f"{key}=['tcp/0x0:7447']"])
