"""comms.private_file.write_private_file, the one writer of the swarm's secrets (signing
passphrases, TLS private keys): mode 0600 whatever was there, replaced only when asked,
never written through a symbolic link."""

from __future__ import annotations

import os
import stat

import pytest

from comms.mavlink_signing import read_passphrase_file, write_passphrase_file
from comms.private_file import write_private_file


def mode_of(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_new_file_is_private_to_its_owner_and_holds_the_bytes(tmp_path):
    p = write_private_file(tmp_path / "k.key", b"secret\n", replace=False)
    assert p.read_bytes() == b"secret\n"
    assert mode_of(p) == 0o600


def test_replacing_narrows_a_wider_mode_and_truncates(tmp_path):
    p = tmp_path / "k.key"
    p.write_bytes(b"a much longer old content")
    os.chmod(p, 0o644)
    write_private_file(p, b"new", replace=True)
    assert p.read_bytes() == b"new"
    assert mode_of(p) == 0o600


def test_without_replace_an_existing_file_is_left_alone(tmp_path):
    p = tmp_path / "k.key"
    write_private_file(p, b"first", replace=False)
    with pytest.raises(FileExistsError):
        write_private_file(p, b"second", replace=False)
    assert p.read_bytes() == b"first"


def test_a_symbolic_link_is_refused_and_its_target_untouched(tmp_path):
    target = tmp_path / "elsewhere"
    target.write_bytes(b"keep")
    link = tmp_path / "k.key"
    link.symlink_to(target)
    with pytest.raises(OSError):
        write_private_file(link, b"secret", replace=True)
    assert target.read_bytes() == b"keep"


def test_the_passphrase_writer_uses_it_and_the_reader_accepts_the_file(tmp_path):
    p = write_passphrase_file(tmp_path / "a.passphrase", "correct horse battery staple")
    assert mode_of(p) == 0o600
    assert read_passphrase_file(p) == "correct horse battery staple"
