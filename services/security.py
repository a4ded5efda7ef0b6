"""A rig behind zenoh's own security (`cocarry up --secure DIR`, `cocarry secure-init DIR`).

The router listens on TLS with user-password authentication, and its access control denies
whatever the roles below do not allow. The services run as *clients* of the router, since zenoh
peers that talk to each other directly bypass the router's access control.

`ensure(DIR, listen)` writes into DIR, on first use, and reuses on every later one:
- `ca.pem`, `ca.key`: a certificate authority of this rig's own; clients trust it;
- `router.pem`, `router.key`: the router's certificate, signed by the CA, for the listen host and
  loopback (made again when the listen host changes or it nears its end);
- `users.txt`: the router's dictionary of `user:password` lines, one random password per role;
- `router.json5`: the router's zenoh configuration (listen endpoint, TLS, authentication, ACL);
- `<role>.json5` for every role: a complete zenoh client configuration (`zenoh.Config.from_file`
  takes it as is: endpoint, CA, user and password).
Private keys and whatever holds a password are readable by their owner only (0600), in a 0700
directory.

Roles (`ROLES`; protocol/README.md has them as a table): every role reads every key (subscribes,
asks for liveliness tokens, receives replies) and may engage the e-stop (`controller/estop`);
- `sim` puts `sim/state` and `errors/sim`, answers `sim/*`, holds `alive/sim`;
- `controller` puts `robot/command`, `controller/telemetry` and `errors/controller`, answers
  `controller/*`, holds `alive/controller`; both services may query `sim/model`;
- `ui` puts `leader/hand` and `errors/ui`, queries `sim/*` and `controller/*`, holds `alive/ui`;
- `leader` (a scripted leader) puts `leader/hand`, queries `sim/*` and `controller/*`;
- `observer` puts nothing and queries `sim/model`;
- `replay` (`cocarry replay`) puts every key and answers `sim/model`, but only on rigs named
  `replay...` (`REPLAY_RIG`): a recording republished onto a live rig would drive its robot.
Keys are the suffixes under `cocarry/<rig>/`; the rules hold for every rig on the router (the
replay role's, for the replay rigs).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import os
import re
import secrets
import socket
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from protocol.keys import (
    ALIVE,
    CONTROLLER_ESTOP,
    CONTROLLER_TELEMETRY,
    ERRORS,
    LEADER_HAND,
    REPLAY_RIG,
    ROBOT_COMMAND,
    ROOT,
    SIM_MODEL,
    SIM_STATE,
)

DEFAULT_SECURE_ENDPOINT = "tls/127.0.0.1:7447"
SIM_ANY = "sim/*"
CONTROLLER_ANY = "controller/*"

REPLAY_ROLE = "replay"  # `cocarry replay`'s role: it may put only on rigs named REPLAY_RIG...

CA_DAYS = 3650
ROUTER_CERT_DAYS = 825
RENEW_BEFORE_DAYS = 30  # a router certificate this close to its end is made again


@dataclass(frozen=True)
class Role:
    """A zenoh user of the rig, and what it may do beyond reading (key suffixes under
    `cocarry/<rig>/`)."""

    name: str
    summary: str
    put: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    answer: tuple[str, ...] = ()  # declare queryables on, and reply
    token: tuple[str, ...] = ()  # liveliness tokens
    own_rigs: str = "*"  # the rigs it may put and answer on: a zenoh key chunk (`*`: every rig)


ROLES: tuple[Role, ...] = (
    Role("sim", "the simulator service", put=(SIM_STATE, f"{ERRORS}/sim"), query=(SIM_MODEL, CONTROLLER_ESTOP),
         answer=(SIM_ANY,), token=(f"{ALIVE}/sim",)),
    Role("controller", "the controller service",
         put=(ROBOT_COMMAND, CONTROLLER_TELEMETRY, f"{ERRORS}/controller"), query=(SIM_MODEL, CONTROLLER_ESTOP),
         answer=(CONTROLLER_ANY,), token=(f"{ALIVE}/controller",)),
    Role("ui", "the web UI", put=(LEADER_HAND, f"{ERRORS}/ui"), query=(SIM_ANY, CONTROLLER_ANY),
         token=(f"{ALIVE}/ui",)),
    Role("leader", "a scripted leader (`cocarry lead`)", put=(LEADER_HAND,),
         query=(SIM_ANY, CONTROLLER_ANY)),
    Role("observer", "read only (`cocarry watch`, `cocarry record`, the launcher's readiness check)",
         query=(SIM_MODEL, CONTROLLER_ESTOP)),
    # A recording holds every service's messages: republished onto a live rig it would drive the
    # robot as sim and controller at once, so its puts are allowed only on rigs of their own; there
    # it answers `sim/model` from the recording, for a web UI to draw the robot.
    Role(REPLAY_ROLE, f"republishes a recording (`cocarry replay`) onto rigs named {REPLAY_RIG}*: every key "
         "there, and answers their sim/model",
         put=("**",), query=(SIM_MODEL, CONTROLLER_ESTOP), answer=(SIM_MODEL,), own_rigs=f"{REPLAY_RIG}$*"),
)
ROLE_NAMES = tuple(r.name for r in ROLES)

READ_DECLARE = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")  # from a reader
READ_DELIVER = ("put", "reply", "liveliness_token")  # to a reader
# to every session, the subscribers and queryables that match its publishers and queriers: zenoh
# filters on the writing side, so a publisher never told of a subscriber sends its first put only
DISCOVER = ("declare_subscriber", "declare_queryable")


def _keys(suffixes: tuple[str, ...], rigs: str = "*") -> list[str]:
    return [f"{ROOT}/{rigs}/{s}" for s in suffixes]


def access_control(roles: tuple[Role, ...] = ROLES) -> dict[str, Any]:
    """zenoh's `access_control` section for `roles`: deny by default; each role, identified by
    its user name, allowed what its `Role` says and to read everything."""
    everything = [f"{ROOT}/**"]
    rules: list[dict[str, Any]] = [
        {"id": "read-declare", "permission": "allow", "flows": ["ingress"], "messages": list(READ_DECLARE),
         "key_exprs": everything},
        {"id": "read-deliver", "permission": "allow", "flows": ["egress"], "messages": list(READ_DELIVER),
         "key_exprs": everything},
        {"id": "discover", "permission": "allow", "flows": ["egress"], "messages": list(DISCOVER),
         "key_exprs": everything},
    ]
    policies = []
    for role in roles:
        own: list[dict[str, Any]] = []
        for what, flows, messages, suffixes, rigs in (
            ("put", ["ingress"], ["put"], role.put, role.own_rigs),
            ("query", ["ingress"], ["query"], role.query, "*"),
            ("answer", ["ingress"], ["declare_queryable", "reply"], role.answer, role.own_rigs),
            ("asked", ["egress"], ["query"], role.answer, role.own_rigs),
            ("token", ["ingress"], ["liveliness_token"], role.token, "*"),
        ):
            if suffixes:
                own.append({"id": f"{role.name}-{what}", "permission": "allow", "flows": flows,
                            "messages": messages, "key_exprs": _keys(suffixes, rigs)})
        rules.extend(own)
        policies.append({"id": role.name, "subjects": [role.name],
                         "rules": ["read-declare", "read-deliver", "discover", *(r["id"] for r in own)]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": r.name, "usernames": [r.name]} for r in roles],
        "policies": policies,
    }


# -- endpoints ---------------------------------------------------------------------------------
_HOST_RE = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9.-]{0,251}[A-Za-z0-9])?")


def split_tls_endpoint(endpoint: str, flag: str = "--listen") -> tuple[str, int]:
    """(host, port) of a `tls/HOST:PORT` endpoint (IPv6 hosts in brackets); ValueError otherwise."""
    proto, _, address = endpoint.partition("/")
    host, sep, port = address.rpartition(":")
    if proto != "tls" or not sep or not host:
        raise ValueError(f"{flag}: {endpoint!r}: a secured rig listens on a tls/HOST:PORT endpoint "
                         f"(e.g. {DEFAULT_SECURE_ENDPOINT})")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{flag}: {endpoint!r} has no numeric port") from None
    if not 1 <= p <= 65535:
        raise ValueError(f"{flag}: {endpoint!r}: port {p} is out of range [1, 65535]")
    bare = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if bare != host or ":" in bare:
        try:
            ipaddress.IPv6Address(bare)
        except ValueError:
            raise ValueError(f"{flag}: {endpoint!r}: {host!r} is not an IPv6 address") from None
    elif not _HOST_RE.fullmatch(bare):
        raise ValueError(f"{flag}: {endpoint!r}: {host!r} is neither an IP address nor a host name "
                         "(letters, digits, '-' and '.')")
    return bare, p


def _is_wildcard(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_unspecified
    except ValueError:
        return False


def client_endpoint(listen: str) -> str:
    """Where a client on this machine connects for a router listening on `listen`: the same,
    with a wildcard host (0.0.0.0, ::) replaced by loopback."""
    host, port = split_tls_endpoint(listen)
    if not _is_wildcard(host):
        return listen
    return f"tls/127.0.0.1:{port}" if ":" not in host else f"tls/[::1]:{port}"


def cert_hosts(listen: str) -> tuple[str, ...]:
    """The names the router's certificate must hold: loopback always, the listen host, or for a
    wildcard this machine's host name."""
    host, _ = split_tls_endpoint(listen)
    hosts = ["localhost", "127.0.0.1", "::1"]
    extra = socket.gethostname() if _is_wildcard(host) else host
    if extra and extra not in hosts:
        hosts.append(extra)
    return tuple(hosts)


def _general_name(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


# -- the directory ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SecureDir:
    """The paths of one secured rig's material."""

    root: Path

    @property
    def ca_cert(self) -> Path:
        return self.root / "ca.pem"

    @property
    def ca_key(self) -> Path:
        return self.root / "ca.key"

    @property
    def router_cert(self) -> Path:
        return self.root / "router.pem"

    @property
    def router_key(self) -> Path:
        return self.root / "router.key"

    @property
    def users(self) -> Path:
        return self.root / "users.txt"

    @property
    def router_config(self) -> Path:
        return self.root / "router.json5"

    def role_config(self, role: str) -> Path:
        if role not in ROLE_NAMES:
            raise ValueError(f"role {role!r} is not one of {', '.join(ROLE_NAMES)}")
        return self.root / f"{role}.json5"


def _write(path: Path, data: bytes, private: bool) -> bool:
    """Write `data` to `path` atomically (mode 0600 if `private`, else 0644); False if it
    already held exactly that."""
    mode = 0o600 if private else 0o644
    if path.is_file() and path.read_bytes() == data and stat.S_IMODE(path.stat().st_mode) == mode:
        return False
    tmp = path.with_name(f".{path.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.write(fd, data)
        os.fchmod(fd, mode)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    return True


def _check_private(path: Path) -> None:
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        raise ValueError(f"{path}: readable by others (mode {mode:04o}); it holds a secret: chmod 600 it")


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _load_key(path: Path) -> ec.EllipticCurvePrivateKey:
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: not an unencrypted PEM private key ({exc})") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{path}: not an elliptic-curve private key")
    return key


def _load_cert(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except ValueError as exc:
        raise ValueError(f"{path}: not a PEM certificate ({exc})") from None


def _same_key(cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> bool:
    spki = serialization.PublicFormat.SubjectPublicKeyInfo
    return (cert.public_key().public_bytes(serialization.Encoding.PEM, spki)
            == key.public_key().public_bytes(serialization.Encoding.PEM, spki))


def _make_ca(name: str, now: datetime.datetime) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = ec.generate_private_key(ec.SECP256R1())
    usage = x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                          key_encipherment=False, data_encipherment=False, key_agreement=False,
                          encipher_only=False, decipher_only=False)
    cert = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(_name(name))
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CA_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(usage, critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return cert, key


def _make_router_cert(hosts: tuple[str, ...], ca: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey,
                      now: datetime.datetime) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder().subject_name(_name("cocarry router")).issuer_name(ca.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(min(now + datetime.timedelta(days=ROUTER_CERT_DAYS), ca.not_valid_after_utc))
            .add_extension(x509.SubjectAlternativeName([_general_name(h) for h in hosts]), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return cert, key


def _router_cert_fits(cert: x509.Certificate, key: ec.EllipticCurvePrivateKey, ca: x509.Certificate,
                      hosts: tuple[str, ...], now: datetime.datetime) -> bool:
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        return False
    try:
        names = set(cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value)
    except x509.ExtensionNotFound:
        return False
    return (_same_key(cert, key) and {_general_name(h) for h in hosts} <= names
            and cert.not_valid_after_utc - now > datetime.timedelta(days=RENEW_BEFORE_DAYS))


def read_users(path: Path) -> dict[str, str]:
    """The `user:password` lines of a dictionary file, in order; ValueError naming the line."""
    users: dict[str, str] = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise ValueError(f"{path}:{n}: expected a `user:password` line")
        if user in users:
            raise ValueError(f"{path}:{n}: user {user!r} appears twice")
        users[user] = password
    return users


def _json5(comment: str, value: dict[str, Any]) -> bytes:
    head = "".join(f"// {line}\n" for line in comment.splitlines())
    return (head + json.dumps(value, indent=2) + "\n").encode()


def router_config(d: SecureDir, listen: str) -> dict[str, Any]:
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_private_key": str(d.router_key), "listen_certificate": str(d.router_cert),
                             "root_ca_certificate": str(d.ca_cert)}},
            "auth": {"usrpwd": {"dictionary_file": str(d.users)}},
        },
        "access_control": access_control(),
    }


def client_config(d: SecureDir, endpoint: str, user: str, password: str) -> dict[str, Any]:
    return {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate": str(d.ca_cert)}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def ensure(directory: Path, listen: str = DEFAULT_SECURE_ENDPOINT,
           say: Callable[[str], None] = lambda _line: None) -> SecureDir:
    """Make (first use) or reuse (later ones) the material of a rig secured in `directory` for a
    router listening on `listen` (`tls/HOST:PORT`); `say` hears one line per file written.
    Reuse changes nothing unless the listen endpoint changed (the configurations, and the router's
    certificate if it no longer names the host) or a role has no password yet."""
    hosts = cert_hosts(listen)
    endpoint = client_endpoint(listen)
    root = Path(directory).absolute()
    if root.exists() and not root.is_dir():
        raise ValueError(f"--secure: {str(root)!r} exists and is not a directory")
    root.mkdir(mode=0o700, parents=True, exist_ok=True)
    d = SecureDir(root)
    now = datetime.datetime.now(datetime.UTC)

    def write(path: Path, data: bytes, private: bool, why: str) -> None:
        if _write(path, data, private):
            say(f"wrote {path} ({why})")

    # the certificate authority: never replaced behind the user's back, since clients elsewhere trust it
    if d.ca_cert.exists() != d.ca_key.exists():
        have, lack = (d.ca_cert, d.ca_key) if d.ca_cert.exists() else (d.ca_key, d.ca_cert)
        raise ValueError(f"--secure: {lack} is missing beside {have}: restore it, or remove {have} to make a "
                         "new certificate authority (every client configuration is then made again)")
    if d.ca_cert.exists():
        _check_private(d.ca_key)
        ca, ca_key = _load_cert(d.ca_cert), _load_key(d.ca_key)
        if not _same_key(ca, ca_key):
            raise ValueError(f"--secure: {d.ca_key} is not the key of {d.ca_cert}")
    else:
        ca, ca_key = _make_ca(f"cocarry CA ({root.name})", now)
        write(d.ca_key, _pem_key(ca_key), True, "certificate authority key")
        write(d.ca_cert, ca.public_bytes(serialization.Encoding.PEM), False, "certificate authority")

    fits = False
    if d.router_cert.exists() and d.router_key.exists():
        _check_private(d.router_key)
        fits = _router_cert_fits(_load_cert(d.router_cert), _load_key(d.router_key), ca, hosts, now)
    if not fits:
        cert, key = _make_router_cert(hosts, ca, ca_key, now)
        write(d.router_key, _pem_key(key), True, "router key")
        write(d.router_cert, cert.public_bytes(serialization.Encoding.PEM), False,
              f"router certificate for {', '.join(hosts)}")

    users: dict[str, str] = {}
    if d.users.exists():
        _check_private(d.users)
        users = read_users(d.users)
    for name in ROLE_NAMES:
        users.setdefault(name, secrets.token_urlsafe(24))  # letters, digits, '-', '_': never ':'
    write(d.users, "".join(f"{u}:{p}\n" for u, p in users.items()).encode(), True, "the router's passwords")

    write(d.router_config, _json5("cocarry router behind TLS, passwords and access control\n"
                                  "run: cocarry router --zenoh-config THIS_FILE",
                                  router_config(d, listen)), False, "router configuration")
    for role in ROLES:
        comment = (f"cocarry role '{role.name}': {role.summary}\n"
                   f"use: cocarry <command> --zenoh-config THIS_FILE (zenoh.Config.from_file takes it as is)")
        write(d.role_config(role.name), _json5(comment, client_config(d, endpoint, role.name, users[role.name])),
              True, f"role {role.name}")
    return d


# -- `cocarry secure-init` ----------------------------------------------------------------------
def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, metavar="DIR", help="directory of the rig's certificates and credentials")
    parser.add_argument("--listen", default=DEFAULT_SECURE_ENDPOINT, metavar="tls/HOST:PORT",
                        help=f"the router's endpoint (default {DEFAULT_SECURE_ENDPOINT})")


def run(args: argparse.Namespace) -> int:
    d = ensure(args.dir, args.listen, say=print)
    print(f"router:  cocarry router --zenoh-config {d.router_config}")
    for role in ROLES:
        label = f"{role.name}:"
        print(f"{label:<12s}--zenoh-config {d.role_config(role.name)}  ({role.summary})")
    return 0
