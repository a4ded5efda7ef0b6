"""`cocarry experiment paper`: the paper's transport task (Section V) with a scripted leader, once
with the proactive follower (mode `follower`) and once with the passive one (mode `passive`).

Starts the services in lockstep (`cocarry up --headless --lockstep` on a free port and a unique rig)
unless `--connect` names running ones; for each follower: reset the scene, set the mode, record
(`cocarry record`), lead the `paper` profile to its end, stop the recorder, write the run's report.
Then compares the leader's effort under both (RMS force and work, their ratio) into
DIR/comparison.json and a printed table. The goals are reported as met or not, never tuned for.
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
from pathlib import Path
from typing import Any

from protocol.client import RigClient
from protocol.keys import check_name
from protocol.session import ZenohCfg
from services.processes import cocarry_argv, free_port, interrupt, spawn, wait_port
from services.runtime import setup_logging
from tools import report as rp
from tools.lead import Progress, format_progress, lead
from tools.profiles import ARM_PRESETS, ProfileOpts, paper

FOLLOWERS = ("follower", "passive")
GOAL_R = 0.99  # CVP fit correlation (human dyads 0.997, Section II-D)
GOAL_DELAY = 0.5  # [s] detection delays
GOAL_EFFORT_RATIO = 0.5  # leader effort under the proactive follower / under the passive one


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=("paper",), help="the experiment (paper: Section V's transport task)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default experiment-<time>/)")
    parser.add_argument("--short", action="store_true", help="a shorter transport (0.6 m; tests)")
    parser.add_argument("--connect", default=None, metavar="ENDPOINT",
                        help="use services already running behind this router instead of starting them")
    parser.add_argument("--rig", default=None, help="rig of the running services (with --connect)")
    parser.add_argument("--stiffness", choices=tuple(ARM_PRESETS), default=None,
                        help="human-arm impedance preset given to the simulator it starts (default: the "
                             "simulator's own, which is `normal`)")
    parser.add_argument("--ready-timeout", type=float, default=120.0, help="[s] wait for the services")


class Recorder:
    """A `cocarry record` subprocess; `start` returns once it has received its first message."""

    def __init__(self, out: Path, rig: str, endpoint: str) -> None:
        self.out = out
        self.lines: queue.Queue[str] = queue.Queue()
        self.log: list[str] = []
        self.proc = spawn(cocarry_argv("record", str(out), "--rig", rig, "--connect", endpoint),
                          stderr=subprocess.PIPE)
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

    def stop(self) -> int:
        interrupt(self.proc, timeout=20.0)
        rc = self.proc.returncode
        while not self.lines.empty():
            self.log.append(self.lines.get())
        return rc


def _progress_printer(label: str):
    tty = sys.stderr.isatty()
    last = [0.0]

    def show(p: Progress) -> None:
        line = f"[{label}] " + format_progress("paper", p)
        if tty:
            print(f"\r{line}\033[K", end="", file=sys.stderr, flush=True)
        elif time.monotonic() - last[0] >= 5.0:
            print(line, file=sys.stderr, flush=True)
            last[0] = time.monotonic()

    return show, tty


def run_one(client: RigClient, endpoint: str, mode: str, out: Path, short: bool, log) -> dict[str, Any]:
    """Reset, set the follower `mode`, record while leading the paper profile; returns its metrics."""
    if not client.reset():
        raise RuntimeError("the simulator refused the reset")
    got = client.set_mode(mode)
    if got != mode:
        raise RuntimeError(f"the controller is in mode {got!r} after asking for {mode!r}")
    profile = paper(ProfileOpts(short=short))
    mcap = out / f"{mode}.mcap"
    rec = Recorder(mcap, client.keys.rig, endpoint)
    try:
        rec.wait_for("first message received", timeout=30.0)
        log.info("%s: leading the paper profile (%.1f s of simulation time), recording into %s",
                 mode, profile.duration, mcap)
        show, tty = _progress_printer(mode)
        result = lead(client, profile, on_progress=show)
        if tty:
            print(file=sys.stderr)
    finally:
        rc = rec.stop()
    if rc != 0:
        raise RuntimeError(f"`cocarry record` exited with status {rc}: {rec.log[-3:]}")
    log.info("%s: %d targets over %.1f s of simulation time in %.1f s wall%s", mode, result.sent,
             result.t_end - result.t_start, result.wall_s,
             f"; the robot FELL at {result.fell_at:.2f} s" if result.fell_at is not None else "")
    metrics, _ = rp.report(mcap, out / mode)
    print(f"\n== {mode} ==\n{rp.table(metrics)}\n", flush=True)
    return metrics


def _effort(m: dict[str, Any]) -> dict[str, Any]:
    motion = m["leader_force_x"]["motion"] or {}
    return {"leader_rms_N": motion.get("rms"), "leader_peak_N": motion.get("peak"),
            "leader_work_J": motion.get("work"), "fell": m["fell"]}


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def compare(metrics: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The proactive-vs-passive comparison and the goals, from each run's metrics."""
    pro, pas = metrics["follower"], metrics["passive"]
    e_pro, e_pas = _effort(pro), _effort(pas)
    rms_ratio = _ratio(e_pro["leader_rms_N"], e_pas["leader_rms_N"])
    work_ratio = _ratio(e_pro["leader_work_J"], e_pas["leader_work_J"])
    fit = pro["cvp_fit_beam"] or {}
    delays = pro["detection_delays_s"]
    known = [d for d in delays.values() if d is not None]
    return {
        "proactive": e_pro,
        "passive": e_pas,
        "rms_ratio_proactive_over_passive": rms_ratio,
        "work_ratio_proactive_over_passive": work_ratio,
        "proactive_cvp_fit_r": fit.get("r"),
        "proactive_detection_delays_s": delays,
        "goals": {
            f"cvp_fit_r >= {GOAL_R}": None if fit.get("r") is None else fit["r"] >= GOAL_R,
            f"detection delays < {GOAL_DELAY} s": len(known) == 3 and all(0 <= d < GOAL_DELAY for d in known),
            f"leader RMS force ratio <= {GOAL_EFFORT_RATIO}": None if rms_ratio is None
            else rms_ratio <= GOAL_EFFORT_RATIO,
        },
    }


def comparison_table(c: dict[str, Any]) -> str:
    f = rp.fmt
    rows = [("", "proactive", "passive")]
    for key, unit in (("leader_rms_N", " N"), ("leader_peak_N", " N"), ("leader_work_J", " J"), ("fell", "")):
        rows.append((key, f(c["proactive"][key], unit), f(c["passive"][key], unit)))
    rows.append(("RMS ratio (goal <= 0.5)", f(c["rms_ratio_proactive_over_passive"]), ""))
    rows.append(("work ratio", f(c["work_ratio_proactive_over_passive"]), ""))
    rows.append(("CVP fit r (goal >= 0.99)", f(c["proactive_cvp_fit_r"], "", 4), ""))
    for name, d in c["proactive_detection_delays_s"].items():
        rows.append((f"delay {name} (goal < 0.5 s)", f(d, " s"), ""))
    for goal, ok in c["goals"].items():
        rows.append((f"goal: {goal}", "met" if ok else ("n/a" if ok is None else "NOT met"), ""))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    return "\n".join(f"{a:<{w0}}  {b:<{w1}}  {c_}" for a, b, c_ in rows)


def run(args: argparse.Namespace) -> int:
    log = setup_logging("experiment")
    out = args.out or Path(f"experiment-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    up = None
    if args.connect:
        if args.stiffness:
            raise ValueError("--stiffness applies to the simulator the experiment starts, not with --connect")
        if not args.rig:
            raise ValueError("--connect needs --rig (the rig of the running services)")
        endpoint, rig = args.connect, check_name("rig", args.rig)
    else:
        port = free_port()
        endpoint, rig = f"tcp/127.0.0.1:{port}", f"experiment-{os.getpid()}"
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
        with RigClient(rig, ZenohCfg(connect=(endpoint,))) as client:
            client.wait_alive(["sim", "controller"], timeout=args.ready_timeout)
            metrics = {mode: run_one(client, endpoint, mode, out, args.short, log) for mode in FOLLOWERS}
        comparison = compare(metrics)
        comparison["leader_arm"] = args.stiffness or "the simulator's default"
        comparison["profile"] = {"name": "paper", "short": args.short,
                                 "duration_s": paper(ProfileOpts(short=args.short)).duration}
        (out / "comparison.json").write_text(json.dumps(comparison, indent=2) + "\n")
        print("== proactive vs passive follower ==")
        print(comparison_table(comparison))
        print(f"wrote {out / 'comparison.json'} and the reports in {out}/follower/ and {out}/passive/")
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
