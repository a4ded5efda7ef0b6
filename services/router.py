"""`cocarry router`: a zenoh router as a Python session in router mode (there is no `zenohd` on
PyPI; containers use the official `eclipse/zenoh` image instead)."""

from __future__ import annotations

import argparse

from protocol.session import DEFAULT_ROUTER_ENDPOINT, ZenohCfg, close_session, open_session
from services.runtime import setup_logging, stop_on_signals


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help=f"endpoint to listen on (repeatable; default {DEFAULT_ROUTER_ENDPOINT})")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", default=[],
                        help="another router to connect to (repeatable)")
    parser.add_argument("--zenoh-config", metavar="FILE.json5", help="zenoh JSON5 configuration file")


def run(args: argparse.Namespace) -> int:
    log = setup_logging("router")
    cfg = ZenohCfg(mode="router", listen=tuple(args.listen or (DEFAULT_ROUTER_ENDPOINT,)),
                   connect=tuple(args.connect), config_file=args.zenoh_config)
    stop = stop_on_signals()
    session = open_session(cfg)
    log.info("zenoh router %s listening on %s", session.info.zid(), ", ".join(cfg.listen))
    while not stop.wait(0.2):  # a timed wait lets the signal handler run promptly
        pass
    close_session(session)  # one that never returns is reported by `cocarry` as it exits
    log.info("stopped")
    return 0
