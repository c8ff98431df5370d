"""A swarm's key material: MAVLink signing passphrases and Zenoh TLS identities.

    shoal keys DIR --aircraft N [--host NAME ...] [--force]
    shoal keys DIR --ids 0,2,5

Layout of DIR (mode 0700; every secret 0600)::

    mavlink/aircraft-K.passphrase   one line: aircraft K's MAVLink 2 signing passphrase.
                                    The 32-byte key is SHA-256 of it (as MAVProxy's
                                    ``signing setup PASSPHRASE`` derives it), so MAVProxy or
                                    a ground station can join the signed link with it.
    zenoh/ca.pem, zenoh/ca.key      the swarm's own certificate authority (the key is only
                                    needed to issue more identities: keep it off the aircraft)
    zenoh/NAME.pem, zenoh/NAME.key  one TLS identity per party, certificate common name NAME:
                                    ``launcher`` (the Zenoh router of ``shoal swarm`` / SITL,
                                    the only publisher of the clock and launch keys) and
                                    ``aircraft-K`` (aircraft K's companion or SITL host)

Each certificate is signed by the CA. The launcher's is valid for both ends of a TLS link
(server and client authentication) with subject alternative names ``localhost``,
``127.0.0.1`` and any ``--host`` given (the names the router is reached by); an
aircraft's is for client authentication only and names no host, so an aircraft's key
cannot serve as the router (the companions check the router's name). Keys are ECDSA P-256.

What goes on aircraft K: ``ca.pem``, ``aircraft-K.pem``, ``aircraft-K.key`` and its
passphrase; nothing else (see docs/security.md).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from comms import zenoh_acl
from comms.private_file import write_private_file
from comms.zenoh_acl import LAUNCHER  # the identities' names: one home, the ACL's
from shoal.errors import ShoalError

CA = "ca"
#: certificates' validity, days
VALID_DAYS = 3 * 365
_PASSPHRASE_BYTES = 24  # 192 bits of randomness, written as 32 URL-safe characters


class KeyMaterialError(ShoalError):
    """Key material missing, malformed or readable by others."""


def aircraft_name(aid: int) -> str:
    """The identity (certificate common name, file stem) of aircraft ``aid``."""
    if not isinstance(aid, int) or aid < 0:
        raise KeyMaterialError(f"aircraft id must be an integer >= 0, got {aid!r}")
    return zenoh_acl.aircraft_name(aid)


def _check_private(path: Path) -> None:
    try:
        st = path.lstat()
    except FileNotFoundError:
        raise KeyMaterialError(f"{path}: missing (make the keys with `shoal keys`)") from None
    if stat.S_ISLNK(st.st_mode):
        raise KeyMaterialError(f"{path}: is a symbolic link; key files must be regular files")
    if not stat.S_ISREG(st.st_mode):
        raise KeyMaterialError(f"{path}: not a regular file")
    if st.st_mode & 0o077:
        raise KeyMaterialError(f"{path}: readable by group or others (mode {stat.S_IMODE(st.st_mode):04o}); "
                        f"run `chmod 600 {path}`")


@dataclass(frozen=True)
class KeyStore:
    """Paths into one key directory (see the module docstring for the layout)."""

    root: Path

    def passphrase_file(self, aid: int) -> Path:
        return self.root / "mavlink" / f"{aircraft_name(aid)}.passphrase"

    def passphrase(self, aid: int) -> str:
        """Aircraft ``aid``'s signing passphrase; refuses a file others can read."""
        return read_passphrase(self.passphrase_file(aid))

    def zenoh_ca(self) -> Path:
        return self.root / "zenoh" / f"{CA}.pem"

    def zenoh_cert(self, name: str) -> Path:
        return self.root / "zenoh" / f"{name}.pem"

    def zenoh_key(self, name: str) -> Path:
        """The private key of identity ``name``; checked to be private to its owner."""
        p = self.root / "zenoh" / f"{name}.key"
        _check_private(p)
        return p

    def aircraft_ids(self) -> list[int]:
        ids = []
        for p in (self.root / "mavlink").glob("aircraft-*.passphrase"):
            stem = p.name[len("aircraft-"):-len(".passphrase")]
            if stem.isascii() and stem.isdigit():
                ids.append(int(stem))
        return sorted(ids)


def read_passphrase(path: Path) -> str:
    """A passphrase file's one line (surrounding whitespace stripped): the one reader of
    :func:`comms.mavlink_signing.read_passphrase_file` (opened without following links,
    checked on the open file: private to its owner, one ASCII line, at most 1 kB)."""
    from comms.mavlink_signing import SigningError, read_passphrase_file

    if not os.path.lexists(path):
        raise KeyMaterialError(f"{path}: missing (make the keys with `shoal keys`)")
    try:
        return read_passphrase_file(path)
    except SigningError as exc:
        raise KeyMaterialError(str(exc)) from None


def _write_private(path: Path, data: bytes, force: bool) -> None:
    """One secret of the key store, mode 0600 (:func:`comms.private_file.write_private_file`);
    an existing one is replaced only with ``force``."""
    try:
        write_private_file(path, data, replace=force)
    except FileExistsError:
        raise KeyMaterialError(f"{path}: exists (use --force to replace every key in {path.parent.parent})") from None


def _private_dir(path: Path) -> None:
    """``path`` as a directory private to its owner (0700), never through a symbolic link:
    created, or opened with O_NOFOLLOW and its mode set on the open directory."""
    if path.is_symlink():
        raise KeyMaterialError(f"{path}: is a symbolic link; refusing to write keys through it")
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0))
    except OSError as exc:
        raise KeyMaterialError(f"{path}: cannot make the key directory: {exc.strerror or exc}") from None
    try:
        if os.fstat(fd).st_uid != os.getuid():
            raise KeyMaterialError(f"{path}: owned by another user; refusing to keep keys in it")
        os.fchmod(fd, 0o700)
    finally:
        os.close(fd)


def _clear(path: Path) -> None:
    """Remove the key files of an earlier ``shoal keys`` from ``path`` (links removed, never
    followed), so ``--force`` leaves no identity of an aircraft no longer listed."""
    for p in path.iterdir():
        if p.suffix in (".passphrase", ".pem", ".key", ".tmp"):
            p.unlink()


def _names(ids) -> list[str]:
    return [LAUNCHER] + [aircraft_name(i) for i in ids]


def create_keys(root: Path, aircraft_ids, *, hosts=(), force: bool = False) -> KeyStore:
    """Create a key directory for aircraft ``aircraft_ids``: a passphrase each, a CA, and a
    TLS identity for the launcher and each aircraft. Refuses to overwrite unless ``force``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    ids = sorted(set(int(i) for i in aircraft_ids))
    if not ids:
        raise KeyMaterialError("no aircraft ids given")
    if len(ids) > 10000:
        raise KeyMaterialError(f"{len(ids)} aircraft: at most 10000 identities per key directory")
    root = Path(root)
    ks = KeyStore(root)
    if not force and (root / "zenoh" / f"{CA}.pem").exists():
        raise KeyMaterialError(f"{root}: holds keys already (use --force to replace them all)")
    _private_dir(root)
    _private_dir(root / "mavlink")
    _private_dir(root / "zenoh")
    if force:
        _clear(root / "mavlink")
        _clear(root / "zenoh")

    for i in ids:
        _write_private(ks.passphrase_file(i), (secrets.token_urlsafe(_PASSPHRASE_BYTES) + "\n").encode(), force)

    pem_key = dict(encoding=serialization.Encoding.PEM, format=serialization.PrivateFormat.PKCS8,
                   encryption_algorithm=serialization.NoEncryption())
    now = datetime.datetime.now(datetime.timezone.utc) - datetime.timedelta(minutes=5)
    until = now + datetime.timedelta(days=VALID_DAYS)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "shoal swarm CA")])
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now).not_valid_after(until)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                            key_encipherment=False, data_encipherment=False,
                                            key_agreement=False, key_cert_sign=True, crl_sign=True,
                                            encipher_only=False, decipher_only=False), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
               .sign(ca_key, hashes.SHA256()))
    _write_private(root / "zenoh" / f"{CA}.key", ca_key.private_bytes(**pem_key), force)
    _write_public(ks.zenoh_ca(), ca_cert.public_bytes(serialization.Encoding.PEM))

    sans: list[x509.GeneralName] = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    for h in hosts:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(str(h)))
    for name in _names(ids):
        key = ec.generate_private_key(ec.SECP256R1())
        b = (x509.CertificateBuilder()
             .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
             .issuer_name(ca_name).public_key(key.public_key())
             .serial_number(x509.random_serial_number()).not_valid_before(now).not_valid_after(until)
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                            critical=False))
        if name == LAUNCHER:  # the router: a TLS server under the names it is reached by, and a client
            b = (b.add_extension(x509.SubjectAlternativeName(sans), critical=False)
                 .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                       ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
        else:  # an aircraft: a client only, with no host names, so it cannot pose as the router
            b = b.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        cert = b.sign(ca_key, hashes.SHA256())
        _write_private(root / "zenoh" / f"{name}.key", key.private_bytes(**pem_key), force)
        _write_public(ks.zenoh_cert(name), cert.public_bytes(serialization.Encoding.PEM))
    return ks


def _write_public(path: Path, data: bytes) -> None:
    if path.is_symlink():
        raise KeyMaterialError(f"{path}: is a symbolic link; refusing to write through it")
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def open_keys(root: Path, aircraft_ids=None) -> KeyStore:
    """An existing key directory, checked: the CA certificate present, the directory not
    open to others, and (for ``aircraft_ids``) each aircraft's passphrase private."""
    root = Path(root)
    if not root.is_dir():
        raise KeyMaterialError(f"{root}: no such key directory (make one with `shoal keys {root} --aircraft N`)")
    mode = stat.S_IMODE(root.stat().st_mode)
    if mode & 0o077:
        raise KeyMaterialError(f"{root}: key directory open to group or others (mode {mode:04o}); run `chmod 700 {root}`")
    ks = KeyStore(root)
    if not ks.zenoh_ca().is_file():
        raise KeyMaterialError(f"{ks.zenoh_ca()}: missing (make the keys with `shoal keys`)")
    for i in aircraft_ids or ():
        ks.passphrase(i)
    return ks


def parse_ids(text: str) -> list[int]:
    """``"0,2,5"`` or ``"0-4"`` (or a mix) as a sorted list of ids."""
    ids: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if b < a or b - a > 10000:
                    raise ValueError
                ids.update(range(a, b + 1))
            else:
                ids.add(int(part))
        except ValueError:
            raise KeyMaterialError(f"--ids: {part[:40]!r} is not an id or a range A-B") from None
    if any(i < 0 for i in ids):
        raise KeyMaterialError("--ids: ids must be >= 0")
    return sorted(ids)


def main_keys(root: Path, ids, hosts=(), force: bool = False) -> int:
    """``shoal keys``: create the directory and say what goes where."""
    try:
        ks = create_keys(root, ids, hosts=hosts, force=force)
    except OSError as exc:  # a file system that refuses (permissions, a full disk): named, not a traceback
        raise KeyMaterialError(f"{root}: cannot write the keys: {exc.strerror or exc}") from None
    print(f"keys for {len(ids)} aircraft (ids {ids[0]}..{ids[-1]}) and the launcher in {ks.root}")
    print(f"  MAVLink signing passphrases: {ks.root / 'mavlink'}/aircraft-K.passphrase (mode 0600)")
    print(f"  Zenoh TLS: CA {ks.zenoh_ca()}, identities {ks.root / 'zenoh'}/NAME.pem + NAME.key")
    print("  aircraft K needs: zenoh/ca.pem, zenoh/aircraft-K.pem, zenoh/aircraft-K.key and its passphrase;")
    print("  keep zenoh/ca.key on the ground (it issues identities)")
    return 0
