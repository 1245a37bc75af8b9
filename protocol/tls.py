"""A run's own certificate authority, for secure runs across hosts (``ail acl --tls``).

Passwords (Zenoh ``usrpwd``) and payloads cross a ``tcp/`` link in clear, and nothing
tells an agent that the router it logs in to is the run's world. :func:`write_certificates`
makes one self-signed CA per run and signs with it

- the world's (router's) server certificate, whose subjectAltName is the host the
  clients connect to (an IP address or a DNS name): a client checks it against its
  ``tls/HOST:PORT`` endpoint and trusts no other root, so it talks to the run's router
  or to nobody;
- one client certificate per other process (agents, watcher) whose common name is the
  process's user name: with ``enable_mtls`` the router refuses a client without a
  certificate of the run's CA, and its access control can bind each subject to the
  certificate's name as well as to the login (:func:`protocol.acl.access_control`).

The CA's private key is never written: it signs the certificates in memory and is
dropped, so nobody (whoever reads the output folder included) can mint another
certificate of the run. A run with another set of processes is a new ``ail acl`` (the
router's user dictionary and access control are fixed when it starts, anyway).

Keys are EC P-256 by default (the most widely supported kind); Ed25519 and RSA-2048
also work with Zenoh's rustls (tests/test_tls.py opens sessions with each).
"""

from __future__ import annotations

import datetime
import ipaddress
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal, get_args

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec, ed25519, rsa
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from protocol.acl import private_folder, write_exact
from protocol.errors import InvalidValueError

__all__ = ["KEY_TYPES", "KeyType", "RunCertificates", "san_for_host", "write_certificates"]

KeyType = Literal["ec-p256", "ed25519", "rsa-2048"]
KEY_TYPES: Final[tuple[str, ...]] = get_args(KeyType)
VALID_DAYS: Final = 365
"""How long the certificates are valid (Zenoh checks validity when a link opens)."""
CLOCK_SKEW: Final = datetime.timedelta(hours=1)
"""Valid from an hour ago: another host's clock may be behind this one's."""
CA_FILE: Final = "ca.crt"

PrivateKey = ec.EllipticCurvePrivateKey | ed25519.Ed25519PrivateKey | rsa.RSAPrivateKey


@dataclass(frozen=True)
class RunCertificates:
    """Where :func:`write_certificates` put things: the CA's certificate (every process
    trusts it), and each process's certificate and private key."""

    ca: Path
    certificates: dict[str, tuple[Path, Path]]
    """user name -> (certificate, private key); the server's under its own name."""


def _new_key(key_type: KeyType) -> PrivateKey:
    if key_type == "ec-p256":
        return ec.generate_private_key(ec.SECP256R1())
    if key_type == "ed25519":
        return ed25519.Ed25519PrivateKey.generate()
    if key_type == "rsa-2048":
        return rsa.generate_private_key(public_exponent=65537, key_size=2048)
    raise InvalidValueError("certificates", "key_type", f"one of {KEY_TYPES}", key_type)


def _name(common_name: str) -> x509.Name:
    return x509.Name([
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "active-imitation"),
        x509.NameAttribute(NameOID.COMMON_NAME, common_name),
    ])  # fmt: skip


def _usage(*, ca: bool, rsa_key: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=True, content_commitment=False,
        key_encipherment=rsa_key and not ca,  # RSA key exchange; EC and Ed25519 only sign
        data_encipherment=False, key_agreement=False, key_cert_sign=ca, crl_sign=ca,
        encipher_only=False, decipher_only=False,
    )  # fmt: skip


def san_for_host(host: str) -> x509.GeneralName:
    """The subjectAltName entry a client checks against ``host`` (the ``HOST`` of its
    ``tls/HOST:PORT`` endpoint, IPv6 in brackets or not): an IP address or a DNS name."""
    bare = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        return x509.IPAddress(ipaddress.ip_address(bare))
    except ValueError:
        return x509.DNSName(bare.lower())  # DNS names compare case-insensitively


def _sign(
    subject: str,
    key: PrivateKey,
    issuer: tuple[x509.Name, PrivateKey],
    *,
    ca: bool = False,
    usage: x509.ObjectIdentifier | None = None,
    alt_names: Iterable[x509.GeneralName] = (),
) -> x509.Certificate:
    now = datetime.datetime.now(datetime.UTC)
    issuer_name, issuer_key = issuer
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(subject))
        .issuer_name(issuer_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - CLOCK_SKEW)
        .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), critical=True)
        .add_extension(_usage(ca=ca, rsa_key=isinstance(key, rsa.RSAPrivateKey)), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )
    if not ca:
        aki = x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key())
        builder = builder.add_extension(aki, critical=False)
    if usage is not None:  # a server certificate cannot log in as a client, nor back
        builder = builder.add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
    if names := list(alt_names):
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
    digest = None if isinstance(issuer_key, ed25519.Ed25519PrivateKey) else hashes.SHA256()
    return builder.sign(issuer_key, digest)


def _pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _pem_key(key: PrivateKey) -> bytes:
    return key.private_bytes(  # PKCS#8, the one PEM form every key type has
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),  # a process starts unattended: no passphrase
    )


def write_certificates(
    directory: Path,
    run: str,
    server: str,
    server_host: str,
    clients: Iterable[str],
    *,
    key_type: KeyType = "ec-p256",
) -> RunCertificates:
    """A fresh CA for ``run`` and the certificates it signs, written into ``directory``.

    ``server`` (the router's name, its certificate's common name) gets a server
    certificate for ``server_host``; every name of ``clients`` a client certificate with
    that common name. Files: ``ca.crt``, ``NAME.crt`` (PEM, mode 0644: public) and
    ``NAME.key`` (PKCS#8 PEM, unencrypted, mode 0600). The CA's key is not written.
    """
    private_folder(directory)
    ca_key = _new_key(key_type)
    ca_name = _name(f"ail run {run} CA")
    ca_cert = _sign(f"ail run {run} CA", ca_key, (ca_name, ca_key), ca=True)
    issuer = (ca_name, ca_key)
    ca_path = write_exact(directory / CA_FILE, _pem(ca_cert), 0o644)
    out: dict[str, tuple[Path, Path]] = {}
    roles = [(server, ExtendedKeyUsageOID.SERVER_AUTH, [san_for_host(server_host)])]
    roles += [(c, ExtendedKeyUsageOID.CLIENT_AUTH, []) for c in clients]
    for name, usage, alt_names in roles:
        key = _new_key(key_type)
        cert = _sign(name, key, issuer, usage=usage, alt_names=alt_names)
        key_path = write_exact(directory / f"{name}.key", _pem_key(key), 0o600)
        out[name] = (write_exact(directory / f"{name}.crt", _pem(cert), 0o644), key_path)
    return RunCertificates(ca_path, out)
