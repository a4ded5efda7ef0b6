"""`cocarry watch [KEYEXPR]`: print live decoded messages and per-key rates (like
`ros2 topic echo` and `ros2 topic hz`)."""

from __future__ import annotations

import argparse
import collections
import sys
import time
from dataclasses import dataclass
from typing import Any

import msgspec

from cfg import Flag, add_flags, check, from_flags, integer, num
from protocol.codec import ProtocolError, decode
from protocol.keys import ROOT, RigKeys, split_key
from protocol.messages import message_class_for
from protocol.session import add_zenoh_args, close_session, open_session, zenoh_cfg_from_args
from services.runtime import Inbox, Received, stop_on_signals


@dataclass(frozen=True)
class WatchCfg:
    """`cocarry watch`'s settings."""

    every: int = integer(1, ge=1, le=1_000_000, unit="messages")  # print one message in N per key
    width: int = integer(8, ge=1, le=512, unit="elements")  # vector elements shown before '...'
    duration: float = num(0.0, ge=0.0, le=1e7, unit="s")  # stop after this long (0: on Ctrl-C)

    def __post_init__(self) -> None:
        check(self)


FLAGS = (
    Flag("--every", "every", "print one message in N per key", metavar="N"),
    Flag("--width", "width", "vector elements shown before '...'"),
    Flag("--duration", "duration", "stop after this long (0: on Ctrl-C)"),
)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyexpr", nargs="?", help="key expression (default cocarry/<rig>/**); a "
                        "suffix such as 'sim/state' is taken relative to the rig")
    parser.add_argument("--rig", default="default")
    parser.add_argument("--hz", action="store_true", help="print only the per-key rates, every second")
    add_flags(parser, WatchCfg(), FLAGS)
    add_zenoh_args(parser)


def _short(value: Any, width: int) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        parts = [_short(v, width) for v in value[:width]]
        more = f", ... ({len(value)})" if len(value) > width else ""
        return "[" + ", ".join(parts) + more + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_short(v, width)}" for k, v in value.items()) + "}"
    return repr(value) if isinstance(value, str) else str(value)


def format_sample(key: str, payload: bytes, width: int = 8) -> str:
    """One line: the key and its decoded fields (or why it was refused)."""
    parts = split_key(key)
    suffix = key if parts is None else parts[1]
    cls = message_class_for(suffix)
    if cls is None:
        return f"{key}: <{len(payload)} bytes, no protocol message for this key>"
    try:
        msg: Any = decode(key, cls, payload)
    except ProtocolError as exc:
        return f"{key}: REFUSED {exc}"
    fields = msgspec.to_builtins(msg)  # plain values, enums as their strings, `v` first
    return f"{key} [{cls.__name__}] " + " ".join(f"{k}={_short(v, width)}" for k, v in fields.items() if k != "v")


def run(args: argparse.Namespace) -> int:
    keys = RigKeys(args.rig)
    expr = args.keyexpr or keys.all
    if not expr.startswith(f"{ROOT}/") and not expr.startswith("*"):
        expr = keys.key(expr)
    cfg = from_flags(WatchCfg(), args, FLAGS)
    session = open_session(zenoh_cfg_from_args(args))
    inbox: Inbox[Received] = Inbox(maxlen=100_000)
    sub = session.declare_subscriber(
        expr, lambda s: inbox.put(Received(str(s.key_expr), s.payload.to_bytes(), time.monotonic()))
    )
    stop = stop_on_signals()
    counts: collections.Counter[str] = collections.Counter()
    window: collections.Counter[str] = collections.Counter()
    t_start = t_window = time.monotonic()
    print(f"watching {expr} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    while not stop.is_set():
        for item in inbox.drain():
            counts[item.key] += 1
            window[item.key] += 1
            if not args.hz and (counts[item.key] - 1) % cfg.every == 0:
                print(format_sample(item.key, item.payload, cfg.width), flush=True)
        now = time.monotonic()
        if now - t_window >= 1.0:
            if args.hz or window:
                span = now - t_window
                rates = "  ".join(f"{k}: {n / span:.1f} Hz" for k, n in sorted(window.items()))
                print(f"rates ({span:.1f} s): {rates or 'nothing received'}", flush=True)
            window.clear()
            t_window = now
        if cfg.duration and now - t_start >= cfg.duration:
            break
        stop.wait(0.02)
    sub.undeclare()
    close_session(session)
    total = sum(counts.values())
    print(f"received {total} messages on {len(counts)} keys", file=sys.stderr)
    return 0

