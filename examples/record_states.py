"""Record a few seconds of a rig with the client API: collect sim/state and controller/telemetry
through callbacks (which only append), then write the paper's signals to a CSV file and print the
rates and any gap in the ticks. (`cocarry record` writes everything, losslessly, into MCAP.)

    python examples/record_states.py --connect tcp/127.0.0.1:7447 --rig default --duration 3 --out run.csv
"""

from __future__ import annotations

import argparse
import csv
import threading
import time

from protocol.client import RigClient
from protocol.session import ZenohCfg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    ap.add_argument("--rig", default="default")
    ap.add_argument("--duration", type=float, default=3.0, help="[s] wall time to record")
    ap.add_argument("--out", default="states.csv", help="CSV file to write")
    args = ap.parse_args()

    lock = threading.Lock()
    states, tels = [], []

    def on_state(s):
        with lock:
            states.append(s)

    def on_tel(t):
        with lock:
            tels.append(t)

    with RigClient(args.rig, ZenohCfg(connect=(args.connect,))) as client:
        client.on_state(on_state)
        client.on_telemetry(on_tel)
        client.wait_state(timeout=10.0)
        t0 = time.monotonic()
        time.sleep(args.duration)
        wall = time.monotonic() - t0
    with lock:
        states, tels = list(states), list(tels)
    tel_by_tick = {t.tick: t for t in tels}
    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "tick", "beam_x", "leader_force_x", "fsm", "x", "x_d", "x_0", "xdot", "V", "F"])
        for s in states:
            c = tel_by_tick.get(s.tick)
            w.writerow([s.t, s.tick, s.beam_pos[0], s.leader_force[0]]
                       + ([c.fsm, c.x, c.x_d, c.x_0, c.xdot, c.V, c.F] if c else [""] * 7))
    ticks = sorted(s.tick for s in states)
    gaps = (ticks[-1] - ticks[0] + 1 - len(set(ticks))) if ticks else 0
    sim_s = states[-1].t - states[0].t if len(states) > 1 else 0.0
    print(f"{len(states)} states ({len(states) / wall:.0f}/s), {len(tels)} telemetry ({len(tels) / wall:.0f}/s) "
          f"in {wall:.1f} s wall, {sim_s:.2f} s of simulation; missing ticks: {gaps}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
