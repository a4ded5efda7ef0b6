"""`cocarry experiment paper`: the paper's transport task (Section V) with a scripted leader, once
with the proactive follower (mode `follower`) and once with the passive one (mode `passive`);
`--profiles` adds the other scripted leaders of `tools.profiles`, each led under both followers,
the planar ones (`sideways`, `corner`, `circle`) too; the profile flags (`--distance`, `--radius`,
`--speed`, ...) shape those, never the paper's task, whose figures stay the paper's.

Starts the services in lockstep (`cocarry up --headless --lockstep` on a free port and a unique rig)
unless `--connect` or `--zenoh-config` names running ones (`--zenoh-config DIR/leader.json5`
joins a rig that `cocarry up --secure DIR` runs, as its `leader` role: the role may put the
leader's hand, query `sim/*` and `controller/*` and read everything, which is all an experiment
does; its recorder joins with the same file). Each run: pause the simulation, start recording (`cocarry
record`, or `cocarry record --foxglove` with `--foxglove`: the form Foxglove opens, which the
report reads as well), set the mode, reset the scene, lead the profile to its end, stop the
recorder, write the run's report up to the profile's end. The leader answers every state in
lockstep, and its first target resumes the simulation, so every run starts on tick 0 with the
leader in step: two experiments write the same figures (services/simulator.py says how lockstep
waits for a leader).

A planar profile's leader effort is |F| on the ground plane and its work F·v on the plane
(`tools.report`: `leader_force_plane`); the others' stays along the transport axis x.

The comparison of a profile's two runs covers their common span: the whole profile, or up to the
first fall when a follower falls (said in the table and in comparison.json); each run's own
report covers the whole profile. Printed as a table and written to DIR/comparison.json. The goals
are reported as met or not, never tuned for.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cfg import Flag, add_flags, check, from_flags, num
from protocol.client import RigClient
from protocol.keys import CONTROLLER_TELEMETRY, SIM_STATE, check_name
from protocol.session import ZenohCfg, resolve_zenoh_cfg
from protocol.vocabulary import StopCause
from services.processes import cocarry_argv, free_port, interrupt, spawn, wait_port
from services.runtime import setup_logging
from tools import report as rp
from tools.lead import PROFILE_FLAGS, Progress, format_progress, lead
from tools.profiles import ARM_PRESETS, BUILTIN, PLANAR, Profile, ProfileOpts, build_profile, paper
from tools.record import read_messages

FOLLOWERS = ("follower", "passive")  # controller modes, the proactive one first
LABELS = {"follower": "proactive", "passive": "passive"}
GOAL_R = 0.99  # CVP fit correlation (human dyads 0.997, Section II-D)
GOAL_DELAY = 0.5  # [s] detection delays
GOAL_EFFORT_RATIO = 0.5  # leader effort under the proactive follower / under the passive one


@dataclass(frozen=True)
class ExperimentCfg:
    """`cocarry experiment`'s own numbers."""

    ready_timeout: float = num(120.0, gt=0.0, le=3600.0, unit="s")  # wait this long for the services

    def __post_init__(self) -> None:
        check(self)


FLAGS = (Flag("--ready-timeout", "ready_timeout", "wait this long for the services"),)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=("paper",), help="the experiment (paper: Section V's transport task)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default experiment-<time>/)")
    parser.add_argument("--short", action="store_true", help="shorter profiles (the paper's transport 0.6 m; tests)")
    parser.add_argument("--profiles", default="", metavar="NAME,...",
                        help=f"other scripted leaders to run after the paper's task, each under both followers "
                             f"({', '.join(p for p in BUILTIN + PLANAR if p != 'paper')}, or all)")
    parser.add_argument("--connect", default=None, metavar="ENDPOINT",
                        help="use services already running behind this router instead of starting them")
    parser.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE.json5",
                        help="use services already running, joining them with this zenoh client "
                             "configuration (e.g. DIR/leader.json5 of `cocarry up --secure DIR`: its "
                             "endpoint, CA and credentials; --connect overrides its endpoint)")
    parser.add_argument("--rig", default=None, help="rig of the running services (with --connect or --zenoh-config)")
    parser.add_argument("--stiffness", choices=tuple(ARM_PRESETS), default=None,
                        help="human-arm impedance preset given to the simulator it starts (default: the "
                             "simulator's own, which is `normal`)")
    parser.add_argument("--foxglove", action="store_true",
                        help="record each run in the form Foxglove opens (`cocarry record --foxglove`)")
    add_flags(parser, ExperimentCfg(), FLAGS)
    g = parser.add_argument_group("the profiles --profiles adds (the paper's task keeps its own)")
    add_flags(g, ProfileOpts(), PROFILE_FLAGS)


def profile_names(spec: str) -> list[str]:
    """The profiles `--profiles` names, after the paper's task, each once; ValueError naming an unknown one."""
    names = ["paper"]
    known = BUILTIN + PLANAR
    for item in (x.strip() for x in spec.split(",")):
        if item == "all":
            names += known
        elif item in known:
            names.append(item)
        elif item:
            raise ValueError(f"--profiles: unknown profile {item!r}: choose from {', '.join(known)} or all")
    return list(dict.fromkeys(names))


class Recorder:
    """A `cocarry record` subprocess; `start` returns once it has received its first message."""

    FLUSH_S = 0.1  # [s] how often it completes a chunk (what `wait_recorded` can read)

    def __init__(self, out: Path, rig: str, zenoh_args: list[str], foxglove: bool = False) -> None:
        """`zenoh_args`: how it joins the rig (`--connect ENDPOINT`, `--zenoh-config FILE`);
        `foxglove`: record the form Foxglove opens (`cocarry record --foxglove`), which
        `read_messages`, and so the report, read as well."""
        self.out = out
        self.lines: queue.Queue[str] = queue.Queue()
        self.log: list[str] = []
        form = ("--foxglove",) if foxglove else ()
        self.proc = spawn(cocarry_argv("record", str(out), "--rig", rig, *zenoh_args,
                                       "--flush-interval", str(self.FLUSH_S), *form), stderr=subprocess.PIPE)
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stderr is not None
        for raw in self.proc.stderr:
            self.lines.put(raw.decode(errors="replace").rstrip())

    def wait_for(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            self.log.append(line)
            if text in line:
                return
        raise RuntimeError(f"`cocarry record` did not print {text!r} within {timeout} s: {self.log[-5:]}")

    def wait_recorded(self, t: float, timeout: float) -> None:
        """Return once the file holds sim/state and controller/telemetry stamped `t` [s] or later
        since the last reset: messages still on their way when the recorder stops are lost."""
        t_ns = round(t * 1e9)
        wanted = (f"/{SIM_STATE}", f"/{CONTROLLER_TELEMETRY}")
        deadline = time.monotonic() + timeout
        while True:
            last: dict[str, int] = {}
            for rec in read_messages(self.out):
                key = next((k for k in wanted if rec.key.endswith(k)), None)
                if key is not None:
                    last[key] = rec.publish_time  # in order: after a reset, times start again
            if all(last.get(k, -1) >= t_ns for k in wanted):
                return
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError(f"`cocarry record` has not written the states up to t = {t:.3f} s "
                                   f"within {timeout} s")
            time.sleep(self.FLUSH_S)

    def stop(self) -> int:
        interrupt(self.proc, timeout=20.0)
        rc = self.proc.returncode
        while not self.lines.empty():
            self.log.append(self.lines.get())
        return rc


def _progress_printer(label: str, profile: str):
    tty = sys.stderr.isatty()
    last = [0.0]

    def show(p: Progress) -> None:
        line = f"[{label}] " + format_progress(profile, p)
        if tty:
            print(f"\r{line}\033[K", end="", file=sys.stderr, flush=True)
        elif time.monotonic() - last[0] >= 5.0:
            print(line, file=sys.stderr, flush=True)
            last[0] = time.monotonic()

    return show, tty


@dataclass(frozen=True)
class RunResult:
    """One profile led under one follower: the recording up to the profile's end, and its report."""

    profile: str
    mode: str
    run: rp.Run
    metrics: dict[str, Any]


def run_name(profile: str, mode: str) -> str:
    """The run's file stem in the output directory (the paper's runs keep the bare mode)."""
    return mode if profile == "paper" else f"{profile}-{mode}"


def release_stop(client: RigClient, log, name: str) -> tuple[str, ...]:
    """Start a run without the last run's protective stop: a stop still latched by a protective
    cause (a fall after the last run's end latches "fallen"; the scene has been reset since) is
    released, with a warning that names its causes; returns them (empty if none was engaged).
    An operator's emergency stop is not the experiment's to release: RuntimeError, as when the
    stop stays engaged after its release (its cause holds in the new scene)."""
    state = client.estop_state()
    if not state.engaged:
        return ()
    causes = tuple(str(c) for c in state.causes)
    if StopCause.OPERATOR in state.causes:
        raise RuntimeError(f"{name}: the operator's emergency stop is engaged; release it "
                           "(`cocarry estop --release`) to run the experiment")
    log.warning("%s: the controller's safety stop was still engaged (%s) from before the reset; "
                "releasing it for this run", name, ", ".join(causes) or "no cause given")
    if client.estop(False).engaged:
        raise RuntimeError(f"{name}: the safety stop stays engaged after its release ({', '.join(causes)})")
    return causes


def run_one(client: RigClient, zenoh_args: list[str], profile: Profile, mode: str, out: Path, log,
            foxglove: bool = False) -> RunResult:
    """Record one run of `profile` under the follower `mode` from tick 0 (in the Foxglove form
    with `foxglove`); returns it with its report.

    The simulation is paused before the reset and resumed by the leader's first target: the leader
    is in lockstep from tick 0 on, and the recorder, started before the reset, has every tick. A
    safety stop latched before the reset (`release_stop`) is released: otherwise the robot of the
    run after one that fell stands stopped while the leader pulls it over.
    """
    name = run_name(profile.name, mode)
    mcap = out / f"{name}.mcap"
    client.pause(True)
    rec = Recorder(mcap, client.keys.rig, zenoh_args, foxglove=foxglove)
    try:
        rec.wait_for("first message received", timeout=30.0)
        got = client.set_mode(mode)
        if got != mode:
            raise RuntimeError(f"the controller is in mode {got!r} after asking for {mode!r}")
        if not client.reset():
            raise RuntimeError("the simulator refused the reset")
        # every state from before the reset is delivered once this one is: the leader sees tick 0 first
        client.wait_state(timeout=10.0, predicate=lambda s: s.tick == 0)
        release_stop(client, log, name)
        log.info("%s, %s follower: leading (%.1f s of simulation time), recording into %s",
                 profile.name, LABELS[mode], profile.duration, mcap)
        show, tty = _progress_printer(LABELS[mode], profile.name)
        result = lead(client, profile, on_progress=show, on_first_target=lambda: client.pause(False))
        if tty:
            print(file=sys.stderr)
        rec.wait_recorded(result.t_end, timeout=30.0)
    finally:
        rc = rec.stop()
    if rc != 0:
        raise RuntimeError(f"`cocarry record` exited with status {rc}: {rec.log[-3:]}")
    log.info("%s, %s follower: %d targets over %.1f s of simulation time in %.1f s wall%s", profile.name,
             LABELS[mode], result.sent, result.t_end - result.t_start, result.wall_s,
             f"; the robot FELL at {result.fell_at:.2f} s" if result.fell_at is not None else "")
    run = rp.until(rp.load_run(mcap), result.t_end)
    metrics, _ = rp.write_report(run, out / name)
    print(f"\n== {profile.name}, {LABELS[mode]} follower ==\n{rp.table(metrics)}\n", flush=True)
    return RunResult(profile.name, mode, run, metrics)


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def _rel(t: float | None, t0: float) -> float | None:
    return None if t is None else t - t0


def figures(m: dict[str, Any], own: dict[str, Any]) -> dict[str, Any]:
    """A run's figures in the comparison: from `m`, its metrics over the common span, and, for
    the fall, from `own`, its metrics over the whole profile."""
    motion = rp.leader_effort(m)["motion"] or {}
    fit = m["cvp_fit_beam"] or {}
    return {
        "planar": m["planar"],
        "leader_rms_N": motion.get("rms"), "leader_peak_N": motion.get("peak"), "leader_work_J": motion.get("work"),
        "detection_delays_s": m["detection_delays_s"], "cvp_fit_r": fit.get("r"),
        "torque_p99": m["p99_torque_ratio"], "torque_peak": m["peak_torque_ratio"],
        "fell": own["fell"], "fell_at_s": _rel(own["fell_at_s"], own["t_first_s"]),
    }


def compare_profile(runs: dict[str, RunResult]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A profile's two runs over their common span: (its summary, one entry per follower)."""
    pro, pas = runs["follower"], runs["passive"]
    t0 = min(float(r.run.s_t[0]) for r in (pro, pas))
    t_end = min(float(r.run.s_t[-1]) for r in (pro, pas))
    falls = sorted((r.metrics["fell_at_s"], LABELS[r.mode]) for r in (pro, pas) if r.metrics["fell"])
    if falls:
        t_end = min(t_end, falls[0][0])
        note = f"up to the {falls[0][1]} follower's fall at {falls[0][0] - t0:.2f} s"
    else:
        note = "the whole profile"
    entries = []
    for r in (pro, pas):
        m = rp.analyse(rp.until(r.run, t_end))
        entries.append({"profile": r.profile, "follower": LABELS[r.mode], "mode": r.mode,
                        "span_s": [0.0, t_end - t0], **figures(m, r.metrics)})
    e_pro, e_pas = entries
    summary = {
        "span_s": [0.0, t_end - t0], "span": note,
        "rms_ratio_proactive_over_passive": _ratio(e_pro["leader_rms_N"], e_pas["leader_rms_N"]),
        "work_ratio_proactive_over_passive": _ratio(e_pro["leader_work_J"], e_pas["leader_work_J"]),
    }
    return summary, entries


def compare(results: list[RunResult]) -> dict[str, Any]:
    """The proactive-vs-passive comparison of every profile, and the paper's goals."""
    by_profile: dict[str, dict[str, RunResult]] = {}
    for r in results:
        by_profile.setdefault(r.profile, {})[r.mode] = r
    profiles: dict[str, Any] = {}
    entries: list[dict[str, Any]] = []
    for name, runs in by_profile.items():
        profiles[name], pair = compare_profile(runs)
        entries += pair
    pro, pas = (e for e in entries if e["profile"] == "paper")
    paper_summary = profiles["paper"]
    rms_ratio = paper_summary["rms_ratio_proactive_over_passive"]
    r = pro["cvp_fit_r"]
    known = [d for d in pro["detection_delays_s"].values() if d is not None]

    def effort(e: dict[str, Any]) -> dict[str, Any]:
        return {k: e[k] for k in ("leader_rms_N", "leader_peak_N", "leader_work_J", "fell")}

    return {
        "proactive": effort(pro),
        "passive": effort(pas),
        "span_s": paper_summary["span_s"],
        "span": paper_summary["span"],
        "rms_ratio_proactive_over_passive": rms_ratio,
        "work_ratio_proactive_over_passive": paper_summary["work_ratio_proactive_over_passive"],
        "proactive_cvp_fit_r": r,
        "proactive_detection_delays_s": pro["detection_delays_s"],
        "goals": {
            f"cvp_fit_r >= {GOAL_R}": None if r is None else r >= GOAL_R,
            f"detection delays < {GOAL_DELAY} s": len(known) == 3 and all(0 <= d < GOAL_DELAY for d in known),
            f"leader RMS force ratio <= {GOAL_EFFORT_RATIO}": None if rms_ratio is None
            else rms_ratio <= GOAL_EFFORT_RATIO,
        },
        "profiles": profiles,
        "runs": entries,
    }


def comparison_table(c: dict[str, Any]) -> str:
    """One row per profile and follower, then each profile's span and ratios, then the paper's goals."""
    f = rp.fmt
    rows = [("profile", "follower", "leader RMS", "peak", "work", "delay start/back/stop", "CVP r",
             "torque p99/peak", "fell")]
    for e in c["runs"]:
        d = e["detection_delays_s"]
        name = e["profile"] + ("*" if e.get("planar") else "")
        rows.append((name, e["follower"], f(e["leader_rms_N"], " N"), f(e["leader_peak_N"], " N"),
                     f(e["leader_work_J"], " J"),
                     f"{f(d['start'])} / {f(d['move_back'])} / {f(d['stop'])} s", f(e["cvp_fit_r"], "", 4),
                     f"{f(e['torque_p99'])} / {f(e['torque_peak'])}",
                     f"at {e['fell_at_s']:.2f} s" if e["fell"] else "no"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(f"{v:<{w}}" for v, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    if any(e.get("planar") for e in c["runs"]):
        lines.append("* planar: the leader's |force| and work on the ground plane (x, y); CVP r along x")
    for name, p in c["profiles"].items():
        lines.append(f"{name}: compared over {p['span_s'][0]:.1f}-{p['span_s'][1]:.2f} s ({p['span']}); "
                     f"proactive / passive leader RMS {f(p['rms_ratio_proactive_over_passive'])}, "
                     f"work {f(p['work_ratio_proactive_over_passive'])}")
    for goal, ok in c["goals"].items():
        lines.append(f"paper goal: {goal}: " + ("met" if ok else ("n/a" if ok is None else "NOT met")))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    log = setup_logging("experiment")
    cfg = from_flags(ExperimentCfg(), args, FLAGS)
    names = profile_names(args.profiles)
    opts = ProfileOpts(short=args.short)
    added = from_flags(opts, args, PROFILE_FLAGS)
    profiles = [build_profile(n, opts if n == "paper" else added) for n in names]
    out = args.out or Path(f"experiment-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    up = None
    if args.connect or args.zenoh_config:
        joined = "--connect" if args.connect else "--zenoh-config"
        if args.stiffness:
            raise ValueError(f"--stiffness applies to the simulator the experiment starts, not with {joined}")
        if not args.rig:
            raise ValueError(f"{joined} needs --rig (the rig of the running services)")
        rig = check_name("rig", args.rig)
        zcfg = resolve_zenoh_cfg(config_file=args.zenoh_config, connect=[args.connect] if args.connect else None)
        zenoh_args = [*(["--zenoh-config", str(args.zenoh_config)] if args.zenoh_config else []),
                      *(["--connect", args.connect] if args.connect else [])]
    else:
        port = free_port()
        endpoint, rig = f"tcp/127.0.0.1:{port}", f"experiment-{os.getpid()}"
        zcfg, zenoh_args = ZenohCfg(connect=(endpoint,)), ["--connect", endpoint]
        services_log = open(out / "services.log", "wb")  # noqa: SIM115 - closed in finally
        arm = []
        if args.stiffness:
            preset = ARM_PRESETS[args.stiffness]
            arm = [f"--sim-arg=--leader-stiffness={preset.stiffness}", f"--sim-arg=--leader-damping={preset.damping}"]
        up = spawn(cocarry_argv("up", "--headless", "--lockstep", "--rig", rig, "--listen", endpoint, *arm),
                   stdout=services_log, stderr=subprocess.STDOUT)
        log.info("starting the services (lockstep) on %s, rig '%s'; their log: %s", endpoint, rig,
                 out / "services.log")
    try:
        if up is not None:
            try:
                wait_port(port, 30.0, alive=lambda: up.poll() is None)
            except (TimeoutError, RuntimeError) as exc:
                raise RuntimeError(f"`cocarry up`: {exc}") from None
        with RigClient(rig, zcfg) as client:
            client.wait_alive(["sim", "controller"], timeout=cfg.ready_timeout)
            if not client.model().lockstep:
                raise RuntimeError("the simulator runs in real time: the experiment needs `--lockstep` "
                                   "(its runs would not be reproducible)")
            results = [run_one(client, zenoh_args, p, mode, out, log, foxglove=args.foxglove)
                       for p in profiles for mode in FOLLOWERS]
        comparison = compare(results)
        comparison["leader_arm"] = args.stiffness or "the simulator's default"
        comparison["profile"] = {"name": "paper", "short": args.short, "duration_s": paper(opts).duration}
        for p in profiles:
            comparison["profiles"][p.name]["duration_s"] = p.duration
        (out / "comparison.json").write_text(json.dumps(comparison, indent=2) + "\n")
        print("== proactive vs passive follower ==")
        print(comparison_table(comparison))
        print(f"wrote {out / 'comparison.json'} and the runs' reports in {out}/")
        return 0
    except RuntimeError as exc:
        log.error("%s", exc)
        return 1
    finally:
        if up is not None:
            interrupt(up, timeout=20.0)
            rc = up.returncode
            services_log.close()
            log.info("services stopped (status %s)", rc)
