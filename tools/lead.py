"""`cocarry lead PROFILE`: a scripted leader. Publishes `leader/hand` targets from a profile of
`tools.profiles`, keyed to simulation time, in real time or lockstep, and ends by itself at the
profile's end.

target(t) = leader_handle_pos (sim/model) + profile(t_sim - t_start), t_start being the simulation
time of the first sim/state received.

Real time: the target is recomputed whenever simulation time has advanced by 1/rate since the last
one (so however fast the simulation runs, the hand is commanded at `rate` in simulation time), and
sent when it is recomputed, stamped with the wall clock, and at least every 1/rate of wall time (a
paused simulation keeps a fresh target). Lockstep: the leader answers every state with target(t)
at that state's time t, stamped with t, so the simulator applies it before stepping that very
tick and waits for it as it waits for the controller (see services/simulator.py); the run is then
the same, tick for tick, however loaded the machine, and the same as the in-process loop
(`tools.inprocess.closed_loop`, which `cocarry sweep` runs), which sets the profile's target at
every state too (a target held for 1/rate would lag the profile by half of that). At the end, one
last target stamped with the wall clock tells the simulator to stop waiting.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from cfg import Flag, add_flags, check, from_flags, num
from protocol.client import QueryFailed, RigClient
from protocol.keys import DEFAULT_RIG
from protocol.messages import SimState
from protocol.session import add_zenoh_args, zenoh_cfg_from_args
from services.runtime import LatestSlot, setup_logging
from tools.profiles import ARM_PRESETS, BUILTIN, PLANAR, Profile, ProfileOpts, build_profile

MIN_RATE = 50.0  # [Hz]
_TIME_EPS = 1e-9  # [s] the rounding of a simulation time summed from ticks


@dataclass(frozen=True)
class LeaderScript:
    """The pure core: where the leader's hand should be at simulation time t."""

    profile: Profile
    origin: tuple[float, float, float]  # [m] leader_handle_pos
    t_start: float  # [s] simulation time at which the profile starts

    def elapsed(self, t_sim: float) -> float:
        return t_sim - self.t_start

    def target(self, t_sim: float) -> tuple[float, float, float]:
        dx, dy, dz = self.profile.offset(self.elapsed(t_sim))
        return self.origin[0] + dx, self.origin[1] + dy, self.origin[2] + dz

    def done(self, t_sim: float) -> bool:
        # simulation time sums the ticks' dt: 14.625 s of profile end at t = 14.62499999999733
        return self.elapsed(t_sim) >= self.profile.duration - _TIME_EPS


@dataclass(frozen=True)
class Progress:
    """What the status line shows."""

    elapsed: float  # [s] simulation time since the start
    duration: float  # [s]
    target: tuple[float, float, float]
    state: SimState
    fsm: str


@dataclass(frozen=True)
class LeadResult:
    sent: int  # leader/hand messages published
    t_start: float  # [s] simulation time
    t_end: float  # [s]
    wall_s: float  # [s] wall time the profile took
    peak_leader_force: float  # [N] max |leader_force| on the ground plane (x, y) seen
    fell_at: float | None  # [s] simulation time of the first fallen state, if any


class LeadError(RuntimeError):
    """The run could not go on (no simulator, a stall, a reset)."""


def lead(client: RigClient, profile: Profile, rate: float = 100.0, wait: float = 30.0, stall: float = 15.0,
         on_progress: Callable[[Progress], None] | None = None, stop: threading.Event | None = None,
         on_first_target: Callable[[], object] | None = None) -> LeadResult:
    """Drive the rig's leader hand through `profile` to its end; returns what happened.

    `on_first_target` is called once, when a state shows that the simulator applied the first
    target (a paused simulation applies it too: `cocarry experiment` resumes it there, so that the
    profile starts at the tick it paused on).
    """
    if not rate >= MIN_RATE:
        raise ValueError(f"--rate must be at least {MIN_RATE:g} Hz, got {rate}")
    model = client.model(timeout=wait)
    slot: LatestSlot[SimState] = LatestSlot()
    client.on_state(slot.put)
    client.latest_telemetry()  # subscribe, for the FSM state in the status line
    first = slot.wait(wait)
    if first is None:
        raise LeadError(f"no sim/state on rig '{client.keys.rig}' within {wait} s")
    script = LeaderScript(profile, tuple(model.leader_handle_pos), first.t)  # type: ignore[arg-type]
    period = 1.0 / rate
    lockstep = first.lockstep
    state = first
    last_sim = -1e9  # [s] simulation time the target was last computed at
    answered = -1.0  # [s] simulation time of the state last answered (lockstep)
    first_stamp: float | None = None  # the stamp of the first target sent, until a state echoes it
    last_wall = 0.0
    last_shown = 0.0
    sent = 0
    peak = 0.0
    fell_at = None
    target = script.target(state.t)
    wall0 = time.monotonic()
    last_state_wall = wall0
    while stop is None or not stop.is_set():
        new = slot.wait(period)
        now = time.monotonic()
        if new is not None:
            if new.t < state.t - 1e-9:
                raise LeadError(f"simulation time went back from {state.t:.3f} s to {new.t:.3f} s (reset?)")
            state, last_state_wall = new, now
            peak = max(peak, math.hypot(state.leader_force[0], state.leader_force[1]))
            if state.fallen and fell_at is None:
                fell_at = state.t
        elif now - last_state_wall > stall:
            raise LeadError(f"no sim/state for {stall} s (simulator stopped or paused?)")
        if first_stamp is not None and state.leader_active and state.leader_stamp == first_stamp:
            first_stamp = None
            if on_first_target is not None:
                on_first_target()
        finished = script.done(state.t)
        due_sim = finished or state.t - last_sim >= period - 1e-9
        due = due_sim or now - last_wall >= period
        # in lockstep every state is answered with the target at its own time, and only a new
        # state moves the hand: a wall-clock resend repeats the answer
        if (lockstep or due) and state.t != last_sim:
            target = script.target(state.t)
            last_sim = state.t
        if due or (lockstep and state.t != answered):
            stamp = state.t if lockstep else time.time()
            client.send_leader(target, grip=True, t=stamp)
            if sent == 0:
                first_stamp = stamp
            sent += 1
            answered, last_wall = state.t, now
        if on_progress is not None and (finished or now - last_shown >= 0.2):
            tel = client.latest_telemetry()
            on_progress(Progress(script.elapsed(state.t), profile.duration, target, state, tel.fsm if tel else "-"))
            last_shown = now
        if finished:
            if lockstep:
                client.send_leader(target, grip=True)  # wall-clock stamped: the simulator stops waiting
                sent += 1
            break
    return LeadResult(sent, script.t_start, state.t, time.monotonic() - wall0, peak, fell_at)


def format_progress(name: str, p: Progress) -> str:
    target, beam, force = p.target, p.state.beam_pos, p.state.leader_force
    return (f"lead {name}: t {p.elapsed:6.2f}/{p.duration:.2f} s  target x, y {target[0]:+.3f}, {target[1]:+.3f} m  "
            f"beam x, y {beam[0]:+.3f}, {beam[1]:+.3f} m  leader force x, y {force[0]:+6.1f}, {force[1]:+6.1f} N  "
            f"fsm {p.fsm:<2}" + ("  FALLEN" if p.state.fallen else ""))


@dataclass(frozen=True)
class LeadCfg:
    """`cocarry lead`'s own numbers (the profile's are `ProfileOpts`)."""

    rate: float = num(100.0, ge=MIN_RATE, le=1000.0, unit="Hz")  # targets per second (real time)
    wait: float = num(30.0, gt=0.0, le=3600.0, unit="s")  # wait this long for the simulator

    def __post_init__(self) -> None:
        check(self)


FLAGS = (
    Flag("--rate", "rate", "targets per second in real time (in lockstep every state is answered)"),
    Flag("--wait", "wait", "wait this long for the simulator"),
)
PROFILE_FLAGS = (
    Flag("--distance", "distance", "how far forward (paper 1.5, trapezoid/minjerk 1.0; hit: the push's height, "
         "0.05; sideways: to the left, 0.5; corner: each leg of the L, 1.5); default: the profile's"),
    Flag("--speed", "speed", "cruise speed (paper, corner, circle 0.15; sideways 0.1; minjerk: peak speed, 0.15; "
         "trapezoid: overrides 0.6 x --speed-scale); default: the profile's"),
    Flag("--radius", "radius", "corner: the corner's radius, 0.5; circle: the circle's, 2; default: the profile's"),
    Flag("--speed-scale", "speed_scale", "trapezoid: V = 0.6 m/s (a human's) x this"),
    Flag("--ramp", "ramp", "time to reach the speed from rest"),
    Flag("--hold-start", "hold_start", "still before moving; default: the profile's"),
    Flag("--hold-mid", "hold_mid", "still at the far point (paper 0, minjerk 2); default: the profile's"),
    Flag("--hold-end", "hold_end", "still at the end; default: the profile's"),
    Flag("--push-time", "push_time", "hit: duration of the push"),
)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("profile", help=f"one of {', '.join(BUILTIN)} (along +x), {', '.join(PLANAR)} (on the "
                        "ground plane), or csv:FILE (rows t,x,y,z or t,x,y: offsets [s, m] from the leader "
                        "handle's initial position, +x the robot's heading, +y its left)")
    g = parser.add_argument_group("profile")
    add_flags(g, ProfileOpts(), PROFILE_FLAGS)
    g.add_argument("--short", action="store_true", help="shorter defaults (tests)")
    g.add_argument("--stiffness", choices=tuple(ARM_PRESETS), default=None,
                   help="human-arm impedance preset; the simulator owns the arm impedance and takes it at "
                        "start-up only (--leader-stiffness/--leader-damping), so this prints how to set it")
    parser.add_argument("--rig", default=DEFAULT_RIG)
    add_flags(parser, LeadCfg(), FLAGS)
    parser.add_argument("--quiet", action="store_true", help="no status line")
    add_zenoh_args(parser)


def opts_from_args(args: argparse.Namespace) -> ProfileOpts:
    """The profile options the flags set; ValueError naming the flag and the field's range."""
    return from_flags(ProfileOpts(short=args.short), args, PROFILE_FLAGS)


def run(args: argparse.Namespace) -> int:
    log = setup_logging("lead")
    cfg = from_flags(LeadCfg(), args, FLAGS)
    profile = build_profile(args.profile, opts_from_args(args))
    if args.stiffness:
        arm = ARM_PRESETS[args.stiffness]
        log.warning("--stiffness %s (%g N/m, %g N·s/m) cannot change a running simulator (protocol v1 has no "
                    "key for it); start it with `cocarry up --sim-arg=--leader-stiffness=%g "
                    "--sim-arg=--leader-damping=%g` (`cocarry experiment --stiffness %s` does)",
                    args.stiffness, arm.stiffness, arm.damping, arm.stiffness, arm.damping, args.stiffness)
    tty = sys.stderr.isatty() and not args.quiet
    last_line = [0.0]

    def show(p: Progress) -> None:
        line = format_progress(profile.name, p)
        if tty:
            print(f"\r{line}\033[K", end="", file=sys.stderr, flush=True)
        elif not args.quiet and time.monotonic() - last_line[0] >= 2.0:
            print(line, file=sys.stderr, flush=True)
            last_line[0] = time.monotonic()

    with RigClient(args.rig, zenoh_cfg_from_args(args)) as client:
        log.info("leading rig '%s' with profile %s (%.2f s of simulation time)", args.rig, profile.name,
                 profile.duration)
        try:
            result = lead(client, profile, rate=cfg.rate, wait=cfg.wait, on_progress=show)
        except (LeadError, QueryFailed) as exc:
            log.error("%s", exc)
            return 1
        finally:
            if tty:
                print(file=sys.stderr)
    log.info("done: %d targets over %.2f s of simulation time (%.2f s wall), peak leader force %.1f N%s",
             result.sent, result.t_end - result.t_start, result.wall_s, result.peak_leader_force,
             f"; the robot FELL at t = {result.fell_at:.2f} s" if result.fell_at is not None else "")
    return 0
