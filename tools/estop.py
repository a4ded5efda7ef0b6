"""`cocarry estop [--release]`: engage the controller's emergency stop, or release it.

Engaged, the robot finishes the step it is in, stands on both feet and stops walking whatever the
forces, its hands pure dampers (`control.safety`). `--release` lets following resume from where
the robot stands, unless a protective stop's cause is still present (a fallen robot, a force or
a beam speed above its limit), which keeps the stop engaged and makes this exit with status 1.
`--status` only asks. Prints the latch as the controller replies it.
"""

from __future__ import annotations

import argparse
import sys

from protocol.client import QueryFailed, RigClient
from protocol.keys import DEFAULT_RIG
from protocol.messages import EstopReply
from protocol.session import add_zenoh_args, zenoh_cfg_from_args


def add_args(parser: argparse.ArgumentParser) -> None:
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--release", action="store_true", help="release the stop (following resumes)")
    what.add_argument("--status", action="store_true", help="only say whether the stop is engaged, and why")
    parser.add_argument("--rig", default=DEFAULT_RIG, help="rig name (keys live under cocarry/<rig>/)")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S", help="reply timeout [s] (default 5)")
    add_zenoh_args(parser)


def describe(r: EstopReply) -> str:
    """The latch in words: `engaged (operator, force)` or `released`."""
    return f"engaged ({', '.join(r.causes)})" if r.engaged else "released"


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise ValueError(f"--timeout {args.timeout!r}: must be a positive number of seconds")
    with RigClient(args.rig, zenoh_cfg_from_args(args)) as client:
        try:
            if args.status:
                r = client.estop_state(timeout=args.timeout)
            else:
                r = client.estop(not args.release, timeout=args.timeout)
        except QueryFailed as exc:
            print(f"cocarry estop: {exc}", file=sys.stderr)
            return 1
    print(f"safety stop {describe(r)}")
    if args.release and r.engaged:
        print("cocarry estop: not released: the cause is still present", file=sys.stderr)
        return 1
    return 0
