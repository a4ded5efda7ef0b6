"""`cocarry sim`: the simulator service. A thin zenoh shell around `sim.Simulator`.

Publishes `sim/state` every control tick, applies `robot/command` joint targets and `leader/hand`
targets, answers `sim/model`, `sim/reset` and `sim/pause`. Two clocks:

- real time (default): the physics advances with the wall clock on an absolute schedule; when
  no command has come for `command_timeout` of simulated time the robot holds a safe posture
  (`sim.safe_hold`: the last targets; after `safe_hold_delay` in single support the legs take a
  capture step, which puts the lifted foot down where the walk's momentum comes to rest), until a
  controller (the same or a restarted one) commands again. The watchdog counts simulated time,
  not wall time: when the simulator itself is not scheduled for a while (a loaded machine), no
  physics runs either, and the controller is not blamed for the commands it had no state to answer;
- lockstep (`--lockstep`): state k is published, and the world steps only when the command
  answering tick k arrives (after `lockstep_timeout` the service reports, republishes state k and
  keeps waiting, so a restarted controller picks up where it was). A scripted leader can be in
  lockstep too: a `leader/hand` stamped with simulation time (its `t` is the `t` of the state it
  answers, as `cocarry lead` does in lockstep) tells the simulator that this leader answers every
  state, and from then on tick k also waits for the leader's answer to state k, so its target
  lands on the tick it was computed for whatever the machine's load. Such a leader leaves
  lockstep by sending a target stamped with its wall clock (the real-time stamp of any other
  client, a browser's included: applied when it arrives) or by staying silent for
  `lockstep_timeout` (reported; its hand then holds still where it is).

Every callback only enqueues; the loop drains, validates (refusals go to `errors/sim`), steps.
In real time the loop only snapshots the state after each step; a publishing thread turns the
snapshot into `sim/state` while the next step runs (`StatePublisher`). In lockstep the controller
waits for that very state, so it is published on the loop's thread at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
import zenoh

from cfg import Flag, add_flags, check, flag, from_flags, integer, num, text
from protocol.codec import ProtocolError, decode, encode
from protocol.keys import DEFAULT_RIG
from protocol.messages import LeaderHand, PauseReply, ResetReply, RobotCommand, SimModel, SimState
from protocol.session import ZenohCfg, add_zenoh_args, zenoh_cfg_from_args
from services.runtime import (
    Inbox,
    LatestSlot,
    QueryInbox,
    Received,
    Schedule,
    Service,
    check_query,
    not_answered,
    reply,
    reply_error,
    setup_logging,
)
from sim import SimCfg, Simulator, SimulatorState
from sim.safe_hold import SafeHold
from sim.simulator import RawState


@dataclass(frozen=True)
class SimServiceCfg:
    """The service's own settings (the physics is `SimCfg`)."""

    rig: str = text(DEFAULT_RIG)
    lockstep: bool = flag(False)
    # simulated time without a command before holding (real time)
    command_timeout: float = num(0.050, gt=0.0, le=10.0, unit="s")
    # wall time waiting for the answer to a tick (lockstep)
    lockstep_timeout: float = num(2.0, gt=0.0, le=600.0, unit="s")
    # Simulated time a robot left in single support holds its last targets (a short loss: a
    # freeze; frozen, it falls within about 1.2 s), then over which its legs are brought onto both
    # feet (`sim.safe_hold`). None by default: the watchdog's own 50 ms is the freeze a late
    # command gets, and a command 10 ms later than that finds the legs 0.3 % of the way there.
    # Measured when the posture was the standing one: cut in every phase of single support at
    # 0.3 m/s the robot stood; 0.05 s more of freeze let it tip 0.25 s into a left stance. The
    # blend: over 0.35-0.4 s it stood in all 14 cuts at 0.3 m/s; at 0.3 s it tipped at the start
    # of a left stance, at 0.45 s 0.25 s into a right one; at 0.4 m/s 3 of 16 cuts fell whatever
    # the blend: a posture cannot spend that momentum, a step can. So the posture is a capture
    # step: the lifted foot lands up to `safe_hold_stride` ahead of or behind the stance foot,
    # where the walk's momentum comes to rest over the feet, lifted `safe_hold_lift` on its way;
    # cut in 16 phases of single support (0.05 s apart, both feet) the robot stands at 0.15-0.4 m/s
    # forward and 0.25 m/s backward (tests/integration/test_safe_hold.py). A stride of 0 turns the
    # step off (the standing posture).
    safe_hold_delay: float = num(0.0, ge=0.0, le=0.6, unit="s")
    safe_hold_blend: float = num(0.375, gt=0.0, le=0.6, unit="s")
    safe_hold_stride: float = num(0.2, ge=0.0, le=0.3, unit="m")
    safe_hold_lift: float = num(0.04, ge=0.0, le=0.1, unit="m")
    # wall time after which the leader's last target is stale
    leader_stale: float = num(0.250, gt=0.0, le=60.0, unit="s")
    paused_state_period: float = num(0.1, gt=0.0, le=10.0, unit="s")  # how often state is republished while paused
    max_ticks: int = integer(0, ge=0, unit="ticks")  # stop after this many ticks (0: run until stopped); for benchmarks
    free_run: bool = flag(False)  # step as fast as possible, commands optional (benchmarks)
    sim: SimCfg = field(default_factory=SimCfg)

    def __post_init__(self) -> None:
        check(self)


def safe_hold_of(cfg: SimServiceCfg, sim: Simulator) -> SafeHold:
    """The command watchdog's safe hold for `cfg` on `sim`'s model: its capture steps (solved the
    first time, then cached on disk) unless `safe_hold_stride` is 0. `SafeHold.begin` then takes
    `sim.capture_stride()`."""
    info = sim.model_info()
    captures = sim.capture_steps(cfg.safe_hold_stride, cfg.safe_hold_lift) if cfg.safe_hold_stride > 0 else None
    return SafeHold(info.joint_names, np.asarray(info.standing_q), cfg.safe_hold_blend, cfg.safe_hold_delay, captures)


# Every flag that sets a number of the cfg, by the field it sets.
FLAGS = (
    Flag("--beam-mass", "beam.mass"),
    Flag("--beam-length", "beam.length"),
    Flag("--leader-stiffness", "leader.stiffness", "human-arm stiffness, all three axes", every=True),
    Flag("--leader-damping", "leader.damping", "human-arm damping, all three axes", every=True),
    Flag("--command-timeout", "command_timeout", "simulated time without commands before holding"),
    Flag("--torque-scale", "actuator.torque_scale", "actuator force limits as a multiple of the URDF's effort"),
    Flag("--noslip-iterations", "sole.noslip_iterations", "with soles that hold their yaw: MuJoCo noslip iterations"),
)
NOISE_FLAGS = (
    Flag("--force-noise", "noise.force_std", "white noise per axis on the wrist forces", metavar="STD"),
    Flag("--torque-noise", "noise.torque_std", "white noise per axis on the wrist torques", metavar="STD"),
    Flag("--force-bias", "noise.force_bias", "constant offset, world frame", metavar="X,Y,Z"),
    Flag("--torque-bias", "noise.torque_bias", "constant offset", metavar="X,Y,Z"),
    Flag("--noise-seed", "noise.seed", "seed of the noise (re-applied by sim/reset)"),
)
HIDDEN_FLAGS = (Flag("--max-ticks", "max_ticks", argparse.SUPPRESS),)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", default=DEFAULT_RIG)
    parser.add_argument("--lockstep", action="store_true",
                        help="step only when the command answering the last state arrives")
    parser.add_argument("--soles-hold-yaw", action=argparse.BooleanOptionalAction, default=None,
                        help="soles with torsional friction and hard friction inside the cone, holding their "
                             "yaw as rubber soles do (sim/config.py SoleCfg; the default); "
                             "--no-soles-hold-yaw: soft friction, condim 3")
    add_flags(parser, SimServiceCfg(), FLAGS)
    add_flags(parser.add_argument_group("wrist force-torque sensor imperfections (off by default)"),
              SimServiceCfg(), NOISE_FLAGS)
    add_flags(parser, SimServiceCfg(), HIDDEN_FLAGS)
    parser.add_argument("--free-run", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("-v", "--verbose", action="store_true")
    add_zenoh_args(parser)


def cfg_from_args(args: argparse.Namespace) -> SimServiceCfg:
    """The cfg the flags set; ValueError naming the flag and the field's range when one is refused."""
    cfg = SimServiceCfg(rig=args.rig, lockstep=args.lockstep, free_run=args.free_run)
    if args.soles_hold_yaw is not None:
        sole = dataclasses.replace(cfg.sim.sole, holds_yaw=args.soles_hold_yaw)
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, sole=sole))
    return from_flags(cfg, args, FLAGS + NOISE_FLAGS + HIDDEN_FLAGS)


def state_message(s: SimulatorState, leader_stamp: float, paused: bool, lockstep: bool, resets: int = 0) -> SimState:
    """The wire message of a simulator state (building it turns the numpy vectors into tuples of floats)."""
    fields: dict[str, Any] = {
        "t": s.t, "tick": s.tick, "base_pos": s.base_pos, "base_quat": s.base_quat,
        "q": s.q, "dq": s.dq, "beam_pos": s.beam_pos, "beam_quat": s.beam_quat,
        "beam_vel": s.beam_vel, "wrench_left": s.wrench_left, "wrench_right": s.wrench_right,
        "leader_force": s.leader_force, "leader_target": s.leader_target,
        "leader_active": s.leader_active, "feet_contact": s.feet_contact, "fallen": s.fallen,
        "leader_stamp": leader_stamp, "peak_torque_ratio": s.peak_torque_ratio,
        "p99_torque_ratio": s.p99_torque_ratio, "paused": paused,
        "lockstep": lockstep, "resets": resets, "command_tick": s.command_tick,
    }
    return SimState(**fields)


class StatePublisher:
    """Turns snapshots into `sim/state` messages and publishes them, in order.

    Threaded (real time, free run): the physics thread only takes the snapshot (a few C copies)
    and hands it over; this thread derives the state, encodes and publishes it while the next
    mj_step runs (MuJoCo releases the GIL while it steps), so publishing does not slow the
    physics. At most `max_pending` states wait; beyond that the physics thread waits too (every
    state is published). Inline (lockstep): the controller waits for this very state, so it is
    published at once on the caller's thread, with no hand-over.
    """

    def __init__(self, sim: Simulator, put, log, threaded: bool, max_pending: int = 8) -> None:
        self._sim, self._put, self._log = sim, put, log
        self._max_pending = max_pending
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.submitted = 0  # states handed to the thread (written by the submitting thread only)
        self.done = 0  # states it has finished with, published or failed (its own counter)
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name="sim-state-publisher", daemon=True)
            self._thread.start()

    def submit(self, raw: RawState, leader_stamp: float, paused: bool, lockstep: bool, resets: int = 0) -> None:
        if self._thread is None:
            self._publish(raw, leader_stamp, paused, lockstep, resets)
            return
        while self.submitted - self.done >= self._max_pending and self._thread.is_alive():
            time.sleep(0.0005)  # the publisher is behind (an overloaded machine): wait for it
        self.submitted += 1
        self._queue.put((raw, leader_stamp, paused, lockstep, resets))

    def flush(self, timeout: float = 2.0) -> None:
        """Return once every state submitted so far is out (e.g. before answering a reset, so
        that no state from before it follows the reply)."""
        deadline = time.monotonic() + timeout
        while self.done < self.submitted and self._thread is not None and self._thread.is_alive():
            if time.monotonic() > deadline:
                self._log.warning("state publisher: %d states still pending after %.1f s",
                                  self.submitted - self.done, timeout)
                return
            time.sleep(0.0002)

    def _publish(self, raw: RawState, leader_stamp: float, paused: bool, lockstep: bool, resets: int = 0) -> None:
        self._put(encode(state_message(self._sim.state_of(raw), leader_stamp, paused, lockstep, resets)))

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self._publish(*item)
            except Exception:  # a zenoh error must not silence the simulator: say it, go on
                self._log.exception("publishing sim/state failed")
            finally:
                self.done += 1  # only this thread writes it

    def close(self) -> None:
        """Publish what is pending, then stop the thread."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=5.0)


COMMAND_BACKLOG = 256  # robot/command samples kept between two ticks
QUERY_PARAMETERS = {"sim/model": (), "sim/reset": (), "sim/pause": ("set",)}  # what each queryable takes (no payload)


class SimService:
    """The zenoh shell around one `Simulator`."""

    def __init__(self, cfg: SimServiceCfg, zcfg: ZenohCfg, log) -> None:
        self.cfg = cfg
        self.log = log
        t0 = time.monotonic()
        self.sim = Simulator(cfg.sim)
        info = self.sim.model_info()
        log.info("scene built in %.2f s: %s, %d joints, beam %.1f kg x %.2f m, physics %.4f s, control %.3f s",
                 time.monotonic() - t0, info.robot, len(info.joint_names), info.beam_mass, info.beam_length,
                 info.dt_physics, info.dt_control)
        self.svc = Service("sim", cfg.rig, zcfg, log)
        keys = self.svc.keys
        # room for a flood of garbage between two ticks: the newest command that is valid wins
        self.commands: LatestSlot[Received] = LatestSlot(backlog=COMMAND_BACKLOG)
        self.leader_inbox: Inbox[Received] = Inbox(maxlen=256)
        self.leader_arrived = threading.Event()  # set by the leader/hand callback: lockstep may wait on it
        self.queries = QueryInbox()
        self.svc.subscribe(keys.robot_command, self.commands.put)
        self.svc.subscribe(keys.leader_hand, self._on_leader_hand)
        for key in (keys.sim_model, keys.sim_reset, keys.sim_pause):
            self.svc.queryable(key, self.queries)
        self.state_pub = self.svc.publisher(keys.sim_state)
        self.publisher = StatePublisher(self.sim, self.state_pub.put, log, threaded=not cfg.lockstep)
        self.model_msg = SimModel(
            t=0.0, robot=info.robot, joint_names=info.joint_names, joint_lower=info.joint_lower,
            joint_upper=info.joint_upper, dt_physics=info.dt_physics, dt_control=info.dt_control,
            beam_mass=info.beam_mass, beam_length=info.beam_length, leader_handle_pos=info.leader_handle_pos,
            robot_handle_left=info.robot_handle_left, robot_handle_right=info.robot_handle_right,
            standing_q=info.standing_q, standing_base_pos=info.standing_base_pos,
            standing_base_quat=info.standing_base_quat, lockstep=cfg.lockstep, rig=cfg.rig,
        )
        self.paused = False
        self.leader_stamp = 0.0
        self.leader_last_wall: float | None = None  # monotonic time of the last accepted target
        self.leader_stale_reported = True  # nothing to report before a first target
        self.leader_lockstep = False  # a leader answers every state in simulation time (lockstep only)
        self.leader_answered = -1  # the tick whose state the leader's last applied target answers
        self.commanded = False  # lockstep: the command answering the current tick is applied
        # sim/reset queries answered, in every state: a controller tells a new run's tick 0 from a
        # republished one
        self.resets = 0
        self.command_last_t = 0.0  # [s] simulation time when the last command was applied
        self.holding = True  # on the standing posture until a controller answers
        self.safe_hold = safe_hold_of(cfg, self.sim)
        self.hold_since = 0.0  # [s] simulation time when the watchdog last fired
        self.physics_wall = 0.0  # [s] wall time spent stepping (benchmarks)

    # -- inputs -----------------------------------------------------------------------------
    def _on_leader_hand(self, item: Received) -> None:
        self.leader_inbox.put(item)
        self.leader_arrived.set()

    def _apply_leader_inputs(self, now: float) -> None:
        latest: LeaderHand | None = None
        for item in self.leader_inbox.drain():
            msg = self.svc.decode_or_report(item, LeaderHand)
            if msg is not None:
                latest = msg
        if latest is not None and self.cfg.lockstep and not self._take_in_lockstep(latest):
            return
        if latest is not None:
            try:
                self.sim.set_leader_target(latest.pos, latest.grip)
            except ValueError as exc:
                self.svc.report(self.svc.keys.leader_hand, exc, self.sim.data.time)
            else:
                self.leader_stamp = latest.t
                self.leader_last_wall = now
                if self.leader_stale_reported:
                    self.log.info("leader target received: the leader's hand follows leader/hand")
                self.leader_stale_reported = False
        elif (self.leader_last_wall is not None and not self.leader_stale_reported and not self.leader_lockstep
              and now - self.leader_last_wall > self.cfg.leader_stale):
            self.sim.set_leader_target(None, self.sim.leader.grip)
            self.leader_stale_reported = True
            self.svc.report(self.svc.keys.leader_hand,
                            f"no leader/hand target for {now - self.leader_last_wall:.3f} s (limit "
                            f"{self.cfg.leader_stale} s): the leader's hand holds still where it is",
                            self.sim.data.time)

    def _take_in_lockstep(self, msg: LeaderHand) -> bool:
        """Whether a lockstep simulator applies `msg` now; notes the leader joining lockstep,
        answering the current tick, or leaving lockstep.

        A stamp at or before the current state's time is simulation time (a wall clock is decades
        past any simulated run): within half a tick of it, the answer to this tick; earlier, a
        leader answering an older state, which joins lockstep (applied: it is the newest it said)
        or, already in lockstep, repeats what it said before (superseded: dropped). A later stamp
        is a wall clock: applied when it arrives, as in real time.
        """
        t_k, half = float(self.sim.data.time), 0.5 * self.cfg.sim.dt_control
        if msg.t > t_k + half:
            if self.leader_lockstep:
                self.log.info("leader/hand stamped with a wall clock: the simulator no longer waits for the leader")
            self.leader_lockstep = False
            return True
        if msg.t >= t_k - half:
            self.leader_answered = self.sim.tick
        elif self.leader_lockstep:
            return False
        if not self.leader_lockstep:
            self.log.info("leader/hand stamped with simulation time at tick %d: each tick now waits for the "
                          "leader's answer (lockstep leader)", self.sim.tick)
        self.leader_lockstep = True
        return True

    def _apply_newest_command(self, items: list[Received], expected_tick: int | None) -> bool:
        """Apply the newest of `items` that is valid (answering `expected_tick`, if given); the
        ones after it are refused, the older ones superseded unread. True if one was applied."""
        for item in reversed(items):
            if self._apply_command(item, expected_tick):
                return True
        return False

    def _apply_command(self, item: Received, expected_tick: int | None) -> bool:
        """Validate and apply one command; True if it was applied."""
        key = self.svc.keys.robot_command
        try:
            cmd = decode(item.key, RobotCommand, item.payload)
        except ProtocolError as exc:
            self.svc.report(key, exc, self.sim.data.time)
            return False
        if expected_tick is not None and cmd.tick != expected_tick:
            return False  # an answer to an older state (lockstep) or a stale duplicate
        if cmd.tick > self.sim.tick:
            # it answers a state this simulator has not published: one from before a reset, or
            # from the simulator this one replaced; its targets are for another robot's posture
            self.svc.repeated.info("ahead", f"robot/command for tick {cmd.tick} ignored: this simulator is at "
                                   f"tick {self.sim.tick} (the command answers a state from before a reset or restart)")
            return False
        try:
            self.sim.apply_command(cmd.q, answers=cmd.tick)
        except ValueError as exc:
            self.svc.report(key, exc, self.sim.data.time)
            return False
        self.command_last_t = float(self.sim.data.time)
        if self.holding:
            self.svc.repeated.info("resumed", f"commands resumed at tick {cmd.tick}")
            self.holding = False
            self.safe_hold.cancel()
        return True

    def _answer_queries(self) -> None:
        for query in self.svc.take_queries(self.queries):
            self._answer_query(query)

    def _answer_query(self, query: zenoh.Query) -> None:
        """Answer one query on a queryable of the simulator; a refused one gets an error reply
        (and a report) and changes nothing."""
        key = str(query.key_expr)
        suffix = self.svc.keys.suffix_of(key)
        t = float(self.sim.data.time)
        try:
            check_query(query, QUERY_PARAMETERS.get(suffix, ()), payload=False)
            if suffix == "sim/model":
                reply(query, msgspec.structs.replace(self.model_msg, t=t))
            elif suffix == "sim/reset":
                self.publisher.flush()  # every state from before the reset is out before the reply
                self.sim.reset()
                self.resets += 1
                self.commands.take_all()  # answers to states from before the reset: not for this run
                self.leader_stamp = 0.0
                self.leader_last_wall = None
                self.leader_stale_reported = True
                self.leader_lockstep = False
                self.leader_answered = -1
                self.commanded = False  # the targets it set are gone with the reset
                self.safe_hold.cancel()  # the standing targets are back: nothing to blend
                self.command_last_t = 0.0
                self.log.info("reset: scene back at its initial state")
                reply(query, ResetReply(t=0.0, ok=True))
                self._publish_state()
            elif suffix == "sim/pause":
                value = query.parameters.get("set")
                if value is not None:
                    if value not in ("true", "false"):
                        raise ValueError(f"parameter 'set': {value!r} is not true or false")
                    self.paused = value == "true"
                    self.log.info("physics %s", "paused" if self.paused else "resumed")
                reply(query, PauseReply(t=t, paused=self.paused))
            else:
                raise not_answered(key, QUERY_PARAMETERS)
        except ValueError as exc:
            self.svc.report(key, exc, t)
            reply_error(query, "sim", str(exc), t)
        finally:
            query.drop()

    # -- loop -------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        self.publisher.submit(self.sim.snapshot(), self.leader_stamp, self.paused, self.cfg.lockstep, self.resets)

    def _step(self) -> None:
        t0 = time.perf_counter()
        self.sim.step_control()
        self.physics_wall += time.perf_counter() - t0

    def run(self) -> None:
        self.svc.install_signal_handlers()
        self.svc.announce()
        self.log.info("running in %s; holding the standing posture until robot/command arrives",
                      "lockstep" if self.cfg.lockstep else "real time")
        if self.cfg.free_run:
            self._run_free()
        elif self.cfg.lockstep:
            self._run_lockstep()
        else:
            self._run_realtime()
        self.log.info("stopped at tick %d (t = %.2f s)", self.sim.tick, self.sim.data.time)

    def _done(self) -> bool:
        return self.svc.stop.is_set() or (self.cfg.max_ticks > 0 and self.sim.tick >= self.cfg.max_ticks)

    def _drain_inputs(self) -> float:
        """Answer queries, apply the newest leader target and command; returns the wall time."""
        now = time.monotonic()
        self._answer_queries()
        self._apply_leader_inputs(now)
        self.svc.flush_reports()
        self._apply_newest_command(self.commands.take_all(), None)
        return now

    def _run_realtime(self) -> None:
        dt = self.cfg.sim.dt_control
        schedule = Schedule(dt)
        last_paused_pub = 0.0
        while not self._done():
            now = self._drain_inputs()
            t = float(self.sim.data.time)
            if not self.holding and t - self.command_last_t > self.cfg.command_timeout:
                self._begin_safe_hold(t)
            elif self.holding and self.safe_hold.blending:
                self.sim.apply_command(self.safe_hold.targets(t - self.hold_since))
            if self.paused:
                if now - last_paused_pub >= self.cfg.paused_state_period:
                    self._publish_state()
                    last_paused_pub = now
            else:
                self._step()
                self._publish_state()
            if schedule.sleep(self.svc.stop):
                self.svc.repeated.warning("overrun", f"a tick overran the {1e3 * dt:.1f} ms period")

    def _begin_safe_hold(self, t: float) -> None:
        """The command watchdog fired at simulation time `t`: hold a safe posture (see
        `sim.safe_hold`) until commands resume."""
        self.holding = True
        self.hold_since = t
        single = self.safe_hold.begin(self.sim.q_target, self.sim.state().feet_contact, self.sim.capture_stride())
        self.sim.hold()
        cfg = self.cfg
        after = f"holding, then after {cfg.safe_hold_delay:g} s " if cfg.safe_hold_delay > 0 else ""
        stride = self.safe_hold.stride
        posture = "the standing posture" if stride is None else f"a capture step {stride:+.2f} m along the heading"
        what = (f"in single support: {after}putting the lifted foot down (legs to {posture} in "
                f"{cfg.safe_hold_blend:g} s)" if single else "holding the last safe targets")
        self.svc.report(self.svc.keys.robot_command,
                        f"no robot/command for {1e3 * (t - self.command_last_t):.0f} ms of simulated time "
                        f"(limit {1e3 * cfg.command_timeout:.0f} ms): {what}", t)

    def _run_free(self) -> None:
        """Step as fast as the machine allows, publishing every state (the service's stepping
        rate, for `cocarry bench`); commands are applied when they come."""
        while not self._done():
            self._drain_inputs()
            self._step()
            self._publish_state()

    def _run_lockstep(self) -> None:
        self._publish_state()
        waiting_since = time.monotonic()
        reported = False
        while not self._done():
            self._answer_queries()
            self.svc.flush_reports()
            if self.paused:
                self.svc.stop.wait(self.cfg.paused_state_period)
                self._apply_leader_inputs(time.monotonic())  # a lockstep leader may join while paused
                self._publish_state()
                waiting_since = time.monotonic()
                continue
            if not self.commanded:
                self.commanded = self._apply_newest_command(self.commands.wait_all(0.05), self.sim.tick)
                if self.commanded:
                    waiting_since = time.monotonic()  # the leader, if it is awaited, has its own timeout
            else:  # only the leader's answer is missing
                self.leader_arrived.wait(0.05)
            self.leader_arrived.clear()
            now = time.monotonic()
            self._apply_leader_inputs(now)
            if self.commanded and (not self.leader_lockstep or self.leader_answered == self.sim.tick):
                self._step()
                self._publish_state()
                waiting_since = now
                reported = False
                self.commanded = False
                continue
            if now - waiting_since <= self.cfg.lockstep_timeout:
                continue
            if self.commanded:
                self.svc.report(self.svc.keys.leader_hand,
                                f"no leader/hand answering tick {self.sim.tick} for {self.cfg.lockstep_timeout} s: "
                                "the leader's hand holds still and the simulator no longer waits for the leader",
                                self.sim.data.time)
                self.leader_lockstep = False
                self.leader_stale_reported = True
                self.sim.set_leader_target(None, self.sim.leader.grip)
                continue
            if not reported:
                self.svc.report(self.svc.keys.robot_command,
                                f"no robot/command answering tick {self.sim.tick} for "
                                f"{self.cfg.lockstep_timeout} s: holding (lockstep waits for the controller)",
                                self.sim.data.time)
                reported = True
            self.sim.hold()
            self._publish_state()
            waiting_since = now

    def close(self) -> None:
        self.publisher.close()
        self.svc.close()


def run(args: argparse.Namespace) -> int:
    log = setup_logging("sim", args.verbose)
    cfg = cfg_from_args(args)
    service = SimService(cfg, zenoh_cfg_from_args(args), log)
    try:
        service.run()
    finally:
        service.close()
    return 0
