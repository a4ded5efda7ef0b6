"""Lead a simple push-and-hold with the client API: move the leader's hand forward by --distance
over --push-time seconds of simulation time (a smooth minimum-jerk move), hold it there, and print
how far the beam followed and what force the leader felt.

    python examples/push_and_hold.py --connect tcp/127.0.0.1:7447 --rig default --duration 6

Targets are keyed to simulation time (each answers the latest sim/state), so the script works the
same in real time and in lockstep.
"""

from __future__ import annotations

import argparse

from protocol.client import RigClient
from protocol.session import ZenohCfg


def min_jerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    ap.add_argument("--rig", default="default")
    ap.add_argument("--duration", type=float, default=6.0, help="[s] of simulation time, push included")
    ap.add_argument("--distance", type=float, default=0.15, help="[m] forward push")
    ap.add_argument("--push-time", type=float, default=2.0, help="[s] duration of the push")
    args = ap.parse_args()

    with RigClient(args.rig, ZenohCfg(connect=(args.connect,))) as client:
        model = client.model()
        x0, y0, z0 = model.leader_handle_pos
        first = client.wait_state(timeout=10.0)
        beam0 = first.beam_pos[0]
        print(f"leader handle at x = {x0:.3f} m, beam at x = {beam0:.3f} m (t = {first.t:.2f} s)")
        state = first
        last_sent = -1.0
        while state.t - first.t < args.duration:
            state = client.wait_state(timeout=10.0)
            if state.t - last_sent >= 0.01:  # 100 Hz of simulation time
                dx = args.distance * min_jerk((state.t - first.t) / args.push_time)
                client.send_leader((x0 + dx, y0, z0), grip=True)
                last_sent = state.t
        print(f"after {state.t - first.t:.2f} s: hand target +{args.distance:.3f} m, "
              f"beam moved {state.beam_pos[0] - beam0:+.3f} m, leader force x {state.leader_force[0]:+.1f} N, "
              f"fallen {state.fallen}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
