"""`cocarry router`: a zenoh router as a Python session in router mode (there is no `zenohd` on
PyPI; containers use the official `eclipse/zenoh` image instead). `cocarry up --secure DIR` runs
it with `DIR/router.json5`: TLS, user-password authentication and access control."""

from __future__ import annotations

import argparse
from pathlib import Path

from protocol.session import DEFAULT_ROUTER_ENDPOINT, close_session, open_session, resolve_zenoh_cfg
from services.runtime import setup_logging, stop_on_signals


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="endpoint to listen on (repeatable; default: the --zenoh-config file's, else "
                             f"{DEFAULT_ROUTER_ENDPOINT})")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", default=[],
                        help="another router to connect to (repeatable)")
    parser.add_argument("--zenoh-config", type=Path, metavar="FILE.json5",
                        help="zenoh JSON5 configuration file (e.g. DIR/router.json5 from `cocarry up --secure DIR`)")
    parser.add_argument("--insecure", action="store_true",
                        help="allow listening beyond loopback without TLS and credentials: anyone who reaches the "
                             "port can drive the robot")


def run(args: argparse.Namespace) -> int:
    log = setup_logging("router")
    cfg = resolve_zenoh_cfg(config_file=args.zenoh_config, mode="router", connect=args.connect,
                            listen=args.listen, default_listen=(DEFAULT_ROUTER_ENDPOINT,), insecure=args.insecure)
    stop = stop_on_signals()
    session = open_session(cfg)
    log.info("zenoh router %s listening on %s", session.info.zid(), ", ".join(cfg.listen))
    while not stop.wait(0.2):  # a timed wait lets the signal handler run promptly
        pass
    close_session(session)  # one that never returns is reported by `cocarry` as it exits
    log.info("stopped")
    return 0
