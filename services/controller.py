"""`cocarry controller`: the controller service. A thin zenoh shell around `CarryController`.

Reads `sim/state`, answers each tick with `robot/command` and `controller/telemetry`, and serves
`controller/mode`, `controller/config`, `controller/plan` and `controller/estop` (the safety stop;
a protective stop's cause also goes to `errors/controller`). Slow work (walking replans) runs after
the tick's command is out, so it never delays a tick. Re-initialises when the simulator's ticks
restart (a reset or a new simulator). When itself restarted it takes over the robot from the live
`sim/state` (`CarryController.take_over`: mid-walk, off the start, a foot in the air). When the
simulator is lost (its liveliness token `alive/sim` goes, or no `sim/state` for `sim_timeout`) it
drops its core, so it commands nothing, and starts afresh from the first state of the simulator
that comes back.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import msgspec
import zenoh

from cfg import Flag, add_flags, check, from_flags, num
from control.carry import CarryCfg, CarryController, TickOutput, apply_updates, params
from protocol.client import QueryFailed, RigClient
from protocol.codec import ProtocolError, decode, encode
from protocol.keys import DEFAULT_RIG
from protocol.messages import (
    ConfigReply,
    ControllerTelemetry,
    EstopReply,
    ModeReply,
    Plan,
    PlanReply,
    RobotCommand,
    SimModel,
    SimState,
)
from protocol.session import ZenohCfg, add_zenoh_args, zenoh_cfg_from_args
from protocol.vocabulary import Mode, PrimitiveKind, StopCause, values
from robot.description import load_description
from services.runtime import (
    Inbox,
    LatestSlot,
    QueryInbox,
    Received,
    Service,
    check_query,
    not_answered,
    reason_text,
    reply,
    reply_error,
    setup_logging,
)


@dataclass(frozen=True)
class ControllerServiceCfg:
    """The service's own settings (the control law's are `CarryCfg`)."""

    # wall time without sim/state after which the simulator is taken as lost (longer than the
    # lockstep simulator's wait for a lockstep leader, 2 s, during which it publishes nothing)
    sim_timeout: float = num(3.0, gt=0.0, le=600.0, unit="s")
    # simulated time between two answered states after which the robot is taken over afresh
    # (`CarryController.take_over`) instead of the core jumping its clock over the gap: by then
    # the simulator's safe hold (watchdog 0.05 s, delay 0.1 s, blend 0.3 s) has put the legs in
    # the standing posture, which the walk plan no longer describes. Not shorter: building a
    # core takes about 0.6 s with no command, and the first ticks after it can stall 0.3 s on a
    # loaded 2-core machine, so a 0.25 s limit took the robot over again and again (it fell).
    takeover_gap: float = num(1.0, gt=0.0, le=600.0, unit="s")

    def __post_init__(self) -> None:
        check(self)


FLAGS = (Flag("--sim-timeout", "sim_timeout", "no sim/state for this long: the simulator is lost, stop commanding"),
         Flag("--takeover-gap", "takeover_gap", "simulated time without an answered state after which the robot "
              "is taken over afresh"))


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", default=DEFAULT_RIG)
    parser.add_argument("--control-mode", choices=values(Mode), default=None,
                        help="planner at start, the same as --set carry.mode=MODE (default follower; "
                             "--mode is the zenoh session mode)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set a gain or planner parameter at start (repeatable), e.g. --set k_xy=40")
    parser.add_argument("-v", "--verbose", action="store_true")
    add_flags(parser, ControllerServiceCfg(), FLAGS)
    add_zenoh_args(parser)


def parse_assignments(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set {item!r}: expected NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def with_cycle_ms(tel: ControllerTelemetry, cycle_ms: float) -> ControllerTelemetry:
    """The core's telemetry stamped with the tick's compute time [ms], which only the shell reads."""
    return msgspec.structs.replace(tel, cycle_ms=cycle_ms)


# what each queryable takes: its parameters' names (config: any, which `apply_updates` checks),
# and whether a payload
QUERIES: dict[str, tuple[tuple[str, ...] | None, bool]] = {
    "controller/mode": (("set",), False), "controller/config": (None, False), "controller/plan": ((), True),
    "controller/estop": (("set",), False),
}


class ControllerService:
    """The zenoh shell around one `CarryController`."""

    def __init__(self, rig: str, zcfg: ZenohCfg, cfg: CarryCfg, log,
                 service_cfg: ControllerServiceCfg | None = None) -> None:
        self.log = log
        self.cfg = cfg
        self.service_cfg = service_cfg or ControllerServiceCfg()
        self.mode = cfg.carry.mode  # the planner now: starts as configured, then `controller/mode`
        self.urdf_path = load_description().urdf_path
        self.svc = Service("controller", rig, zcfg, log)
        keys = self.svc.keys
        self.client = RigClient(rig, session=self.svc.session)
        self.states: LatestSlot[Received] = LatestSlot()
        self.queries = QueryInbox()
        self.svc.subscribe(keys.sim_state, self.states.put)
        self.sim_alive: Inbox[bool] = Inbox(maxlen=64)  # the simulator's token came (True) or went
        self.svc.watch_alive("sim", self.sim_alive.put)
        self.last_state_wall = time.monotonic()  # when the last sim/state arrived
        for key in (keys.controller_mode, keys.controller_config, keys.controller_plan, keys.controller_estop):
            self.svc.queryable(key, self.queries)
        self.command_pub = self.svc.publisher(keys.robot_command)
        self.telemetry_pub = self.svc.publisher(keys.controller_telemetry)
        self.model: SimModel | None = None
        self.core: CarryController | None = None
        self.last_tick = -1
        self.resets_seen = 0  # `resets` of the last answered state
        self.t_sim = 0.0  # [s] simulation time of the last answered state
        self.plan: tuple[tuple[PrimitiveKind, float, float], ...] = ()
        # the safety latch's causes: kept across a re-initialisation (a reset releases no stop)
        self.stop_causes: tuple[StopCause, ...] = ()

    # -- set-up -----------------------------------------------------------------------------
    def _fetch_model(self) -> SimModel | None:
        try:
            return self.client.model(timeout=2.0)
        except (QueryFailed, ProtocolError) as exc:
            self.log.info("waiting for the simulator's sim/model (%s)", exc)
            return None

    def _init_core(self, state: SimState) -> None:
        if self.model is None or state.tick == 0:
            model = self._fetch_model()
            if model is None:
                return
            self.model = model
        t0 = time.perf_counter()
        # a simulator that has run (tick > 0) has a robot in use: take it over as it is
        make = CarryController.take_over if state.tick > 0 else CarryController
        try:
            self.core = make(self.cfg, self.model, state, self.urdf_path)
        except ValueError as exc:  # a robot the controller cannot carry with (e.g. a heading off the axes)
            self.svc.repeated.warning("init", f"cannot start from sim/state tick {state.tick}: {exc}; waiting")
            self.svc.report(self.svc.keys.sim_state, f"cannot start from this state: {exc}", state.t)
            return
        if self.mode is not self.cfg.carry.mode:
            self.core.set_mode(self.mode)
        if self.plan:
            self.core.set_plan(self.plan)
        for cause in self.stop_causes:
            self.core.estop(True, cause)
        self.log.info("controller %s sim/state tick %d (t = %.2f s) in %.2f s (mode %s)",
                      "took over the robot at" if state.tick > 0 else "initialised from", state.tick, state.t,
                      time.perf_counter() - t0, self.mode)

    # -- the simulator lost -----------------------------------------------------------------
    def _watch_sim(self) -> None:
        """Drop the core when the simulator is gone: its token left, or no state for `sim_timeout`."""
        gone = [present for present in self.sim_alive.drain() if not present]
        if self.core is None and self.model is None:
            return
        silent = time.monotonic() - self.last_state_wall
        if gone:
            self._lose_sim("the simulator's liveliness token is gone")
        elif silent > self.service_cfg.sim_timeout:
            self._lose_sim(f"no sim/state for {silent:.1f} s (limit {self.service_cfg.sim_timeout:g} s)")

    def _lose_sim(self, why: str) -> None:
        self.log.warning("simulator lost (%s) at tick %d: commanding nothing until a simulator is back",
                         why, self.last_tick)
        self.svc.report(self.svc.keys.sim_state, f"simulator lost: {why}", self.t_sim)
        self.core = None
        self.model = None  # the next simulator may be another scene: ask it
        self.last_tick = -1

    # -- queries ----------------------------------------------------------------------------
    def _answer_queries(self, t: float) -> None:
        for query in self.svc.take_queries(self.queries):
            self._answer_query(query, t)

    def _answer_query(self, query: zenoh.Query, t: float) -> None:
        """Answer one query on a queryable of the controller; a refused one gets an error reply
        (and a report) and changes nothing."""
        key = str(query.key_expr)
        suffix = self.svc.keys.suffix_of(key)
        try:
            if suffix in QUERIES:
                check_query(query, *QUERIES[suffix])
            if suffix == "controller/mode":
                self._mode_query(query, t)
            elif suffix == "controller/config":
                self._config_query(query, t)
            elif suffix == "controller/plan":
                self._plan_query(query, t)
            elif suffix == "controller/estop":
                self._estop_query(query, t)
            else:
                raise not_answered(key, QUERIES)
        except ValueError as exc:  # a ProtocolError included
            self.svc.report(key, exc, t)
            reply_error(query, "controller", reason_text(exc), t)
        finally:
            query.drop()

    def _mode_query(self, query: zenoh.Query, t: float) -> None:
        value = query.parameters.get("set")
        if value is not None:
            try:
                mode = Mode(value)
            except ValueError:
                raise ValueError(f"parameter 'set': {value!r} is not one of {', '.join(values(Mode))}") from None
            if self.core is not None:
                self.core.set_mode(mode)
            if mode is not self.mode:
                self.log.info("mode %s -> %s", self.mode, mode)
            self.mode = mode
        reply(query, ModeReply(t=t, mode=self.mode))

    def _config_query(self, query: zenoh.Query, t: float) -> None:
        # zenoh 1.10's stub types Parameters.__iter__ as returning a list (it yields pairs)
        updates = {k: v for k, v in query.parameters if not k.startswith("_")}  # type: ignore[attr-defined]
        if updates:
            cfg = apply_updates(self.cfg, updates)  # raises ValueError naming the parameter
            if self.core is not None:
                self.core.set_cfg(cfg)  # before the service keeps it: a refusal changes nothing
            self.cfg = cfg
            self.log.info("config: %s", ", ".join(f"{k}={v}" for k, v in updates.items()))
        reply(query, ConfigReply(t=t, params=params(self.cfg)))

    def _plan_query(self, query: zenoh.Query, t: float) -> None:
        if query.payload is None:
            raise ValueError("a controller/plan query needs a Plan payload (msgpack map with 'primitives')")
        plan = decode(str(query.key_expr), Plan, query.payload.to_bytes())
        if not plan.primitives:
            raise ValueError("field 'primitives': the sequence is empty")
        prims = tuple((PrimitiveKind(p.kind), p.V, p.T) for p in plan.primitives)  # the codec checked kind
        duration = self.core.set_plan(prims) if self.core is not None else sum(p.T for p in plan.primitives)
        self.plan = prims
        self.log.info("plan of %d primitives (%.1f s) accepted", len(prims), duration)
        reply(query, PlanReply(t=t, ok=True, n=len(prims), duration=float(duration)))

    def _estop_query(self, query: zenoh.Query, t: float) -> None:
        """`?set=true` engages the operator's stop, `?set=false` releases the latch (a protective
        cause whose condition is still present stays); the reply says what is engaged now."""
        value = query.parameters.get("set")
        if value is not None:
            if value not in ("true", "false"):
                raise ValueError(f"parameter 'set': {value!r} is not true or false")
            before = self.stop_causes
            if self.core is not None:
                self.stop_causes = self.core.estop(value == "true").causes
            elif value == "true":
                self.stop_causes = tuple(dict.fromkeys((*before, StopCause.OPERATOR)))
            else:
                self.stop_causes = ()  # no state yet: nothing but the request to judge it by
            if self.stop_causes != before:
                self.log.warning("safety stop %s", f"engaged ({', '.join(self.stop_causes)})"
                                 if self.stop_causes else "released")
            elif value == "false" and self.stop_causes:
                self.log.warning("safety stop release refused: %s still present", ", ".join(self.stop_causes))
        reply(query, EstopReply(t=t, engaged=bool(self.stop_causes), causes=self.stop_causes))

    def _track_stop(self, out: TickOutput, t: float) -> None:
        """Publish each protective stop's cause on `errors/controller` and remember the latch."""
        stop = out.diagnostics.stop
        for trip in stop.trips:
            self.svc.report(self.svc.keys.controller_estop, trip.reason, t)
        self.stop_causes = stop.causes

    # -- loop -------------------------------------------------------------------------------
    def run(self) -> None:
        self.svc.install_signal_handlers()
        self.svc.announce()
        waiting_logged = False
        while not self.svc.stop.is_set():
            items = self.states.wait_all(0.1)
            if items:
                self.last_state_wall = items[-1].wall_time
            state = self._newest_state(items)
            if state is not None:
                self._answer_state(state)
            # after the tick's command is out: a flood of queries must not delay it
            self._answer_queries(self.t_sim)
            self._watch_sim()
            self.svc.flush_reports()
            if not items and not waiting_logged and self.core is None:
                self.log.info("waiting for sim/state on %s", self.svc.keys.sim_state)
                waiting_logged = True

    def _newest_state(self, items: list[Received]) -> SimState | None:
        """The newest of `items` that is a valid `sim/state` (the ones after it are refused, the
        older ones superseded unread)."""
        for item in reversed(items):
            state = self.svc.decode_or_report(item, SimState)
            if state is not None:
                return state
        return None

    def _newest_after_init(self, state: SimState) -> SimState:
        """The state to answer after a core was built from `state`: the newest one that came
        meanwhile (in real time the build takes about 0.6 s, over `takeover_gap`: answering
        `state` would make the next one look like another stall), else `state` itself."""
        items = self.states.take_all()
        if items:
            self.last_state_wall = items[-1].wall_time
        newer = self._newest_state(items)
        return newer if newer is not None and newer.tick > state.tick else state

    def _answer_state(self, state: SimState) -> None:
        """Step the core on `state` and publish the command and telemetry answering it."""
        reset = state.resets != self.resets_seen  # a new run, whatever its tick says
        if state.tick == self.last_tick and not reset:
            return  # a republished state (paused, or lockstep waiting): already answered
        gap = state.t - self.t_sim  # [s] of simulated time since the last state answered
        if self.core is not None and state.tick > self.last_tick and gap > self.service_cfg.takeover_gap:
            self.log.warning("no state answered for %.2f s of simulated time (tick %d -> %d, limit %g s): "
                             "taking the robot over afresh", gap, self.last_tick, state.tick,
                             self.service_cfg.takeover_gap)
            self.core = None
        if self.core is None or state.tick < self.last_tick or reset:
            if self.core is not None:
                self.log.info("sim ticks restarted (%d -> %d, resets %d -> %d): re-initialising", self.last_tick,
                              state.tick, self.resets_seen, state.resets)
            self._init_core(state)
            self.last_state_wall = time.monotonic()  # the init took its time: not the simulator's silence
            if self.core is None:
                return
            state = self._newest_after_init(state)
        t0 = time.perf_counter()
        out = self.core.step(state)
        cycle_ms = 1e3 * (time.perf_counter() - t0)
        # the numpy array as it is: the encoder converts float arrays in C
        self.command_pub.put(encode(RobotCommand(t=state.t, tick=state.tick, q=out.q_target)))  # type: ignore[arg-type]
        self.telemetry_pub.put(encode(with_cycle_ms(out.telemetry, cycle_ms)))
        self._track_stop(out, state.t)
        self.last_tick = state.tick
        self.resets_seen = state.resets
        self.t_sim = state.t
        failed = self.core.walker.n_failed_plans
        self.core.do_pending_work()
        if self.core.walker.n_failed_plans != failed:
            self.svc.repeated.warning("replan", f"walking replan refused by placo at t = {state.t:.3f} s "
                                   f"({self.core.walker.last_plan_error or 'no reason given'}); walking on")

    def close(self) -> None:
        self.svc.close()


def run(args: argparse.Namespace) -> int:
    log = setup_logging("controller", args.verbose)
    try:
        cfg = apply_updates(CarryCfg(), parse_assignments(args.set), startup=True)
    except ValueError as exc:
        raise ValueError(f"--set {exc}") from None
    if args.control_mode is not None:
        cfg = apply_updates(cfg, {"carry.mode": args.control_mode}, startup=True)
    service = ControllerService(args.rig, zenoh_cfg_from_args(args), cfg, log,
                                from_flags(ControllerServiceCfg(), args, FLAGS))
    try:
        service.run()
    finally:
        service.close()
    return 0
