"""Measure and print the simulator's build time and stepping rate (nothing is asserted).

    python -m benchmarks.sim [--ticks N] [--repeats R]

Build: cold (standing posture solved with placo, no cache) and warm (posture from the disk
cache). Rate: `step_control()` against bare `mj_step` on the same model and state, as physics
steps per second (best of R interleaved repeats: the machine may be shared).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import mujoco

from sim.config import SimCfg
from sim.simulator import Simulator


def _build_time(cfg: SimCfg, cache_dir: Path) -> tuple[float, Simulator]:
    t0 = time.perf_counter()
    sim = Simulator(cfg, cache_dir=cache_dir)
    return time.perf_counter() - t0, sim


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Run the measurements, print them, and return them (for a smoke test)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=1000, help="control ticks per timed run")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved repeats (best kept)")
    args = parser.parse_args(argv)

    cfg = SimCfg()
    with tempfile.TemporaryDirectory() as tmp:
        uncached = dataclasses.replace(cfg, posture=dataclasses.replace(cfg.posture, cache=False))
        cold, _ = _build_time(uncached, Path(tmp))
        _build_time(cfg, Path(tmp))  # writes the posture cache
        warm, sim = _build_time(cfg, Path(tmp))

    m, d, n = sim.model, sim.data, sim.cfg.n_substeps
    best_bare = best_tick = best_state = float("inf")
    for _ in range(args.repeats):
        sim.reset()
        t0 = time.perf_counter()
        for _ in range(args.ticks * n):
            mujoco.mj_step(m, d)
        best_bare = min(best_bare, (time.perf_counter() - t0) / (args.ticks * n))
        sim.reset()
        t0 = time.perf_counter()
        for _ in range(args.ticks):
            sim.step_control()
        best_tick = min(best_tick, (time.perf_counter() - t0) / (args.ticks * n))
        sim.reset()
        t0 = time.perf_counter()
        for _ in range(args.ticks):
            sim.state()
        best_state = min(best_state, (time.perf_counter() - t0) / args.ticks)
    sim_rate = 1.0 / (best_tick * n)  # control ticks per second
    results = {
        "build_cold_s": cold,
        "build_warm_s": warm,
        "bare_steps_per_s": 1.0 / best_bare,
        "step_control_steps_per_s": 1.0 / best_tick,
        "rate_ratio": best_bare / best_tick,
        "state_us": best_state * 1e6,
        "real_time_factor": sim_rate * sim.cfg.dt_control,
    }
    print(f"build: cold {cold:.2f} s (placo posture solve), warm {warm:.2f} s (posture cached)")
    print(
        f"physics: bare mj_step {results['bare_steps_per_s']:.0f} steps/s, step_control "
        f"{results['step_control_steps_per_s']:.0f} steps/s = {100 * results['rate_ratio']:.1f}% of bare "
        f"({n} substeps/tick, {results['real_time_factor']:.1f}x real time); state() {best_state * 1e6:.0f} us"
    )
    return results


if __name__ == "__main__":
    main()
