"""Opening a zenoh session the zenoh way: an optional JSON5 file, then `--mode`, `--connect`,
`--listen` overrides; multicast scouting off and loopback by default.

A router that dies and comes back on the same endpoint is found again without help: with
zenoh's defaults (kept here) a client retries its `connect` endpoints and resubscribes, and
peers keep the direct links they made to each other (tests/faults, router killed). Only a
client opened while no router answers fails at once (`Unreachable`).
"""

from __future__ import annotations

import argparse
import json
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


@dataclass(frozen=True)
class ZenohCfg:
    """How a process joins the zenoh network."""

    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    multicast_scouting: bool = False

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

    def to_zenoh(self) -> zenoh.Config:
        if self.config_file is not None:
            try:
                conf = zenoh.Config.from_file(str(self.config_file))
            except Exception as exc:
                raise ValueError(f"--zenoh-config: {self.config_file}: {exc}") from None
        else:
            conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        elif self.mode != "client" and self.config_file is None:
            # zenoh's default for a peer or router is every interface (tcp/[::]:...): loopback
            # unless told otherwise (a peer takes any free port; others learn it by gossip)
            conf.insert_json5("listen/endpoints", json.dumps([PEER_LOOPBACK_ENDPOINT]))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        return conf


def add_zenoh_args(parser: argparse.ArgumentParser, default_mode: str = "client") -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", choices=MODES, default=default_mode, help="zenoh session mode")
    g.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help=f"endpoint to connect to (repeatable; default {DEFAULT_ROUTER_ENDPOINT})")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on (repeatable)")
    g.add_argument("--zenoh-config", type=Path, metavar="FILE.json5", help="zenoh JSON5 configuration file")
    g.add_argument("--multicast-scouting", action="store_true",
                   help="enable multicast scouting (off by default)")


def zenoh_cfg_from_args(args: argparse.Namespace) -> ZenohCfg:
    connect = tuple(args.connect) if args.connect else ()
    if not connect and args.mode == "client":
        connect = (DEFAULT_ROUTER_ENDPOINT,)
    return ZenohCfg(
        mode=args.mode,
        connect=connect,
        listen=tuple(args.listen or ()),
        config_file=args.zenoh_config,
        multicast_scouting=args.multicast_scouting,
    )


class Unreachable(ConnectionError):
    """No zenoh node answered at any of the endpoints a session had to connect to."""

    def __init__(self, endpoints: tuple[str, ...], reason: str) -> None:
        super().__init__(f"no zenoh router answers at {', '.join(endpoints) or '(no endpoint)'}")
        self.endpoints = endpoints
        self.reason = reason  # zenoh's own words


def open_session(cfg: ZenohCfg) -> zenoh.Session:
    """Open a session as `cfg` says; raise `Unreachable` when a client finds none of its
    `connect` endpoints (zenoh tries each once, then gives up)."""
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

