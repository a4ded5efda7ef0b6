"""Switch the controller's mode with the client API: query the current mode, switch to each of
the given modes in turn (the reply confirms it), watch controller/telemetry report it, and put
the original mode back.

    python examples/switch_modes.py --connect tcp/127.0.0.1:7447 --rig default --duration 2

--duration is the wall time spent in each mode.
"""

from __future__ import annotations

import argparse
import time

from protocol.client import RigClient
from protocol.messages import ControllerTelemetry
from protocol.session import ZenohCfg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    ap.add_argument("--rig", default="default")
    ap.add_argument("--duration", type=float, default=2.0, help="[s] wall time in each mode")
    ap.add_argument("--modes", default="passive,follower", help="comma-separated modes to visit")
    args = ap.parse_args()

    with RigClient(args.rig, ZenohCfg(connect=(args.connect,))) as client:
        original = client.mode()
        print(f"mode: {original}")
        for mode in [m.strip() for m in args.modes.split(",") if m.strip()]:
            reply = client.set_mode(mode)
            def reports(t: ControllerTelemetry, m: str = mode) -> bool:
                return t.mode == m

            tel = client.wait_telemetry(timeout=10.0, predicate=reports)
            print(f"set {mode}: reply {reply}, telemetry reports {tel.mode} at t = {tel.t:.2f} s (fsm {tel.fsm})")
            end = time.monotonic() + args.duration
            n = 0
            while time.monotonic() < end:
                tel = client.wait_telemetry(timeout=10.0)
                n += 1
            print(f"  {n} telemetry messages in {args.duration:g} s, last mode {tel.mode}")
        client.set_mode(original)
        print(f"restored mode: {client.mode()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
