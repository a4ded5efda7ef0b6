"""`cocarry report RUN.mcap`: figures in the paper's layout and the run's metrics, from any recording.

Writes into `--out DIR` (default: RUN_report/ beside the recording):

- fig5_trajectories.png: x, x_d, x_0, X (Fig. 5), and the leader's hand target shifted to start at x;
- fig6_velocities.png: v, v_d, V (Fig. 6), the beam's velocity and its four-CVP fit;
- fig7_forces.png: the robot's force F and the passive part F_passive = -b v (Fig. 7), the leader's;
- paths_top.png: the top view: the leader's hand path, the robot base's path with its heading
  every 0.5 s, the beam centre's path, and the footprints the robot stood on (telemetry `supports`);
- metrics.json, also printed as a table.

A run whose leader moved off the transport axis (a planar profile, a hand dragged sideways) is
planar: its leader's onsets come from the hand's speed on the ground plane, the follower's
detections from its FSMs on x and y together (`metrics.plane_detections`: the first in motion, the
last brake, none while an axis is still in motion at the end; no move-back), and its leader force
in motion is |F| on the plane (`leader_force_plane`, written for every run; a 1-DoF run's figures
along x are unchanged). FSM
switch times are vertical dotted lines. When a recording spans a simulator reset (simulation time
going back), only the part after the last reset is analysed; `--until T` ends the analysis at
simulation time T (`cocarry experiment` ends it where the leader's profile ended, and compares two
runs over their common span).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cfg import Flag, add_flags, check, from_flags, num
from protocol.codec import ProtocolError, decode
from protocol.keys import split_key
from protocol.messages import ControllerTelemetry, SimState, Support
from sim.config import SoleCfg
from tools import metrics as mt
from tools.record import read_messages


@dataclass(frozen=True)
class Run:
    """A recording as arrays: `s_*` from sim/state, `c_*` from controller/telemetry."""

    path: str
    s_t: np.ndarray
    s_tick: np.ndarray
    base_pos: np.ndarray  # (N, 3)
    base_quat: np.ndarray  # (N, 4) w, x, y, z
    beam_pos: np.ndarray  # (N, 3)
    beam_vel: np.ndarray  # (N, 6)
    leader_force: np.ndarray  # (N, 3)
    leader_target: np.ndarray  # (N, 3)
    leader_active: np.ndarray
    fallen: np.ndarray
    peak_torque_ratio: np.ndarray
    p99_torque_ratio: np.ndarray
    c_t: np.ndarray
    c_tick: np.ndarray
    mode: list[str]
    fsm: list[str]
    x: np.ndarray
    x_d: np.ndarray
    x_0: np.ndarray
    X: np.ndarray
    xdot: np.ndarray
    v_d: np.ndarray
    V: np.ndarray
    F: np.ndarray
    F_passive: np.ndarray
    hands_pos: np.ndarray  # (M, 3)
    supports: list[tuple[Support, ...]]  # (M) current supports first, then the planned ones
    counts: dict[str, int]  # messages per key suffix in the whole recording
    # (M) each tick's follower FSM state per planar axis ("x", "y", "yaw"); None when not recorded
    plane_fsm: list[dict[str, str]] | None = None


def _after_last_reset(msgs: list[Any]) -> list[Any]:
    start = 0
    for i in range(1, len(msgs)):
        if msgs[i].t < msgs[i - 1].t - 1e-9:
            start = i
    kept, seen = [], set()
    for m in msgs[start:]:
        if m.tick not in seen:
            seen.add(m.tick)
            kept.append(m)
    return sorted(kept, key=lambda m: m.tick)


def load_run(path: str | Path) -> Run:
    """Read a recording into arrays; raises ValueError when it has no sim/state or telemetry."""
    states: list[SimState] = []
    tels: list[ControllerTelemetry] = []
    counts: Counter[str] = Counter()
    wanted: dict[str, tuple[type, list[Any]]] = {"sim/state": (SimState, states),
                                                 "controller/telemetry": (ControllerTelemetry, tels)}
    for rec in read_messages(path):
        parts = split_key(rec.key)
        if parts is None:
            continue
        suffix = parts[1]
        counts[suffix] += 1
        if suffix in wanted:  # only what the analysis uses is decoded (and validated)
            cls, into = wanted[suffix]
            try:
                into.append(decode(rec.key, cls, rec.payload))
            except ProtocolError:
                counts["refused"] += 1
    if not states:
        raise ValueError(f"{path}: no sim/state in the recording")
    if not tels:
        raise ValueError(f"{path}: no controller/telemetry in the recording")
    states, tels = _after_last_reset(states), _after_last_reset(tels)

    def col(ms: list[Any], name: str) -> np.ndarray:
        return np.array([getattr(m, name) for m in ms], dtype=float)

    return Run(
        path=str(path),
        s_t=col(states, "t"), s_tick=col(states, "tick").astype(np.int64),
        base_pos=col(states, "base_pos"), base_quat=col(states, "base_quat"),
        beam_pos=col(states, "beam_pos"), beam_vel=col(states, "beam_vel"),
        leader_force=col(states, "leader_force"), leader_target=col(states, "leader_target"),
        leader_active=np.array([s.leader_active for s in states]), fallen=np.array([s.fallen for s in states]),
        peak_torque_ratio=col(states, "peak_torque_ratio"), p99_torque_ratio=col(states, "p99_torque_ratio"),
        c_t=col(tels, "t"), c_tick=col(tels, "tick").astype(np.int64),
        mode=[m.mode for m in tels], fsm=[m.fsm for m in tels],
        x=col(tels, "x"), x_d=col(tels, "x_d"), x_0=col(tels, "x_0"), X=col(tels, "X"), xdot=col(tels, "xdot"),
        v_d=col(tels, "v_d"), V=col(tels, "V"), F=col(tels, "F"), F_passive=col(tels, "F_passive"),
        hands_pos=col(tels, "hands_pos"), supports=[m.supports for m in tels], counts=dict(counts),
        plane_fsm=[{a: str(f) for a, f in zip(m.plane_fsm_axes, m.plane_fsm, strict=False)} for m in tels],
    )


_STATE_FIELDS = ("s_t", "s_tick", "base_pos", "base_quat", "beam_pos", "beam_vel", "leader_force", "leader_target",
                 "leader_active", "fallen", "peak_torque_ratio", "p99_torque_ratio")
_TELEMETRY_FIELDS = ("c_t", "c_tick", "mode", "fsm", "x", "x_d", "x_0", "X", "xdot", "v_d", "V", "F", "F_passive",
                     "hands_pos", "supports")


def until(run: Run, t_end: float | None) -> Run:
    """The run up to simulation time `t_end` (all of it when None); raises ValueError when that
    leaves no state or no telemetry."""
    if t_end is None:
        return run
    s_n, c_n = int(np.searchsorted(run.s_t, t_end, "right")), int(np.searchsorted(run.c_t, t_end, "right"))
    if s_n == 0 or c_n == 0:
        raise ValueError(f"{run.path}: nothing recorded up to t = {t_end} s")
    cut = {name: getattr(run, name)[:s_n] for name in _STATE_FIELDS}
    cut.update({name: getattr(run, name)[:c_n] for name in _TELEMETRY_FIELDS})
    if run.plane_fsm is not None:
        cut["plane_fsm"] = run.plane_fsm[:c_n]
    return dataclasses.replace(run, **cut)


# -- analysis ---------------------------------------------------------------------------------


HEADING_ARROW = 0.12  # [m] length of the top view's heading arrows (the robot walks ~8 cm in 0.5 s)
PLANAR_SPAN = 0.05  # [m] a leader who strays this far off the transport axis leads in the plane


def _driven(run: Run) -> bool:
    return bool(run.leader_active.any())


def is_planar(run: Run) -> bool:
    """Whether the leader moved off the transport axis: its hand target (the beam when it was not
    driven) spans PLANAR_SPAN in y, ten times a 1-DoF run's sway."""
    y = run.leader_target[:, 1] if _driven(run) else run.beam_pos[:, 1]
    return bool(y.size and np.ptp(y) > PLANAR_SPAN)


def leader_velocity(run: Run) -> tuple[np.ndarray, str]:
    """The leader's velocity and its source: the (smoothed) leader target when the leader was
    driven, else the beam's velocity. Along x, or for a planar run (`is_planar`) the speed on the
    ground plane (>= 0: a planar leader starts and stops, it does not move back)."""
    planar = is_planar(run)
    if _driven(run) and np.ptp(run.leader_target[:, :2 if planar else 1], axis=0).max() > 1e-6:
        if planar:
            v = np.stack([mt.velocity(run.s_t, run.leader_target[:, i]) for i in (0, 1)], axis=1)
            return np.hypot(v[:, 0], v[:, 1]), "leader_target speed in the plane"
        return mt.velocity(run.s_t, run.leader_target[:, 0]), "leader_target"
    if planar:
        return np.hypot(run.beam_vel[:, 0], run.beam_vel[:, 1]), "beam speed in the plane"
    return run.beam_vel[:, 0], "beam_vel"


def base_yaw(run: Run) -> np.ndarray:
    """The robot base's heading [rad] about the vertical, from +x towards +y."""
    w, x, y, z = run.base_quat.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass(frozen=True)
class TopView:
    """What the top view draws: paths (N, 2) [m], headings sampled every `heading_every` s, and the
    footprints the robot stood on (x, y [m], yaw [rad], side)."""

    leader: np.ndarray | None  # the leader's hand target (None when no leader drove the run)
    base: np.ndarray
    beam: np.ndarray
    heading_t: np.ndarray  # [s]
    heading_xy: np.ndarray  # (K, 2) [m] the base where each arrow starts
    heading_yaw: np.ndarray  # (K,) [rad]
    footprints: tuple[tuple[float, float, float, str], ...]


def top_view(run: Run, heading_every: float = 0.5, t_end: float | None = None) -> TopView:
    """The top view's content up to `t_end` (all of it when None).

    Footprints are the first current support of each telemetry tick (the stance foot, one of the
    two in double support) and the last tick's current and planned ones (where the feet came to
    rest), each once to the millimetre.
    """
    s_ok = np.ones(run.s_t.shape, bool) if t_end is None else run.s_t <= t_end
    c_ok = np.ones(run.c_t.shape, bool) if t_end is None else run.c_t <= t_end
    ts = run.s_t[s_ok]
    marks = np.arange(ts[0], ts[-1] + 1e-9, heading_every) if ts.size else np.zeros(0)
    idx = np.clip(np.searchsorted(ts, marks), 0, max(ts.size - 1, 0))
    yaw = base_yaw(run)[s_ok]
    seen: dict[tuple[int, int, int, str], tuple[float, float, float, str]] = {}
    kept = [s for s, ok in zip(run.supports, c_ok, strict=True) if ok]

    def add(f: Support) -> None:
        key = (round(f.x * 1000), round(f.y * 1000), round(math.degrees(f.yaw)), str(f.side))
        seen.setdefault(key, (float(f.x), float(f.y), float(f.yaw), str(f.side)))

    for supports in kept:
        if supports:
            add(supports[0])
    for f in kept[-1] if kept else ():
        add(f)
    return TopView(
        leader=run.leader_target[s_ok, :2] if _driven(run) else None,
        base=run.base_pos[s_ok, :2], beam=run.beam_pos[s_ok, :2],
        heading_t=ts[idx], heading_xy=run.base_pos[s_ok][idx, :2], heading_yaw=yaw[idx],
        footprints=tuple(seen.values()),
    )


def _plain(x: Any) -> Any:
    """numpy scalars as Python values, for json."""
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def _p99_torque_ratio(run: Run) -> float | None:
    """The simulator's p99 torque ratio over the run (its last state's: the figure covers every
    tick since the reset); None from a simulator that does not send it (zero while the peak is not)."""
    p99 = float(run.p99_torque_ratio[-1])
    return None if p99 == 0.0 and run.peak_torque_ratio.max() > 0.0 else p99


def leader_effort(m: dict[str, Any]) -> dict[str, Any]:
    """The leader's effort of a run's metrics (`analyse`): |F| on the ground plane for a planar
    run (`leader_force_plane`), the force along x otherwise (`leader_force_x`); its `motion` and
    `whole` statistics."""
    return m["leader_force_plane" if m["planar"] else "leader_force_x"]


def analyse(run: Run, v_thr: float = mt.V_ONSET) -> dict[str, Any]:
    """Every metric of the run, as a JSON-ready dict (see the module docstring of tools.metrics)."""
    v_lead, source = leader_velocity(run)
    onsets = mt.leader_onsets(run.s_t, v_lead, v_thr)
    switches = mt.fsm_switches(run.c_t, run.fsm, run.V)
    planar_fsms = is_planar(run) and run.plane_fsm is not None and any(run.plane_fsm)
    detections = (mt.plane_detections(run.c_t, run.plane_fsm) if planar_fsms and run.plane_fsm is not None
                  else mt.fsm_detections(switches))
    delays = mt.delays(onsets, detections)

    # after a fall the beam's and the hands' motion says nothing of the task: fits and the
    # leader's effort in motion stop at the fall
    fell = bool(run.fallen.any())
    t_fall = float(run.s_t[np.argmax(run.fallen)]) if fell else None
    moving = np.flatnonzero(np.abs(v_lead) > v_thr)
    t_moving_end = float(run.s_t[moving[-1]]) if moving.size else None
    # motion window: from the leader's start until 1 s after it last moved (the robot settling)
    t_motion_end = None if t_moving_end is None else t_moving_end + 1.0
    if t_fall is not None:
        t_motion_end = t_fall if t_motion_end is None else min(t_motion_end, t_fall)
    t_motion = (onsets.start, t_motion_end)
    v_beam = run.beam_vel[:, 0]
    lead_motion = mt.force_stats(run.s_t, run.leader_force[:, 0], v_beam, *t_motion) if onsets.start else None
    lead_whole = mt.force_stats(run.s_t, run.leader_force[:, 0], v_beam)
    F_plane, v_plane = run.leader_force[:, :2], run.beam_vel[:, :2]
    plane_motion = mt.force_stats(run.s_t, F_plane, v_plane, *t_motion) if onsets.start else None
    plane_whole = mt.force_stats(run.s_t, F_plane, v_plane)
    s_ok, c_ok = mt.window(run.s_t, None, t_fall), mt.window(run.c_t, None, t_fall)
    fit = fit_a = None
    if s_ok.sum() >= 8 and np.ptp(v_beam[s_ok]) > 1e-6:
        fit = mt.fit_trapezoid(run.s_t[s_ok], v_beam[s_ok])
    if c_ok.sum() >= 8 and np.ptp(run.xdot[c_ok]) > 1e-6:
        fit_a = mt.fit_trapezoid(run.c_t[c_ok], run.xdot[c_ok])

    in_V = np.array([f == "V" for f in run.fsm])
    gap = mt.spread(run.x_0 - run.x_d, in_V)

    t0, t1 = float(run.s_t[0]), float(run.s_t[-1])
    cc_start = cc_end = None
    if onsets.start is not None:
        cc_start = mt.level(run.c_t, run.F, max(t0 + 0.5, onsets.start - 1.5), onsets.start - 0.1)
    if t_moving_end is not None and t1 - 1.0 > t_moving_end + 0.5:
        cc_end = mt.level(run.c_t, run.F, t1 - 1.0, t1)
    elif onsets.start is None:
        cc_start = mt.level(run.c_t, run.F, t0 + 0.5, None)

    base_x = np.interp(run.c_t, run.s_t, run.base_pos[:, 0])
    reach = run.hands_pos[:, 0] - base_x
    reach0 = mt.level(run.c_t, reach, run.c_t[0], run.c_t[0] + 0.5)
    dev = reach - (reach0 if reach0 is not None else 0.0)

    modes = Counter(run.mode).most_common()
    out: dict[str, Any] = {
        "recording": run.path,
        "mode": modes[0][0] if modes else None,
        "modes_seen": [m for m, _ in modes],
        "duration_s": t1 - t0,
        "t_first_s": t0,
        "messages": run.counts,
        "missing_ticks": {"sim/state": mt.missing_ticks(run.s_tick),
                          "controller/telemetry": mt.missing_ticks(run.c_tick)},
        "onset_signal": source,
        "onset_threshold_mps": v_thr,
        "leader_onsets_s": asdict(onsets),
        "fsm_detections_s": asdict(detections),
        "detection_delays_s": delays,
        "fsm_switches": [asdict(s) for s in switches],
        "n_fsm_switches": len(switches),
        "cvp_fit_beam": fit.as_dict() if fit else None,
        "cvp_fit_admittance_v": fit_a.as_dict() if fit_a else None,
        "x0_minus_xd_m": {"median_abs_in_V": gap.median, "max_abs_in_V": gap.max, "samples_in_V": gap.n},
        "co_contraction_N": {"start": cc_start, "end": cc_end},
        "planar": is_planar(run),
        "leader_force_x": {"motion": lead_motion.as_dict() if lead_motion else None,
                           "motion_window_s": list(t_motion), "whole": lead_whole.as_dict()},
        "leader_force_plane": {"motion": plane_motion.as_dict() if plane_motion else None,
                               "motion_window_s": list(t_motion), "whole": plane_whole.as_dict()},
        "reach_m": {"initial": reach0, "rms_dev": float(np.sqrt(np.mean(dev**2))),
                    "max_abs_dev": float(np.max(np.abs(dev)))},
        "fell": fell,
        "fell_at_s": t_fall,
        "cvp_fit_until_s": t_fall if fell else t1,
        "peak_torque_ratio": float(run.peak_torque_ratio.max()),
        "p99_torque_ratio": _p99_torque_ratio(run),
    }
    r = fit.r if fit else None
    known = [d for d in delays.values() if d is not None]
    out["goals"] = {
        "cvp_fit_r_at_least_0.99": None if r is None else bool(r >= 0.99),
        "detection_delays_under_0.5_s": bool(known) and all(0 <= d < 0.5 for d in known),
    }
    # NaN and infinities (an undefined correlation, say) become null
    return json.loads(json.dumps(out, default=_plain), parse_constant=lambda _: None)


def fmt(x: Any, unit: str = "", digits: int = 3) -> str:
    """A figure as the report prints it: `digits` significant digits and its unit, "-" for none."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}{unit}" if abs(x) < 1e4 else f"{x:.4e}{unit}"
    return f"{x}{unit}"


def table(m: dict[str, Any]) -> str:
    """The metrics as a printed table."""
    d, on, det = m["detection_delays_s"], m["leader_onsets_s"], m["fsm_detections_s"]
    fit, lf = m["cvp_fit_beam"] or {}, m["leader_force_x"]
    motion = lf["motion"] or {}
    rows = [
        ("recording", m["recording"]),
        ("times", "from the first state received"),
        ("mode", m["mode"]),
        ("duration", fmt(m["duration_s"], " s")),
        ("missing ticks (state / telemetry)", f"{m['missing_ticks']['sim/state']} / "
                                              f"{m['missing_ticks']['controller/telemetry']}"),
        ("FSM switches", str(m["n_fsm_switches"])),
    ]
    t0 = m["t_first_s"]

    def rel(t: float | None) -> str:
        return fmt(None if t is None else t - t0, " s")

    for name in ("start", "move_back", "stop"):
        rows.append((f"{name}: leader onset / FSM / delay",
                     f"{rel(on[name])} / {rel(det[name])} / {fmt(d[name], ' s')}"))
    rows += [
        ("4-CVP fit of beam v: r (paper 0.997)", fmt(fit.get("r"), "", 4)),
        ("  V1, V2", f"{fmt(fit.get('V1'), ' m/s')}, {fmt(fit.get('V2'), ' m/s')}"),
        ("  switch times", ", ".join(f"{x - t0:.2f}" for x in fit.get("times", ())) or "-"),
        ("|x0 - x_d| in V: median / max (paper ~0.3)",
         f"{fmt(m['x0_minus_xd_m']['median_abs_in_V'], ' m')} / {fmt(m['x0_minus_xd_m']['max_abs_in_V'], ' m')}"),
        ("co-contraction F: start / end", f"{fmt(m['co_contraction_N']['start'], ' N')} / "
                                          f"{fmt(m['co_contraction_N']['end'], ' N')}"),
        ("leader force x in motion: RMS / peak", f"{fmt(motion.get('rms'), ' N')} / {fmt(motion.get('peak'), ' N')}"),
    ]
    if m["planar"]:
        plane = m["leader_force_plane"]["motion"] or {}
        rows.append(("leader |force| in the plane in motion: RMS / peak",
                     f"{fmt(plane.get('rms'), ' N')} / {fmt(plane.get('peak'), ' N')}"))
        motion = plane
    rows += [
        ("leader work in motion" + (" (in the plane)" if m["planar"] else ""), fmt(motion.get("work"), " J")),
        ("reach deviation: RMS / max",
         f"{fmt(m['reach_m']['rms_dev'], ' m')} / {fmt(m['reach_m']['max_abs_dev'], ' m')}"),
        ("fell", fmt(m["fell"])
         + (f" at {m['fell_at_s'] - t0:.2f} s (fits and effort in motion end there)" if m["fell"] else "")),
        ("joint torque / limit: p99 over ticks / peak",
         f"{fmt(m['p99_torque_ratio'])} / {fmt(m['peak_torque_ratio'])}"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


# -- figures -----------------------------------------------------------------------------------


def figures(run: Run, m: dict[str, Any], out: Path) -> list[Path]:
    """Write the PNG figures; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = float(run.s_t[0])
    tc, ts = run.c_t - t0, run.s_t - t0
    switch_t = [s["t"] - t0 for s in m["fsm_switches"]]
    title = f"{Path(run.path).name} ({m['mode']})"
    paths = []

    t_fall = None if m["fell_at_s"] is None else m["fell_at_s"] - t0
    s_ok = np.ones(ts.shape, bool) if t_fall is None else ts <= t_fall
    c_ok = np.ones(tc.shape, bool) if t_fall is None else tc <= t_fall

    def switches(ax) -> None:
        for t in switch_t:
            ax.axvline(t, color="k", linestyle=":", linewidth=0.8)
        if t_fall is not None:
            ax.axvline(t_fall, color="tab:red", linewidth=1.5, label="fall")

    def limits(ax, *series: np.ndarray) -> None:
        """y range of the data before a fall (what happens after it would flatten the rest)."""
        if t_fall is None:
            return
        lo = min(float(np.min(y)) for y in series if y.size)
        hi = max(float(np.max(y)) for y in series if y.size)
        pad = 0.15 * max(hi - lo, 1e-3)
        ax.set_ylim(lo - pad, hi + pad)

    def save(fig, ax, name: str) -> None:
        """Legend and grid on `ax`, then the figure into `out/name`."""
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)

    # Fig. 5: trajectories; the leader's hand target shifted so that it starts where x starts
    fig, ax = plt.subplots(figsize=(9, 4.5))
    lead_x = run.leader_target[:, 0] - run.leader_target[0, 0] + run.x[0]
    if run.leader_active.any():
        ax.plot(ts, lead_x, color="tab:blue", linewidth=0.8, linestyle="--", label="leader target (shifted)")
    ax.plot(tc, run.x_0, color="0.7", linewidth=2.0, label="$x_0$")
    ax.plot(tc, run.x_d, color="0.35", linewidth=1.5, label="$x_d$")
    ax.plot(tc, run.x, color="k", linewidth=1.0, label="$x$")
    ax.plot(tc, run.X, color="tab:red", linestyle=":", linewidth=1.5, label="$X$")
    switches(ax)
    limits(ax, run.x[c_ok], run.x_d[c_ok], run.x_0[c_ok], run.X[c_ok])
    ax.set(xlabel="time [s]", ylabel="position along x [m]", title=f"Trajectories (Fig. 5) - {title}")
    save(fig, ax, "fig5_trajectories.png")

    # Fig. 6: velocities, with the beam's and its four-CVP fit
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(ts, run.beam_vel[:, 0], color="tab:cyan", linewidth=0.6, label="beam velocity")
    fit = m["cvp_fit_beam"]
    if fit:
        ax.plot(ts, mt.four_cvp(run.s_t, fit["V1"], fit["V2"], fit["times"]), color="tab:green",
                linestyle="--", linewidth=1.2, label=f"4-CVP fit of the beam (r = {fit['r']:.3f})")
    ax.plot(tc, run.xdot, color="k", linewidth=1.0, label="$v$")
    ax.plot(tc, run.v_d, color="0.45", linewidth=1.5, label="$v_d$")
    ax.plot(tc, run.V, color="tab:red", linestyle=":", linewidth=1.5, label="$V$")
    switches(ax)
    limits(ax, run.beam_vel[s_ok, 0], run.xdot[c_ok], run.v_d[c_ok], run.V[c_ok])
    ax.set(xlabel="time [s]", ylabel="velocity along x [m/s]", title=f"Velocities (Fig. 6) - {title}")
    save(fig, ax, "fig6_velocities.png")

    # Fig. 7: forces
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(ts, run.leader_force[:, 0], color="tab:blue", linewidth=0.6, label="leader force on the beam")
    ax.plot(tc, run.F_passive, color="0.5", linestyle="--", linewidth=1.2, label=r"$F_{passive} = -b\,v$")
    ax.plot(tc, run.F, color="k", linewidth=1.0, label="$F$ (robot on the object)")
    switches(ax)
    limits(ax, run.leader_force[s_ok, 0], run.F[c_ok], run.F_passive[c_ok])
    ax.axhline(0.0, color="0.8", linewidth=0.8)
    ax.set(xlabel="time [s]", ylabel="force along x [N]", title=f"Forces (Fig. 7) - {title}")
    save(fig, ax, "fig7_forces.png")

    # top view: the leader's hand and the robot, its heading, its footprints
    view = top_view(run, t_end=None if t_fall is None else t_fall + t0)
    paths_drawn = [(view.beam, "beam centre", "tab:brown", 0.8), (view.base, "robot base", "tab:purple", 1.4)]
    if view.leader is not None:
        paths_drawn.append((view.leader, "leader's hand", "tab:green", 1.4))
    # a 1-DoF run barely leaves y = 0: keep at least a metre across so the paths read as lines
    drawn = np.concatenate([xy for xy, *_ in paths_drawn])
    lo, hi = drawn.min(axis=0) - 0.3, drawn.max(axis=0) + 0.3
    mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 0.5)
    fig, ax = plt.subplots(figsize=(8, float(np.clip(8 * half[1] / half[0], 3.0, 8.0)) + 1.2))
    L, W, _ = SoleCfg().size
    corners = np.array([[L / 2, W / 2], [-L / 2, W / 2], [-L / 2, -W / 2], [L / 2, -W / 2]])
    for i, (x, y, yaw, side) in enumerate(view.footprints):
        c, sn = math.cos(yaw), math.sin(yaw)
        poly = corners @ np.array([[c, sn], [-sn, c]]) + (x, y)
        color = {"left": "tab:blue", "right": "tab:red"}.get(side, "0.5")
        ax.fill(poly[:, 0], poly[:, 1], facecolor=color, alpha=0.15, edgecolor=color, linewidth=0.6,
                label="footprints (blue left, red right)" if i == 0 else None)
    for xy, label, color, width in paths_drawn:
        ax.plot(xy[:, 0], xy[:, 1], color=color, linewidth=width, label=label)
        ax.plot(xy[0, 0], xy[0, 1], "o", color=color, markersize=5)
        ax.plot(xy[-1, 0], xy[-1, 1], "s", color=color, markersize=5)
    if view.heading_yaw.size:
        ax.quiver(view.heading_xy[:, 0], view.heading_xy[:, 1], np.cos(view.heading_yaw), np.sin(view.heading_yaw),
                  color="tab:purple", angles="xy", scale_units="xy", scale=1 / HEADING_ARROW, width=0.003,
                  label="robot heading (every 0.5 s)")
    ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
    ax.set_ylim(mid[1] - half[1], mid[1] + half[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"Top view (o start, ■ end) - {title}")
    save(fig, ax, "paths_top.png")
    return paths


def report(recording: str | Path, out: str | Path | None = None,
           t_end: float | None = None) -> tuple[dict[str, Any], list[Path]]:
    """Analyse a recording (up to simulation time `t_end`) and write its figures and metrics.json;
    returns (metrics, files)."""
    recording = Path(recording)
    if not recording.is_file():
        raise ValueError(f"{recording}: no such file")
    out = Path(out) if out is not None else recording.with_name(recording.stem + "_report")
    return write_report(until(load_run(recording), t_end), out)


def write_report(run: Run, out: Path) -> tuple[dict[str, Any], list[Path]]:
    """Analyse a loaded run and write its figures and metrics.json into `out`; returns (metrics, files)."""
    out.mkdir(parents=True, exist_ok=True)
    m = analyse(run)
    files = figures(run, m, out)
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    return m, [*files, out / "metrics.json"]


@dataclass(frozen=True)
class ReportCfg:
    """`cocarry report`'s settings."""

    until: float | None = num(None, ge=0.0, le=1e7, unit="s")  # analyse up to this simulation time (None: all)

    def __post_init__(self) -> None:
        check(self)


FLAGS = (Flag("--until", "until", "analyse up to this simulation time only (default: all of it)", metavar="T"),)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file written by `cocarry record`")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default RUN_report/)")
    add_flags(parser, ReportCfg(), FLAGS)


def run(args: argparse.Namespace) -> int:
    cfg = from_flags(ReportCfg(), args, FLAGS)
    m, files = report(args.recording, args.out, cfg.until)
    print(table(m))
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0
