"""Simulator + CarryController in one process at 200 Hz, with a leader walking the robot forward.

    python -m benchmarks.inprocess [--seconds S]

Reports the real-time factor of the whole loop and the controller's per-tick cost. The leader
starts a 1 m minimum-jerk move (peak 0.2 m/s) after 0.5 s, so the robot walks and the walker
replans every 0.1 s during most of the run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from control.carry import CarryCfg, CarryController, TickOutput
from sim import Simulator, SimulatorState
from tools.inprocess import closed_loop
from tools.profiles import ProfileOpts, minjerk

# a 1 m minimum-jerk move (peak 0.2 m/s) after 0.5 s
LEADER = minjerk(ProfileOpts(distance=1.0, speed=0.2, hold_start=0.5, hold_mid=2.0, hold_end=2.0))


def bench_inprocess(sim_seconds: float = 10.0) -> dict:
    """Run the loop for `sim_seconds` of simulated time and return its timings.

    - inprocess_rtf: simulated seconds per wall second of the whole loop (leader, controller step,
      replans, physics, state readout); inprocess_cpu_rtf: per second of this process's CPU time
      (what the loop costs, whatever else the machine runs);
    - controller_tick_p50_ms / _p99_ms: `CarryController.step` alone (admittance, FSM, walk
      tasks, IK solve; a replan lands inside it only when it was not precomputed);
    - controller_tick_with_replan_p50_ms / _p99_ms: step plus that tick's `do_pending_work`
      (the walker's replans, ~every 0.1 s while walking);
    - ik_solve_p50_ms / _p99_ms: placo's KinematicsSolver.solve + update_kinematics alone;
    - replan_p50_ms / _p99_ms over the ticks that replanned, and their count.
    """
    sim = Simulator()
    info = sim.model_info()
    cc = CarryController(CarryCfg(), info, sim.state(), sim.description.urdf_path, timer=time.perf_counter)
    n = round(sim_seconds / info.dt_control)
    step_ms = np.empty(n)
    work_ms = np.empty(n)
    ik_ms = np.empty(n)
    k = 0

    def observe(state: SimulatorState, out: TickOutput, step_s: float, work_s: float) -> None:
        nonlocal k
        step_ms[k], work_ms[k], ik_ms[k] = step_s * 1e3, work_s * 1e3, cc.walker.last_solve_ms
        k += 1

    wall0, cpu0 = time.perf_counter(), time.process_time()
    state = closed_loop(sim, cc, LEADER, n, observe)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    replans = work_ms[work_ms > 0.0]
    both = step_ms + work_ms
    return {
        "sim_seconds": sim_seconds,
        "inprocess_rtf": sim_seconds / wall,
        "inprocess_cpu_rtf": sim_seconds / cpu,
        "controller_tick_p50_ms": float(np.percentile(step_ms, 50)),
        "controller_tick_p99_ms": float(np.percentile(step_ms, 99)),
        "controller_tick_with_replan_p50_ms": float(np.percentile(both, 50)),
        "controller_tick_with_replan_p99_ms": float(np.percentile(both, 99)),
        "ik_solve_p50_ms": float(np.percentile(ik_ms, 50)),
        "ik_solve_p99_ms": float(np.percentile(ik_ms, 99)),
        "replan_count": int(replans.size),
        "replan_p50_ms": float(np.percentile(replans, 50)) if replans.size else 0.0,
        "replan_p99_ms": float(np.percentile(replans, 99)) if replans.size else 0.0,
        "fallen": bool(state.fallen),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds")
    args = parser.parse_args(argv)
    results = bench_inprocess(args.seconds)
    for key, value in results.items():
        print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
    return results


if __name__ == "__main__":
    main()
