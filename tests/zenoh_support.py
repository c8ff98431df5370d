"""Helpers for the secured Zenoh tests: free ports, sessions with or without an identity,
and a certificate of the swarm's CA under a name outside the roster."""

from __future__ import annotations

import datetime as _dt
import ipaddress
import json
import os
import socket
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def raw_client(endpoint: str, *, ca: Path | None = None, cert: Path | None = None, key: Path | None = None):
    """A zenoh.Config of a client built by hand (to try what ZenohConfig refuses to build)."""
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    tls = {}
    if ca is not None:
        tls["root_ca_certificate"] = str(ca)
    if cert is not None:
        # a connecting session presents its certificate only with enable_mtls (zenoh 1.10)
        tls.update(connect_certificate=str(cert), connect_private_key=str(key), enable_mtls=True)
    if tls:
        c.insert_json5("transport/link/tls", json.dumps(tls))
    return c


def issue_identity(store, name: str) -> tuple[Path, Path]:
    """A certificate with common name ``name`` signed by ``store``'s CA (e.g. a name the
    ACL does not know); returns (certificate, key) paths."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    z = Path(store.root) / "zenoh"
    ca_key = serialization.load_pem_private_key((z / "ca.key").read_bytes(), None)
    ca_cert = x509.load_pem_x509_certificate(store.zenoh_ca().read_bytes())
    key = ec.generate_private_key(ec.SECP256R1())
    now = _dt.datetime.now(_dt.timezone.utc) - _dt.timedelta(minutes=5)
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now)
            .not_valid_after(now + _dt.timedelta(days=2))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    cp, kp = z / f"{name}.pem", z / f"{name}.key"
    cp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    fd = os.open(kp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption()))
    return cp, kp
