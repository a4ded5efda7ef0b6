"""One trial of a sweep, pure: its settings in, its row of metrics out.

The simulator and the carrying controller run in this process (`tools.inprocess.closed_loop`,
the loop `cocarry bench` times), led by the trial's scripted profile from tick 0 to the profile's
end (or `until`, or the fall); the run is analysed by the report's own `tools.report.analyse`.
The same trial (settings and seed) gives the same row, but for its wall time and speed.

`row` never raises: a trial whose settings do not compose, or that raises anywhere, is a row
whose `status` is ``error`` and whose `reason` says what was raised; one whose robot fell is a
row with status ``fell``, its reason the time of the fall, and its metrics up to the fall.
"""

from __future__ import annotations

import math
import resource
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from control.carry import CarryController, TickOutput
from protocol.messages import Support
from sim import Simulator, SimulatorState
from tools import report as rp
from tools.inprocess import closed_loop
from tools.profiles import build_profile
from tools.sweep.spec import METRICS, Trial, trial_cfg

# Columns of every row besides the trial's parameters and METRICS.
ID_COLUMNS = ("trial", "key", "seed", "status", "reason")
# the telemetry's numbers that the analysis reads (`rp.Run`), besides t and tick
_TELEMETRY_SCALARS = ("x", "x_d", "x_0", "X", "xdot", "v_d", "V", "F", "F_passive")
# Metrics that differ between two runs of the same trial (the clock's, not the physics').
TIMING = ("wall_s", "loop_rtf", "loop_cpu_rtf", "worker_rss_mb", "t_start_unix_s", "t_end_unix_s")


class _Collected:
    """What a trial keeps of each tick for the analysis, the fields of `rp.Run`, written into
    arrays made once: a trial holds no object per tick (the garbage collector's work, and the
    worker's memory, would grow with the trial)."""

    def __init__(self, n_ticks: int) -> None:
        n = n_ticks + 1  # the states answered, and the last one
        self.n_states = self.n_tels = 0
        self.s = {name: np.zeros(n) for name in ("t", "tick", "peak_torque_ratio", "p99_torque_ratio")}
        self.s3 = {name: np.zeros((n, 3)) for name in ("base_pos", "beam_pos", "leader_force", "leader_target")}
        self.beam_vel = np.zeros((n, 6))
        self.base_quat = np.zeros((n, 4))  # w, x, y, z
        self.flags = {name: np.zeros(n, dtype=bool) for name in ("leader_active", "fallen")}
        self.c = {name: np.zeros(n_ticks) for name in ("t", "tick", *_TELEMETRY_SCALARS)}
        self.hands_pos = np.zeros((n_ticks, 3))
        self.mode: list[str] = []
        self.fsm: list[str] = []
        self.supports: list[tuple[Support, ...]] = []
        self.plane_fsm: list[dict[str, str]] = []

    def add_state(self, s: SimulatorState) -> None:
        k = self.n_states
        for name, a in self.s.items():
            a[k] = getattr(s, name)
        for name, v in self.s3.items():
            v[k] = getattr(s, name)
        self.beam_vel[k] = s.beam_vel
        self.base_quat[k] = s.base_quat
        for name, b in self.flags.items():
            b[k] = getattr(s, name)
        self.n_states = k + 1

    def __call__(self, state: SimulatorState, out: TickOutput, step_s: float, work_s: float) -> None:
        self.add_state(state)
        tel, k = out.telemetry, self.n_tels
        for name, a in self.c.items():
            a[k] = getattr(tel, name)
        self.hands_pos[k] = tel.hands_pos
        self.mode.append(tel.mode)
        self.fsm.append(tel.fsm)
        self.supports.append(tel.supports)
        self.plane_fsm.append({a: str(f) for a, f in zip(tel.plane_fsm_axes, tel.plane_fsm, strict=False)})
        self.n_tels = k + 1

    def run(self, name: str) -> rp.Run:
        """What was kept, as a recording's run."""
        ns, nc = self.n_states, self.n_tels
        s3 = {name: a[:ns] for name, a in self.s3.items()}
        c = {name: a[:nc] for name, a in self.c.items() if name not in ("t", "tick")}
        return rp.Run(path=name, s_t=self.s["t"][:ns], s_tick=self.s["tick"][:ns].astype(np.int64),
                      beam_vel=self.beam_vel[:ns], base_quat=self.base_quat[:ns],
                      leader_active=self.flags["leader_active"][:ns],
                      fallen=self.flags["fallen"][:ns], peak_torque_ratio=self.s["peak_torque_ratio"][:ns],
                      p99_torque_ratio=self.s["p99_torque_ratio"][:ns], c_t=self.c["t"][:nc],
                      c_tick=self.c["tick"][:nc].astype(np.int64), mode=self.mode, fsm=self.fsm,
                      hands_pos=self.hands_pos[:nc], supports=self.supports, counts={},
                      plane_fsm=self.plane_fsm, **s3, **c)


class _Recording(_Collected):
    """Collects, and writes every state and telemetry into an MCAP file as `cocarry record` would."""

    RIG = "sweep"

    def __init__(self, n_ticks: int, path: Path) -> None:
        super().__init__(n_ticks)
        from protocol.codec import encode
        from protocol.keys import RigKeys
        from services.simulator import state_message
        from tools.record import McapSink

        self._encode, self._state_message = encode, state_message
        self._keys = RigKeys(self.RIG)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._sink = McapSink(self._file, self.RIG)

    def add_state(self, state: SimulatorState) -> None:
        super().add_state(state)
        msg = self._state_message(state, leader_stamp=0.0, paused=False, lockstep=True)
        key = self._keys.sim_state
        self._sink.write(key, self._encode(msg), round(state.t * 1e9))

    def __call__(self, state: SimulatorState, out: TickOutput, step_s: float, work_s: float) -> None:
        super().__call__(state, out, step_s, work_s)
        key = self._keys.controller_telemetry
        self._sink.write(key, self._encode(out.telemetry), round(out.telemetry.t * 1e9))

    def close(self) -> None:
        self._sink.close()
        self._file.close()


def metrics_of(m: dict[str, Any]) -> dict[str, Any]:
    """The row's metrics from the report's (`rp.analyse`); a planar run's leader effort is |F| on the
    ground plane (`leader_force_plane`), as in `cocarry experiment`, a 1-DoF run's along x."""
    effort = rp.leader_effort(m)
    motion = effort["motion"] or {}
    fit = m["cvp_fit_beam"] or {}
    d = m["detection_delays_s"]
    return {
        "leader_rms_N": motion.get("rms"), "leader_peak_N": motion.get("peak"), "leader_work_J": motion.get("work"),
        "leader_rms_whole_N": effort["whole"]["rms"],
        "delay_start_s": d["start"], "delay_move_back_s": d["move_back"], "delay_stop_s": d["stop"],
        "n_fsm_switches": m["n_fsm_switches"], "cvp_fit_r": fit.get("r"), "cvp_fit_rmse_mps": fit.get("rmse"),
        "torque_p99": m["p99_torque_ratio"], "torque_peak": m["peak_torque_ratio"],
        "reach_rms_dev_m": m["reach_m"]["rms_dev"], "reach_max_dev_m": m["reach_m"]["max_abs_dev"],
        "fell": m["fell"], "fell_at_s": None if m["fell_at_s"] is None else m["fell_at_s"] - m["t_first_s"],
    }


def simulate(trial: Trial, record: Path | None = None) -> tuple[rp.Run, float, float]:
    """Run the trial; returns the run (as a recording's) and the closed loop's wall and CPU seconds.
    With `record`, every state and telemetry also goes into that MCAP file."""
    cfg = trial_cfg(trial)
    profile = build_profile(cfg.task.profile, cfg.task.lead)
    duration = profile.duration if cfg.task.until is None else min(cfg.task.until, profile.duration)
    sim = Simulator(cfg.sim)
    info = sim.model_info()
    cc = CarryController(cfg.control, info, sim.state(), sim.description.urdf_path)
    n_ticks = math.ceil(duration / info.dt_control - 1e-9)
    keep = _Recording(n_ticks, record) if record is not None else _Collected(n_ticks)
    try:
        t0, cpu0 = time.perf_counter(), time.process_time()
        last = closed_loop(sim, cc, profile, n_ticks, keep, stop_on_fall=True)
        loop_s, loop_cpu_s = time.perf_counter() - t0, time.process_time() - cpu0
        keep.add_state(last)
    finally:
        if isinstance(keep, _Recording):
            keep.close()
    return keep.run(str(record) if record is not None else f"trial {trial.id}"), loop_s, loop_cpu_s


def row(trial: Trial, record: Path | None = None) -> dict[str, Any]:
    """The trial's row: ID_COLUMNS, its parameters (as the SPEC names them), then METRICS."""
    out: dict[str, Any] = {"trial": trial.id, "key": trial.key(), "seed": trial.seed, "status": "ok", "reason": None}
    out.update(trial.params)
    metrics: dict[str, Any] = dict.fromkeys(METRICS)
    t_start = time.time()
    wall0 = time.perf_counter()
    try:
        run, loop_s, loop_cpu_s = simulate(trial, record)
        metrics.update(metrics_of(rp.analyse(run)))
        sim_s = float(run.s_t[-1] - run.s_t[0])
        metrics["sim_s"], metrics["loop_rtf"] = sim_s, sim_s / loop_s if loop_s > 0 else None
        metrics["loop_cpu_rtf"] = sim_s / loop_cpu_s if loop_cpu_s > 0 else None
        if metrics["fell"]:
            out["status"], out["reason"] = "fell", f"the robot fell at {metrics['fell_at_s']:.2f} s"
    except Exception as exc:  # a trial that raises is a row, never a lost run
        out["status"] = "error"
        where = traceback.extract_tb(exc.__traceback__)[-1]
        out["reason"] = f"{type(exc).__name__}: {exc} ({Path(where.filename).name}:{where.lineno})"
    metrics["wall_s"] = time.perf_counter() - wall0
    metrics["worker_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # [KiB] on Linux
    metrics["t_start_unix_s"], metrics["t_end_unix_s"] = t_start, time.time()
    out.update(metrics)
    return out
