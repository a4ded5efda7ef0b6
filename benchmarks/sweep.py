"""`cocarry bench --only sweep`: what `cocarry sweep` costs beside the bare in-process loop.

- sweep_trial_to_inprocess_ratio: one trial's closed-loop real-time factor (`loop_rtf`: the
  trial led by `benchmarks.inprocess`'s leader for as long) over `inprocess_rtf`, measured in
  turn, `ROUNDS` times each, medians; `sweep_trial_to_inprocess_cpu_ratio` is the same per second
  of CPU time (on a machine that others load, what the trial itself adds per tick);
  `sweep_trial_rtf` counts the whole trial (building the simulator and the controller, the
  analysis) in its wall time;
- sweep_scaling_efficiency: simulated seconds per wall second of a sweep with one worker per
  core over (cores x the same with one worker), both on the process pool, `TRIALS_PER_WORKER`
  trials per worker; the wall time runs from the first trial's start to the last one's end
  (the workers' start, 1-2 s once per sweep and per `RECYCLE_TRIALS` trials, is
  `sweep_pool_start_s`);
- sweep_ray_to_pool_ratio: the same sweep with `--ray local` over the pool with as many
  workers, timed the same way (the local cluster's start is `sweep_ray_start_s`: a lab's
  running cluster does not pay it);
- sweep_worker_rss_mb: the largest peak resident memory of a pool worker over its trials.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.inprocess import LEADER, bench_inprocess
from tools.sweep.runner import Outcome, default_workers, run_sweep
from tools.sweep.spec import parse_spec
from tools.sweep.trial import row

SIM_S = 10.0  # [s] of the trial beside the in-process loop
ROUNDS = 3  # the loop and the trial in turn, this many times each
SCALING_SIM_S = 10.0  # [s] of each trial of the scaling sweeps
TRIALS_PER_WORKER = 3
# `benchmarks.inprocess`'s leader as a SPEC's settings
LEADER_SETTINGS = {"profile": "minjerk", "lead.distance": LEADER.distance, "lead.speed": 1.875 * LEADER.distance
                   / LEADER.move_time, "lead.hold_start": LEADER.hold_start, "lead.hold_mid": LEADER.hold_mid,
                   "lead.hold_end": LEADER.hold_end}


def _spec(until: float, n: int) -> Any:
    return parse_spec({"name": "bench", "repeats": n, "fixed": {**LEADER_SETTINGS, "until": until}})


def _span(o: Outcome) -> float:
    """[s] from the first trial's start to the last one's end."""
    return max(r["t_end_unix_s"] for r in o.rows) - min(r["t_start_unix_s"] for r in o.rows)


def _rate(o: Outcome) -> float:
    """Simulated seconds per wall second over the trials' span."""
    return o.sim_s / _span(o)


def bench_sweep() -> dict[str, Any]:
    """The four figures and the runs behind them (see the module docstring)."""
    (trial,) = _spec(SIM_S, 1).trials()
    inprocess, inprocess_cpu, trial_loop, trial_cpu, trial_whole = [], [], [], [], []
    for _ in range(ROUNDS):
        b = bench_inprocess(SIM_S)
        inprocess.append(b["inprocess_rtf"])
        inprocess_cpu.append(b["inprocess_cpu_rtf"])
        r = row(trial)
        if r["status"] != "ok":
            raise RuntimeError(f"the benchmark's trial did not finish standing: {r['reason']}")
        trial_loop.append(r["loop_rtf"])
        trial_cpu.append(r["loop_cpu_rtf"])
        trial_whole.append(r["sim_s"] / r["wall_s"])
    cores = default_workers()
    with tempfile.TemporaryDirectory(prefix="cocarry-bench-sweep-") as tmp:
        one = run_sweep(_spec(SCALING_SIM_S, TRIALS_PER_WORKER), Path(tmp) / "one", workers=1, progress=False,
                        pool=True)
        spec = _spec(SCALING_SIM_S, TRIALS_PER_WORKER * cores)
        pool = run_sweep(spec, Path(tmp) / "pool", workers=cores, progress=False)
        ray = run_sweep(spec, Path(tmp) / "ray", workers=cores, ray_address="local", progress=False)
    for o in (one, pool, ray):
        bad = [r for r in o.rows if r["status"] != "ok"]
        if bad:
            raise RuntimeError(f"a benchmark trial did not finish standing: {bad[0]['reason']}")
    inprocess_rtf, loop_rtf = float(np.median(inprocess)), float(np.median(trial_loop))
    return {
        "sweep_inprocess_rtf": inprocess_rtf,
        "sweep_trial_loop_rtf": loop_rtf,
        "sweep_trial_rtf": float(np.median(trial_whole)),
        "sweep_trial_to_inprocess_ratio": loop_rtf / inprocess_rtf,
        "sweep_trial_to_inprocess_cpu_ratio": float(np.median(trial_cpu)) / float(np.median(inprocess_cpu)),
        "sweep_cores": cores,
        "sweep_one_worker_sim_s_per_s": _rate(one),
        "sweep_pool_sim_s_per_s": _rate(pool),
        "sweep_scaling_efficiency": _rate(pool) / (cores * _rate(one)),
        "sweep_ray_sim_s_per_s": _rate(ray),
        "sweep_pool_start_s": pool.wall_s - _span(pool),
        "sweep_ray_start_s": ray.startup_s,
        "sweep_ray_to_pool_ratio": _rate(ray) / _rate(pool),
        "sweep_worker_rss_mb": max(r["worker_rss_mb"] for r in pool.rows),
        "sweep_ray_worker_rss_mb": max(r["worker_rss_mb"] for r in ray.rows),
    }
