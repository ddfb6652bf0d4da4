"""No open door by default (issue 19 item 7): the drives-side commands bind loopback, authenticated.

``hilctl sim-arm`` and ``hilctl gateway`` refuse an address of every interface (always), another
interface (unless ``--allow-remote``) and a bus without TLS (unless ``--no-auth``), before they
open anything; ``validate`` warns about an unauthenticated Zenoh link.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hilctl.cli import main
from hilctl.config.validate import check_profile
from hilctl_drivers.endpoints import is_loopback
from hilctl_drivers.zenoh_bus import free_loopback_endpoint


@pytest.fixture
def arm_config(tmp_path: Path) -> Path:
    cfg = tmp_path / "arm.json"
    cfg.write_text("{}")
    return cfg


@pytest.mark.parametrize(
    ("endpoint", "extra", "why"),
    [
        ("tcp/0.0.0.0:7447", ["--no-auth", "--allow-remote"], "binds every interface"),
        ("udp/0.0.0.0:7447", ["--no-auth", "--allow-remote"], "binds every interface"),
        ("tcp/[::]:7447", ["--no-auth", "--allow-remote"], "binds every interface"),
        ("tcp/10.1.2.3:7447", ["--no-auth"], "--allow-remote"),
        ("tcp/example.org:7447", ["--no-auth"], "--allow-remote"),
        ("tcp/127.0.0.1:7447", [], "--no-auth"),
    ],
)
def test_sim_arm_refuses_open_doors(
    arm_config: Path, capsys: pytest.CaptureFixture[str], endpoint: str, extra: list[str], why: str
) -> None:
    assert main(["sim-arm", "--config", str(arm_config), "--zenoh-listen", endpoint, *extra]) == 2
    assert why in capsys.readouterr().err


@pytest.mark.parametrize(
    ("endpoint", "extra", "why"),
    [
        ("tcp/0.0.0.0:7447", ["--no-auth", "--allow-remote"], "binds every interface"),
        ("tcp/192.168.1.5:7447", ["--no-auth"], "--allow-remote"),
        ("tcp/127.0.0.1:7447", [], "--no-auth"),
    ],
)
def test_gateway_refuses_open_doors(
    capsys: pytest.CaptureFixture[str], endpoint: str, extra: list[str], why: str
) -> None:
    argv = ["gateway", "--interface", "virtual", "--channel", "x", "--zenoh-listen", endpoint, *extra]
    assert main(argv) == 2
    assert why in capsys.readouterr().err


def test_an_explicit_remote_address_passes_with_the_flag_and_loopback_needs_none(arm_config: Path) -> None:
    # the refusal comes before any socket: with the flags, the command gets as far as its bus
    # (here the gateway's local bus: an interface that does not exist, exit 1)
    assert main(["gateway", "--interface", "no-such", "--channel", "x", "--zenoh-listen", "tcp/10.1.2.3:7447",
                 "--no-auth", "--allow-remote"]) == 1  # fmt: skip
    assert is_loopback(free_loopback_endpoint("tls")) and is_loopback("tcp/localhost:1") and is_loopback("tcp/[::1]:1")
    assert not is_loopback("tls/10.0.0.1:7447")


def test_validate_warns_about_an_unauthenticated_zenoh_link() -> None:
    _, report = check_profile("kinova-gen2", ("link.bus.interface=zenoh",))
    (warning,) = [w for w in report.warnings if w.path == "link.bus.zenoh.tls"]
    assert "unauthenticated" in warning.message
    _, plain = check_profile("kinova-gen2")
    assert not [w for w in plain.warnings if w.path == "link.bus.zenoh.tls"]


def test_zenoh_sessions_are_bounded() -> None:
    """What a peer can hold open on a bus endpoint (``TRANSPORT_BOUNDS``), as Zenoh reads the config."""
    from hilctl_drivers.zenoh_bus import TRANSPORT_BOUNDS, zenoh_config

    cfg = zenoh_config([free_loopback_endpoint()], [])
    for key, value in TRANSPORT_BOUNDS.items():
        assert cfg.get_json(f"transport/unicast/{key}") == str(value)
    assert TRANSPORT_BOUNDS["max_sessions"] <= 8 and TRANSPORT_BOUNDS["accept_timeout"] <= 2000
