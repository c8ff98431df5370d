"""shoal keys: the key directory's layout, its file modes, and certificates that verify."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from shoal.keys import KeyMaterialError, aircraft_name, create_keys, open_keys, parse_ids, read_passphrase


def _mode(p) -> int:
    return stat.S_IMODE(os.lstat(p).st_mode)


def test_every_secret_is_private_to_its_owner_and_every_certificate_public(tmp_path):
    ks = create_keys(tmp_path / "k", [0, 1, 4])
    assert _mode(ks.root) == 0o700
    assert _mode(ks.root / "mavlink") == 0o700 and _mode(ks.root / "zenoh") == 0o700
    for i in (0, 1, 4):
        assert _mode(ks.passphrase_file(i)) == 0o600
        assert _mode(ks.zenoh_key(aircraft_name(i))) == 0o600
        assert _mode(ks.zenoh_cert(aircraft_name(i))) == 0o644
    assert _mode(ks.root / "zenoh" / "ca.key") == 0o600
    assert ks.aircraft_ids() == [0, 1, 4]


def test_passphrases_are_distinct_random_and_one_line(tmp_path):
    ks = create_keys(tmp_path / "k", range(20))
    ps = [ks.passphrase(i) for i in range(20)]
    assert len(set(ps)) == 20
    assert all(len(p) >= 32 and p.strip() == p and "\n" not in p for p in ps)


def test_each_certificate_is_signed_by_the_ca_with_its_own_common_name(tmp_path):
    ks = create_keys(tmp_path / "k", [0, 1], hosts=("10.0.0.7", "gcs.local"))
    ca = x509.load_pem_x509_certificate(ks.zenoh_ca().read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for name in ("launcher", "aircraft-0", "aircraft-1"):
        cert = x509.load_pem_x509_certificate(ks.zenoh_cert(name).read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        assert cert.issuer == ca.subject
        # the signature really is the CA's (raises InvalidSignature otherwise)
        ca.public_key().verify(cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(cert.signature_hash_algorithm))
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.CLIENT_AUTH in eku
        if name == "launcher":  # the router: a server under the names it is reached by
            assert ExtendedKeyUsageOID.SERVER_AUTH in eku
            san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
            assert {"localhost", "gcs.local"} <= set(san.get_values_for_type(x509.DNSName))
            assert {"127.0.0.1", "10.0.0.7"} <= {str(a) for a in san.get_values_for_type(x509.IPAddress)}
        else:  # an aircraft cannot pose as the router
            assert ExtendedKeyUsageOID.SERVER_AUTH not in eku
            with pytest.raises(x509.ExtensionNotFound):
                cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)


def test_openssl_agrees_that_the_chain_verifies(tmp_path):
    ks = create_keys(tmp_path / "k", [3])
    r = subprocess.run(["openssl", "verify", "-CAfile", str(ks.zenoh_ca()), str(ks.zenoh_cert("aircraft-3"))],
                       capture_output=True, text=True)
    if r.returncode == 127:
        pytest.skip("openssl is not installed: the chain is checked by test above with cryptography only")
    assert r.returncode == 0 and ": OK" in r.stdout, r.stdout + r.stderr


def test_existing_keys_are_not_overwritten_without_force(tmp_path):
    ks = create_keys(tmp_path / "k", [0])
    before = ks.passphrase(0)
    with pytest.raises(KeyMaterialError, match="--force"):
        create_keys(tmp_path / "k", [0])
    assert ks.passphrase(0) == before
    create_keys(tmp_path / "k", [0], force=True)
    assert ks.passphrase(0) != before


def test_a_key_readable_by_others_or_a_symlink_is_refused(tmp_path):
    ks = create_keys(tmp_path / "k", [0])
    os.chmod(ks.passphrase_file(0), 0o644)
    with pytest.raises(KeyMaterialError, match="chmod 600"):
        ks.passphrase(0)
    os.chmod(ks.passphrase_file(0), 0o600)
    link = tmp_path / "link.passphrase"
    link.symlink_to(ks.passphrase_file(0))
    with pytest.raises(KeyMaterialError, match="symbolic link"):
        read_passphrase(link)
    os.chmod(ks.root, 0o755)
    with pytest.raises(KeyMaterialError, match="chmod 700"):
        open_keys(ks.root)


def test_passphrase_files_must_hold_one_short_line(tmp_path):
    for i, data in enumerate([b"", b"\n", b"two\nlines\n", b"x" * 2000, b"\xff\xfe"]):
        p = tmp_path / f"p{i}"
        p.write_bytes(data)
        os.chmod(p, 0o600)
        with pytest.raises(KeyMaterialError):
            read_passphrase(p)


def test_open_keys_names_what_is_missing(tmp_path):
    with pytest.raises(KeyMaterialError, match="shoal keys"):
        open_keys(tmp_path / "nowhere")
    ks = create_keys(tmp_path / "k", [0])
    with pytest.raises(KeyMaterialError, match="aircraft-5.passphrase: missing"):
        open_keys(ks.root, [5])


def test_id_lists(tmp_path):
    assert parse_ids("0,2,5") == [0, 2, 5]
    assert parse_ids("0-3,7") == [0, 1, 2, 3, 7]
    for bad in ("x", "3-1", "-1", "0-999999"):
        with pytest.raises(KeyMaterialError):
            parse_ids(bad)


def test_the_command_line_makes_a_directory_and_refuses_to_redo_it(tmp_path):
    cmd = [sys.executable, "-m", "shoal.cli", "keys", str(tmp_path / "k"), "--aircraft", "2"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "k" / "mavlink" / "aircraft-1.passphrase").is_file()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--force" in r.stderr and "Traceback" not in r.stderr


def test_shoal_fly_without_keys_or_insecure_is_refused_before_it_touches_anything(tmp_path):
    r = subprocess.run([sys.executable, "-m", "shoal.cli", "fly",
                        str(Path(__file__).parents[1] / "scenarios" / "arduplane_ellipse.toml"), "--id", "0",
                        "--autopilot", "udpout:127.0.0.1:9"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--keys DIR" in r.stderr and "--insecure" in r.stderr


def test_force_removes_the_identities_of_aircraft_no_longer_listed(tmp_path):
    create_keys(tmp_path / "k", range(5))
    ks = create_keys(tmp_path / "k", [0, 1], force=True)
    assert ks.aircraft_ids() == [0, 1]
    assert not ks.zenoh_cert("aircraft-4").exists() and not ks.passphrase_file(4).exists()


def test_a_key_directory_that_is_a_symlink_is_refused(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "k").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(KeyMaterialError, match="symbolic link"):
        create_keys(tmp_path / "k", [0])
    assert list((tmp_path / "elsewhere").iterdir()) == []
