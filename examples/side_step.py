"""Lead a sideways step with the client API: the leader's hand walks --distance to the robot's left
(+y, the `sideways` scripted profile of `cocarry lead`), then holds; the script prints how far the
beam and the robot's base moved sideways, how much the body turned, and the planar follower's
intention FSMs (controller/telemetry `plane_fsm` on `plane_fsm_axes`).

    python examples/side_step.py --connect tcp/127.0.0.1:7447 --rig default --duration 10

Targets are keyed to simulation time (each answers the latest sim/state), so the script works the
same in real time and in lockstep.
"""

from __future__ import annotations

import argparse
import math

from protocol.client import RigClient
from protocol.session import ZenohCfg
from tools.profiles import ProfileOpts, sideways


def yaw_deg(quat) -> float:
    """The heading [deg] of a (w, x, y, z) orientation about the vertical."""
    w, x, y, z = quat
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    ap.add_argument("--rig", default="default")
    ap.add_argument("--duration", type=float, default=10.0, help="[s] of simulation time, hold included")
    ap.add_argument("--distance", type=float, default=0.3, help="[m] to the left")
    args = ap.parse_args()
    profile = sideways(ProfileOpts(distance=args.distance, hold_start=0.5, hold_end=0.0))

    with RigClient(args.rig, ZenohCfg(connect=(args.connect,))) as client:
        x0, y0, z0 = client.model().leader_handle_pos
        first = client.wait_state(timeout=10.0)
        print(f"leader handle at y = {y0:+.3f} m, beam at y = {first.beam_pos[1]:+.3f} m, "
              f"heading {yaw_deg(first.base_quat):+.1f} deg (t = {first.t:.2f} s)")
        state, last_sent = first, -1.0
        while state.t - first.t < max(args.duration, 0.0):
            state = client.wait_state(timeout=10.0)
            if state.t - last_sent >= 0.01:  # 100 Hz of simulation time
                dx, dy, dz = profile.offset(state.t - first.t)
                client.send_leader((x0 + dx, y0 + dy, z0 + dz), grip=True)
                last_sent = state.t
        tel = client.wait_telemetry(timeout=10.0)
        fsm = ", ".join(f"{axis} {s}" for axis, s in zip(tel.plane_fsm_axes, tel.plane_fsm, strict=True))
        dy = profile.offset(state.t - first.t)[1]
        print(f"after {state.t - first.t:.2f} s: hand target {dy:+.3f} m to the left, "
              f"beam moved y {state.beam_pos[1] - first.beam_pos[1]:+.3f} m, "
              f"base moved y {state.base_pos[1] - first.base_pos[1]:+.3f} m, "
              f"turned {yaw_deg(state.base_quat) - yaw_deg(first.base_quat):+.1f} deg, "
              f"planar {tel.planar} (FSMs: {fsm or 'none'}), leader force y {state.leader_force[1]:+.1f} N, "
              f"fallen {state.fallen}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
