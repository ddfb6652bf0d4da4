"""Credentials of one deployment's Zenoh bus: a throw-away certificate authority and two identities.

The bus is authenticated with mutual TLS and authorised by Zenoh access control on the
certificates' common names (``hilctl_drivers.zenoh_bus``). For a deployment we own both ends of
(the own-process virtual arm), ``create_deployment_credentials`` makes, in a 0700 directory:

- ``ca.pem``: a fresh CA certificate (EC P-256). Its private key is never written anywhere: once the
  two leaves are signed, nobody can mint a third identity this deployment would trust.
- ``host.pem`` / ``host.key``: the daemon's identity (CN ``hilctl-host``), the only one allowed to
  publish commands;
- ``drives.pem`` / ``drives.key``: the drives' identity (CN ``hilctl-drives``), the only one allowed
  to publish feedback. Key files are 0600, created with ``O_EXCL | O_NOFOLLOW``.

Leaves carry serverAuth and clientAuth (in peer mode either end may accept the link) and the
names the listener is reached by (127.0.0.1 and localhost by default), so names are verified on
connect. A real arm's gateway uses the operator's own CA and certificates instead (``TlsFiles``
from paths).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from hilctl.exceptions import CredentialsError

#: common name of the daemon's (host's) certificate: the identity allowed to command the drives
HOST_CN = "hilctl-host"
#: common name of the drives' certificate (virtual arm, gateway): the identity allowed to publish feedback
DRIVES_CN = "hilctl-drives"
#: names a generated leaf is valid for unless told otherwise
LOOPBACK_NAMES = ("127.0.0.1", "localhost")
_VALIDITY = datetime.timedelta(days=365)


@dataclass(frozen=True)
class TlsFiles:
    """One side's TLS material and the name of the peer it accepts, as Zenoh reads them (paths)."""

    ca: Path  # CA certificate the peer's certificate must chain to
    certificate: Path  # this side's certificate (PEM)
    private_key: Path  # this side's private key (PEM, PKCS#8)
    peer_cn: str  # common name the other side's certificate must carry to be authorised

    def check(self) -> TlsFiles:
        """Raise ``CredentialsError`` unless every file is there and the key is private to its owner."""
        for p in (self.ca, self.certificate, self.private_key):
            if not p.is_file():
                raise CredentialsError(f"TLS file {p} does not exist or is not a regular file")
        mode = self.private_key.stat().st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise CredentialsError(f"TLS private key {self.private_key} is readable by others (mode {mode & 0o777:o})")
        return self


@dataclass(frozen=True)
class DeploymentCredentials:
    """The credentials ``create_deployment_credentials`` made: where they are and each side's view."""

    directory: Path
    host: TlsFiles  # the daemon's session: host certificate, accepts the drives
    drives: TlsFiles  # the arm's session: drives certificate, accepts the host


def _name(cn: str) -> x509.Name:
    return x509.Name(
        [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "hilctl"), x509.NameAttribute(NameOID.COMMON_NAME, cn)]
    )


def _san(names: Sequence[str]) -> x509.SubjectAlternativeName:
    entries: list[x509.GeneralName] = []
    for n in names:
        try:
            entries.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            entries.append(x509.DNSName(n))
    return x509.SubjectAlternativeName(entries)


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _leaf(
    cn: str, names: Sequence[str], ca_key: ec.EllipticCurvePrivateKey, ca_name: x509.Name, now: datetime.datetime
) -> tuple[bytes, bytes]:
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + _VALIDITY)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_san(names), critical=False)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    pem_key = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    return cert.public_bytes(serialization.Encoding.PEM), pem_key


def create_deployment_credentials(
    directory: Path, names: Sequence[str] = LOOPBACK_NAMES, host_cn: str = HOST_CN, drives_cn: str = DRIVES_CN
) -> DeploymentCredentials:
    """A new CA and the host and drives identities in ``directory`` (created 0700, must not exist or be empty).

    ``names`` are the host names / addresses the drives' listener is reached by (its certificate
    is verified against them on connect).
    """
    try:
        directory.mkdir(mode=0o700, parents=False, exist_ok=True)
        st = directory.lstat()
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or any(directory.iterdir()):
            raise CredentialsError(f"{directory} must be an empty directory owned by this user")
        os.chmod(directory, 0o700)
        now = datetime.datetime.now(datetime.UTC)
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_name = _name("hilctl deployment CA")
        ca = (
            x509.CertificateBuilder()
            .subject_name(ca_name)
            .issuer_name(ca_name)
            .public_key(ca_key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + _VALIDITY)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
            )  # keyCertSign, cRLSign
            .sign(ca_key, hashes.SHA256())
        )
        ca_path = directory / "ca.pem"
        _write_private(ca_path, ca.public_bytes(serialization.Encoding.PEM))
        files: dict[str, tuple[Path, Path]] = {}
        for role, cn in (("host", host_cn), ("drives", drives_cn)):
            cert, key = _leaf(cn, names, ca_key, ca_name, now)
            files[role] = (directory / f"{role}.pem", directory / f"{role}.key")
            _write_private(files[role][0], cert)
            _write_private(files[role][1], key)
    except OSError as e:
        raise CredentialsError(f"cannot create TLS credentials in {directory}: {e}") from e
    return DeploymentCredentials(
        directory=directory,
        host=TlsFiles(ca_path, *files["host"], peer_cn=drives_cn),
        drives=TlsFiles(ca_path, *files["drives"], peer_cn=host_cn),
    )


def add_tls_arguments(parser: argparse.ArgumentParser, peer_cn: str) -> None:
    """``--tls-ca/--tls-cert/--tls-key/--tls-peer-cn`` for a command that opens the bus (arm, gateway)."""
    g = parser.add_argument_group("mutual TLS (all three files, or none)")
    g.add_argument("--tls-ca", type=Path, help="CA certificate (PEM) the peer's certificate must chain to")
    g.add_argument("--tls-cert", type=Path, help="this side's certificate (PEM)")
    g.add_argument("--tls-key", type=Path, help="this side's private key (PEM, mode 0600)")
    g.add_argument("--tls-peer-cn", default=peer_cn, help=f"common name the peer must carry (default {peer_cn})")


def tls_from_args(args: argparse.Namespace) -> TlsFiles | None:
    """The ``TlsFiles`` those arguments name, checked; None when none was given."""
    given = [args.tls_ca, args.tls_cert, args.tls_key]
    if not any(given):
        return None
    if not all(given):
        raise CredentialsError("give --tls-ca, --tls-cert and --tls-key together")
    return TlsFiles(args.tls_ca, args.tls_cert, args.tls_key, args.tls_peer_cn).check()


def tls_arguments(files: TlsFiles) -> list[str]:
    """The command-line arguments ``tls_from_args`` reads back as ``files``."""
    return [
        "--tls-ca", str(files.ca), "--tls-cert", str(files.certificate),
        "--tls-key", str(files.private_key), "--tls-peer-cn", files.peer_cn,
    ]  # fmt: skip
