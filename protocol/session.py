"""Opening a zenoh session the zenoh way: an optional JSON5 file, then `--mode`, `--connect`,
`--listen` overrides; multicast scouting off and loopback by default.

Listening beyond loopback is refused unless the session's configuration file secures it (TLS,
user-password authentication and an access control list, as `cocarry up --secure` writes) or
`--insecure` says so: anyone who reaches an open zenoh port can publish `robot/command`.

A router that dies and comes back on the same endpoint is found again without help: with
zenoh's defaults (kept here) a client retries its `connect` endpoints and resubscribes, and
peers keep the direct links they made to each other (tests/faults, router killed). Only a
client opened while no router answers fails at once (`Unreachable`).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import re
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("client", "peer", "router")
PEER_LOOPBACK_ENDPOINT = "tcp/127.0.0.1:0"
_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")
_ENCRYPTED = ("tls", "quic")  # the link protocols that authenticate the router and encrypt


def is_loopback_host(host: str) -> bool:
    """True for `localhost` and loopback addresses (127.0.0.0/8, ::1, bracketed or not); False
    for anything else: a wildcard (0.0.0.0, ::), an interface's address or another host name."""
    h = host.strip()
    if h.startswith("[") and h.endswith("]"):
        h = h[1:-1]
    if h.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def is_loopback_endpoint(endpoint: str) -> bool:
    """True when a zenoh endpoint can only be reached from this machine: `PROTO/HOST:PORT` with a
    loopback HOST (`tcp/127.0.0.1:7447`, `tls/[::1]:7447`, `tcp/localhost:7447`), or a Unix
    socket; the endpoint's `?config` and `#metadata` parts are ignored."""
    proto, sep, rest = endpoint.partition("/")
    if not sep:
        return False
    if proto == "unixsock-stream":
        return True
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    host, sep, port = address.rpartition(":")
    return bool(sep and port) and is_loopback_host(host)


@dataclass(frozen=True)
class ZenohCfg:
    """How a process joins the zenoh network: the settings in force, which override the
    configuration file's. `resolve_zenoh_cfg` reads a file's own mode and endpoints into them;
    built directly, the defaults below apply whatever the file says."""

    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    multicast_scouting: bool = False
    insecure: bool = False  # listen beyond loopback without the file securing it

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"--mode: {self.mode!r} is not one of {', '.join(MODES)}")
        for flag, endpoints in (("--connect", self.connect), ("--listen", self.listen)):
            for e in endpoints:
                if not _ENDPOINT_RE.match(e):
                    raise ValueError(
                        f"{flag}: {e!r} is not a zenoh endpoint (expected e.g. {DEFAULT_ROUTER_ENDPOINT})"
                    )
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise ValueError(f"--zenoh-config: file {str(self.config_file)!r} does not exist")
        if not self.insecure and (open_ := self.exposed()):
            why = ("is not TLS (the configuration file secures TLS endpoints only)" if self._secured_file()
                   else "is reachable from other machines, where anyone could drive the robot")
            raise ValueError(
                f"--listen: {open_[0]} {why}; run the rig with `cocarry up --secure DIR`, listen on "
                "loopback (tcp/127.0.0.1:PORT), or pass --insecure to listen there anyway"
            )

    def exposed(self) -> list[str]:
        """The listen endpoints reachable from other machines and not secured by the configuration
        file (TLS endpoints of a file with user-password authentication and access control)."""
        outside = [e for e in self.listen if not is_loopback_endpoint(e)]
        if outside and self._secured_file():
            outside = [e for e in outside if e.partition("/")[0] not in _ENCRYPTED]
        return outside

    def _secured_file(self) -> bool:
        if self.config_file is None:
            return False
        conf = _load(self.config_file)
        return (json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file")) is not None
                and json.loads(conf.get_json("access_control/enabled")) is True
                and json.loads(conf.get_json("access_control/default_permission")) == "deny")

    def user(self) -> str | None:
        """The user name the configuration file authenticates as (a role of `cocarry up --secure`);
        None without a file or a user."""
        if self.config_file is None:
            return None
        user = json.loads(_load(self.config_file).get_json("transport/auth/usrpwd/user"))
        return user if isinstance(user, str) else None

    def to_zenoh(self) -> zenoh.Config:
        conf = _load(self.config_file) if self.config_file is not None else zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        elif self.mode != "client":
            # zenoh's default for a peer or router is every interface (tcp/[::]:...): loopback
            # unless told otherwise (a peer takes any free port; others learn it by gossip)
            conf.insert_json5("listen/endpoints", json.dumps([PEER_LOOPBACK_ENDPOINT]))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        return conf


def _load(path: Path) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(str(path))
    except Exception as exc:
        raise ValueError(f"--zenoh-config: {path}: {exc}") from None


def _endpoints(conf: zenoh.Config, what: str, mode: str) -> tuple[str, ...]:
    """`connect` or `listen` endpoints a configuration sets itself (a list, or one per mode);
    () where it leaves zenoh's default."""
    value = json.loads(conf.get_json(f"{what}/endpoints"))
    if value == json.loads(zenoh.Config().get_json(f"{what}/endpoints")):
        return ()
    if isinstance(value, dict):
        value = value.get(mode) or []
    return tuple(str(e) for e in value)


def add_zenoh_args(parser: argparse.ArgumentParser, default_mode: str = "client") -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", choices=MODES, default=None,
                   help=f"zenoh session mode (default: the --zenoh-config file's, else {default_mode})")
    g.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="endpoint to connect to (repeatable; default: the --zenoh-config file's, else "
                        f"{DEFAULT_ROUTER_ENDPOINT})")
    g.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable; default: the --zenoh-config file's, else loopback "
                        "for a peer)")
    g.add_argument("--zenoh-config", type=Path, metavar="FILE.json5",
                   help="zenoh JSON5 configuration file (e.g. DIR/<role>.json5 from `cocarry up --secure DIR`); "
                        "the flags above override it")
    g.add_argument("--multicast-scouting", action="store_true",
                   help="enable multicast scouting (off by default)")
    g.add_argument("--insecure", action="store_true",
                   help="allow listening beyond loopback without TLS and credentials: anyone who reaches the "
                        "port can drive the robot")
    parser.set_defaults(zenoh_default_mode=default_mode)


def resolve_zenoh_cfg(*, config_file: str | Path | None = None, mode: str | None = None,
                      connect: list[str] | None = None, listen: list[str] | None = None, default_mode: str = "client",
                      default_listen: tuple[str, ...] = (), multicast_scouting: bool = False,
                      insecure: bool = False) -> ZenohCfg:
    """The session a process's flags describe: the configuration file's mode and endpoints, each
    overridden by its flag when given; then the defaults (a client connects to
    `DEFAULT_ROUTER_ENDPOINT`). `resolve_zenoh_cfg(config_file=DIR / "leader.json5")` is a
    role's session as `cocarry up --secure DIR` made it."""
    conf = None
    if config_file is not None:
        config_file = Path(config_file)
        if not config_file.is_file():
            raise ValueError(f"--zenoh-config: file {str(config_file)!r} does not exist")
        conf = _load(config_file)
    file_mode = json.loads(conf.get_json("mode")) if conf is not None else None
    m = mode or file_mode or default_mode
    c = tuple(connect) if connect else (_endpoints(conf, "connect", m) if conf is not None else ())
    if not c and m == "client" and conf is None:
        c = (DEFAULT_ROUTER_ENDPOINT,)
    ls = tuple(listen) if listen else (_endpoints(conf, "listen", m) if conf is not None else ())
    return ZenohCfg(mode=m, connect=c, listen=ls or default_listen, config_file=config_file,
                    multicast_scouting=multicast_scouting, insecure=insecure)


def zenoh_cfg_from_args(args: argparse.Namespace) -> ZenohCfg:
    return resolve_zenoh_cfg(config_file=args.zenoh_config, mode=args.mode, connect=args.connect,
                             listen=args.listen, default_mode=args.zenoh_default_mode,
                             multicast_scouting=args.multicast_scouting, insecure=args.insecure)


class Unreachable(ConnectionError):
    """No zenoh node answered at any of the endpoints a session had to connect to (or, on TLS,
    one refused this session's certificate authority or credentials: zenoh says the same)."""

    def __init__(self, endpoints: tuple[str, ...], reason: str) -> None:
        where = ', '.join(endpoints) or '(no endpoint)'
        refused = (" (or it refused this session's certificate authority or credentials)"
                   if any(e.partition("/")[0] in _ENCRYPTED for e in endpoints) else "")
        super().__init__(f"no zenoh router answers at {where}{refused}")
        self.endpoints = endpoints
        self.reason = reason  # zenoh's own words


def open_session(cfg: ZenohCfg) -> zenoh.Session:
    """Open a session as `cfg` says; raise `Unreachable` when a client finds none of its
    `connect` endpoints (zenoh tries each once, then gives up). Listening beyond loopback
    without security (`--insecure`) is logged as a warning."""
    for endpoint in cfg.exposed():
        logging.getLogger("cocarry.zenoh").warning(
            "listening on %s without --secure: anyone who can reach this port can drive the robot", endpoint)
    try:
        return zenoh.open(cfg.to_zenoh())
    except zenoh.ZError as exc:
        if "Unable to connect" not in str(exc):
            raise
        raise Unreachable(cfg.connect, str(exc)) from None


def undeclare_all(declared: list[Any]) -> None:
    """Undeclare zenoh entities (publishers, subscribers, tokens), newest first, and empty the
    list; one already gone (its session closing) is skipped."""
    for obj in reversed(declared):
        try:
            obj.undeclare()
        except Exception:
            pass
    declared.clear()


CLOSE_TIMEOUT_S = 5.0
_stuck_closes: list[str] = []


def close_session(session: zenoh.Session, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
    """Close a zenoh session, waiting at most `timeout_s` [s]; True if it closed in time.

    zenoh's `Session.close()` can block on a link being torn down (eclipse-zenoh/zenoh#1267,
    #2675); once in a full test run a router's close never returned after SIGINT. The close runs
    in a daemon thread so that a stop is never held hostage by it; when it does not return,
    `close_stuck()` tells the process to exit without waiting for zenoh's threads
    (`services.cli.main` then does so, after the logs are flushed)."""
    done = threading.Event()

    def close() -> None:
        try:
            session.close()
        except Exception:  # already closed, or closing failed: either way it is over
            pass
        finally:
            done.set()

    threading.Thread(target=close, name="zenoh-close", daemon=True).start()
    if done.wait(timeout_s):
        return True
    _stuck_closes.append(f"a zenoh session did not close within {timeout_s:g} s")
    return False


def close_stuck() -> list[str]:
    """What `close_session` gave up on in this process (empty when every close returned)."""
    return list(_stuck_closes)

