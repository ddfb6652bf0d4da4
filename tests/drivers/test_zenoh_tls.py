"""The bus's credentials and its mutual-TLS + ACL sessions, in one process on loopback."""

from __future__ import annotations

import argparse
import stat
from pathlib import Path

import can
import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID

from hilctl.config.loader import load_profile
from hilctl.exceptions import CredentialsError, ProfileError
from hilctl_drivers.can_link import CanLinkConfig
from hilctl_drivers.tls import (
    DRIVES_CN,
    HOST_CN,
    TlsFiles,
    add_tls_arguments,
    create_deployment_credentials,
    tls_arguments,
    tls_from_args,
)
from hilctl_drivers.zenoh_bus import ZenohBus, access_control
from hilctl_sim.links import SimOwnProcessLinkConfig


def _cn(path: Path) -> str:
    cert = x509.load_pem_x509_certificate(path.read_bytes())
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def test_credentials_are_private_and_the_ca_key_is_never_written(tmp_path: Path) -> None:
    creds = create_deployment_credentials(tmp_path / "tls")
    assert stat.S_IMODE(creds.directory.stat().st_mode) == 0o700
    names = sorted(p.name for p in creds.directory.iterdir())
    assert names == ["ca.pem", "drives.key", "drives.pem", "host.key", "host.pem"]  # no CA key
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in creds.directory.iterdir())
    assert (_cn(creds.host.certificate), creds.host.peer_cn) == (HOST_CN, DRIVES_CN)
    assert (_cn(creds.drives.certificate), creds.drives.peer_cn) == (DRIVES_CN, HOST_CN)
    san = x509.load_pem_x509_certificate(creds.drives.certificate.read_bytes()).extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert "localhost" in san.value.get_values_for_type(x509.DNSName)


def test_credentials_refuse_a_used_directory_and_an_exposed_key(tmp_path: Path) -> None:
    creds = create_deployment_credentials(tmp_path / "tls")
    with pytest.raises(CredentialsError, match="empty directory"):
        create_deployment_credentials(creds.directory)
    creds.host.private_key.chmod(0o644)
    with pytest.raises(CredentialsError, match="readable by others"):
        creds.host.check()
    with pytest.raises(CredentialsError, match="does not exist"):
        TlsFiles(tmp_path / "nope.pem", creds.host.certificate, creds.host.private_key, DRIVES_CN).check()


def test_tls_arguments_all_or_none_and_round_trip(tmp_path: Path) -> None:
    creds = create_deployment_credentials(tmp_path / "tls")
    p = argparse.ArgumentParser()
    add_tls_arguments(p, peer_cn=HOST_CN)
    assert tls_from_args(p.parse_args([])) is None
    assert tls_from_args(p.parse_args(tls_arguments(creds.drives))) == creds.drives
    with pytest.raises(CredentialsError, match="together"):
        tls_from_args(p.parse_args(["--tls-ca", str(creds.drives.ca)]))


def test_acl_lets_the_peer_publish_only_the_other_roles_key() -> None:
    acl = access_control("hil0", "drives", HOST_CN)
    assert acl["default_permission"] == "deny" and acl["subjects"] == [{"id": "peer", "cert_common_names": [HOST_CN]}]
    allowed = {(r["flows"][0], r["messages"][0], r["key_exprs"][0]) for r in acl["rules"]}
    assert ("ingress", "put", "hilctl/can/hil0/host") in allowed
    assert not any(flow == "ingress" and msg == "put" and key.endswith("/drives") for flow, msg, key in allowed)


def test_mtls_bus_carries_frames_between_host_and_drives(tmp_path: Path, endpoint: str) -> None:
    creds = create_deployment_credentials(tmp_path / "tls")
    tls_endpoint = endpoint.replace("tcp/", "tls/")
    drives = ZenohBus("hil0", listen=[tls_endpoint], role="drives", tls=creds.drives)
    host = ZenohBus("hil0", connect=[tls_endpoint], tls=creds.host)
    try:
        assert "mTLS" in host.channel_info
        for _ in range(100):  # linked?
            host.send(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))
            if drives.recv(0.05) is not None:
                break
        else:
            raise AssertionError("mTLS peers never linked")
        drives.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))
        back = host.recv(2.0)
        assert back is not None and back.arbitration_id == 0x181
    finally:
        host.shutdown()
        drives.shutdown()


def test_profile_tls_fields_need_tls_endpoints() -> None:
    with pytest.raises(ProfileError, match="give a tls/ endpoint"):
        load_profile("sim-nominal", ["link.listen=['tcp/127.0.0.1:7447']"])
    link = load_profile("sim-nominal", ["link.bus=zenoh", "link.listen=['tls/127.0.0.1:7447']"]).profile.link
    assert isinstance(link, SimOwnProcessLinkConfig) and link.listen == ("tls/127.0.0.1:7447",)
    zenoh_link = ["link={kind: can, bus: {interface: zenoh, zenoh: {connect: ['tls/127.0.0.1:7447']}}}"]
    with pytest.raises(ProfileError, match="tls section"):
        load_profile("kinova-gen2", zenoh_link)
    tls = "tls: {root_ca_certificate: ca.pem, certificate: host.pem, private_key: host.key}"
    override = f"link={{kind: can, bus: {{interface: zenoh, zenoh: {{connect: ['tls/127.0.0.1:7447'], {tls}}}}}}}"
    can_link = load_profile("kinova-gen2", [override]).profile.link
    assert isinstance(can_link, CanLinkConfig) and can_link.bus.zenoh.tls is not None
    assert can_link.bus.zenoh.tls.peer_common_name == DRIVES_CN
