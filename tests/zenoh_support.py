"""Test certificates for the secured Zenoh tests, laid out as shoal/keys.py lays them out.

Until ``shoal.keys`` is on the branch, :func:`make_keys` mints a CA and one certificate
per identity with the ``cryptography`` package (CN = the identity, SAN localhost and
127.0.0.1, EKU server + client auth, keys as PKCS#8 PEM, mode 0600).
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import os
import socket
from dataclasses import dataclass
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class TestKeys:
    root: Path
    ids: tuple[int, ...]

    def zenoh_ca(self) -> Path:
        return self.root / "zenoh" / "ca.pem"

    def zenoh_cert(self, name: str) -> Path:
        return self.root / "zenoh" / f"{name}.pem"

    def zenoh_key(self, name: str) -> Path:
        return self.root / "zenoh" / f"{name}.key"

    def aircraft_ids(self) -> list[int]:
        return list(self.ids)


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key) -> None:
    from cryptography.hazmat.primitives import serialization

    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _cert(subject_cn: str, key, issuer_cn: str, issuer_key, ca: bool):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = _dt.datetime.now(_dt.timezone.utc)
    b = (x509.CertificateBuilder()
         .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject_cn)]))
         .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer_cn)]))
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - _dt.timedelta(minutes=5)).not_valid_after(now + _dt.timedelta(days=30))
         .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if ca:
        b = b.add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                          content_commitment=False, key_encipherment=False,
                                          data_encipherment=False, key_agreement=False,
                                          encipher_only=False, decipher_only=False), critical=True)
    else:
        b = (b.add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                          x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                             critical=False)
             .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                   ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
    return b.sign(issuer_key, hashes.SHA256())


def make_keys(root: Path, ids, *, ca_cn: str = "shoal swarm CA", extra_names=()) -> TestKeys:
    """A CA and certificates for "launcher", "aircraft-K" for K in ids, and ``extra_names``."""
    from cryptography.hazmat.primitives import serialization

    z = Path(root) / "zenoh"
    z.mkdir(parents=True, exist_ok=True)
    ca_key = _key()
    (z / "ca.pem").write_bytes(_cert(ca_cn, ca_key, ca_cn, ca_key, True).public_bytes(serialization.Encoding.PEM))
    _write_key(z / "ca.key", ca_key)
    for name in ["launcher", *(f"aircraft-{k}" for k in ids), *extra_names]:
        k = _key()
        (z / f"{name}.pem").write_bytes(_cert(name, k, ca_cn, ca_key, False).public_bytes(serialization.Encoding.PEM))
        _write_key(z / f"{name}.key", k)
    return TestKeys(Path(root), tuple(ids))
