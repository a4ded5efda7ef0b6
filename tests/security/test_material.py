"""What `services.security.ensure` writes into a secured rig's directory, and what it does when
the directory is used again (no zenoh session is opened here)."""

from __future__ import annotations

import json
import re
import stat
from pathlib import Path

import pytest
import zenoh
from cryptography import x509

from services import security

ROLES = ("sim", "controller", "ui", "leader", "observer", "replay")


def files(d: security.SecureDir) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.root.iterdir())}


def san(d: security.SecureDir) -> set[str]:
    cert = x509.load_pem_x509_certificate(d.router_cert.read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    return {str(n.value) for n in names}


def test_first_use_writes_every_file_private_ones_for_the_owner_only(tmp_path: Path) -> None:
    written: list[str] = []
    d = security.ensure(tmp_path / "rig", "tls/127.0.0.1:7447", say=written.append)
    expected = {"ca.pem", "ca.key", "router.pem", "router.key", "users.txt", "router.json5",
                *(f"{r}.json5" for r in ROLES)}
    assert set(files(d)) == expected and len(written) == len(expected)
    assert stat.S_IMODE(d.root.stat().st_mode) == 0o700
    for name in ("ca.key", "router.key", "users.txt", *(f"{r}.json5" for r in ROLES)):
        assert stat.S_IMODE((d.root / name).stat().st_mode) == 0o600, name
    users = security.read_users(d.users)
    assert list(users) == list(ROLES) and len(set(users.values())) == len(ROLES)
    assert all(len(p) >= 32 for p in users.values())  # 24 random bytes, URL-safe base64


def test_each_role_file_is_a_complete_zenoh_client_configuration(tmp_path: Path) -> None:
    d = security.ensure(tmp_path, "tls/127.0.0.1:7447")
    users = security.read_users(d.users)
    for role in ROLES:
        conf = zenoh.Config.from_file(str(d.role_config(role)))
        assert json.loads(conf.get_json("mode")) == "client"
        assert json.loads(conf.get_json("connect/endpoints")) == ["tls/127.0.0.1:7447"]
        assert json.loads(conf.get_json("transport/link/tls/root_ca_certificate")) == str(d.ca_cert)
        auth = json.loads(conf.get_json("transport/auth/usrpwd"))
        assert (auth["user"], auth["password"]) == (role, users[role])
    router = zenoh.Config.from_file(str(d.router_config))
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"
    assert json.loads(router.get_json("transport/auth/usrpwd/dictionary_file")) == str(d.users)


def test_the_router_certificate_is_signed_by_the_ca_for_loopback_and_the_listen_host(tmp_path: Path) -> None:
    d = security.ensure(tmp_path, "tls/192.0.2.7:7447")
    ca = x509.load_pem_x509_certificate(d.ca_cert.read_bytes())
    x509.load_pem_x509_certificate(d.router_cert.read_bytes()).verify_directly_issued_by(ca)
    assert {"localhost", "127.0.0.1", "::1", "192.0.2.7"} <= san(d)
    assert json.loads(zenoh.Config.from_file(str(d.role_config("ui"))).get_json("connect/endpoints")) == \
        ["tls/192.0.2.7:7447"]


def test_a_second_use_changes_nothing(tmp_path: Path) -> None:
    d = security.ensure(tmp_path, "tls/127.0.0.1:7447")
    before = files(d)
    written: list[str] = []
    security.ensure(tmp_path, "tls/127.0.0.1:7447", say=written.append)
    assert written == [] and files(d) == before


def test_a_new_listen_host_keeps_the_ca_and_passwords_and_makes_a_router_certificate_for_it(tmp_path: Path) -> None:
    d = security.ensure(tmp_path, "tls/127.0.0.1:7447")
    before = files(d)
    security.ensure(tmp_path, "tls/[::]:7500")
    after = files(d)
    assert {k for k in before if before[k] != after[k]} == {"router.pem", "router.key", "router.json5",
                                                           *(f"{r}.json5" for r in ROLES)}
    assert json.loads(zenoh.Config.from_file(str(d.role_config("sim"))).get_json("connect/endpoints")) == \
        ["tls/[::1]:7500"]  # a wildcard listen: clients here connect over loopback


def test_a_role_without_a_password_gets_one_and_others_keep_theirs(tmp_path: Path) -> None:
    d = security.ensure(tmp_path)
    users = security.read_users(d.users)
    d.users.write_text(f"sim:{users['sim']}\nextra:kept\n")
    security.ensure(tmp_path)
    again = security.read_users(d.users)
    assert again["sim"] == users["sim"] and again["extra"] == "kept"
    assert again["leader"] != users["leader"]
    assert users["leader"] not in d.role_config("leader").read_text()


@pytest.mark.parametrize(("spoil", "words"), [
    (lambda d: d.ca_key.unlink(), "ca.key is missing beside"),
    (lambda d: d.ca_cert.unlink(), "ca.pem is missing beside"),
    (lambda d: d.ca_key.chmod(0o644), "ca.key: readable by others (mode 0644)"),
    (lambda d: d.users.chmod(0o640), "users.txt: readable by others (mode 0640)"),
    (lambda d: d.users.write_text("sim:a\nno-colon\n"), "users.txt:2: expected a `user:password` line"),
    (lambda d: d.users.write_text("sim:a\nsim:b\n"), "users.txt:2: user 'sim' appears twice"),
    (lambda d: d.ca_cert.write_text("junk"), "ca.pem: not a PEM certificate"),
    (lambda d: d.ca_key.write_bytes(d.router_key.read_bytes()), "ca.key is not the key of"),
])
def test_a_damaged_directory_is_refused_with_the_file_and_the_reason(tmp_path: Path, spoil, words: str) -> None:
    d = security.ensure(tmp_path)
    spoil(d)
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        security.ensure(tmp_path)


def test_a_file_in_place_of_the_directory_is_refused(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match="--secure: .* exists and is not a directory"):
        security.ensure(tmp_path / "f")


def test_the_access_control_names_every_role_and_denies_by_default() -> None:
    acl = security.access_control()
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    assert [s["usernames"] for s in acl["subjects"]] == [[r] for r in ROLES]
    rules = {r["id"] for r in acl["rules"]}
    assert all(set(p["rules"]) <= rules for p in acl["policies"])
    assert all(r["permission"] == "allow" for r in acl["rules"])  # nothing beyond the roles' own grants


def test_protocol_readme_states_the_roles_as_they_are() -> None:
    """Its roles table is what other-language clients read: each row as `ROLES` has it."""
    text = (Path(__file__).resolve().parents[2] / "protocol" / "README.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 6 and re.fullmatch(r"`\w+`", cells[0]) and cells[0].strip("`") in ROLES:
            rows[cells[0].strip("`")] = [set(re.findall(r"`([^`]+)`", c)) for c in cells[2:]]
    assert {r.name: [set(r.put), set(r.query), set(r.answer), set(r.token)] for r in security.ROLES} == rows
