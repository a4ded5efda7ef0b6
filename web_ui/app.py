"""`cocarry ui`: the browser UI (viser). A person leads the simulated Talos by dragging the beam's
handle; the panel shows the controller's FSM, mode and parameters, service health and the paper's
signals.

Threads, and what each owns. Nothing else is shared but the inboxes (locked FIFOs), the stop and
wake-up events, and the `RigClient`, whose streams are all declared before any thread starts
(each stream's latest message is a slot its zenoh callback replaces; only the leader thread
publishes):
- *callbacks* (zenoh's subscriber threads, viser's event loop and GUI callback threads) own
  nothing: they wrap what they got in a `web_ui.requests` value, put it on an inbox and, for the
  leader thread, wake it;
- the *leader thread* (`_leader_loop`, 30 Hz, woken at once by a drag) owns the `HandleArbiter`
  (created inside the loop) and publishes `leader/hand`: that path never waits on the view. It
  hands the arbiter's `Refuse`/`MoveGizmo` decisions and a `LeaderStatus` to the view loop
  (`from_leader`) and each `Publish` to `sent` (the latency clock); it touches no viser handle;
- the *worker* (`_worker`) runs the queries that can block (a `Query` from `jobs`) and puts each
  `Answer` on `answers`; it owns nothing else. A second one serves `urgent`, the e-stop's
  queries, which the panel's callback puts there itself: a stop never waits behind a reset;
- the *view loop* (`_view_loop`, the main thread, 30 Hz) owns everything viser shows and what it
  is computed from: the `Scene` (the gizmo included) and the `Panel` handles, the viser clients'
  notifications, `Health`, `History`, the model, the last state and telemetry, the last
  `LeaderStatus`, the `Paths` and the cameras' `Follow`. It drains every inbox but `to_leader` at
  the start of a tick and updates the scene and each tab's camera (every tick), the paths and the
  top view (2 Hz), the panel (5 Hz) and the plots (10 Hz).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, assert_never

import viser
import zenoh

from cfg import Flag, add_flags, check, from_flags, integer, num, text
from protocol.client import QueryFailed, RigClient
from protocol.keys import DEFAULT_RIG, check_name, service_of
from protocol.messages import ControllerTelemetry, ErrorReport, SimModel, SimState
from protocol.session import ZenohCfg, add_zenoh_args, is_loopback_host, zenoh_cfg_from_args
from robot.description import load_description
from services.processes import rss_mb
from services.runtime import Inbox, Schedule, Service, setup_logging
from web_ui.camera import Follow, frame, middle, refit
from web_ui.health import Health
from web_ui.history import FIGURES, History
from web_ui.leader import Action, HandleArbiter, MoveGizmo, Publish, Refuse
from web_ui.panel import ModeShown, Panel, fsm_text, set_value
from web_ui.paths import Footprint, Paths, TopView, top_view_svg, yaw_of
from web_ui.requests import (
    Answer,
    Disconnect,
    Estop,
    GizmoEvent,
    Home,
    LeaderInput,
    LeaderStatus,
    Liveliness,
    PanelInput,
    Pause,
    Query,
    ReadConfig,
    ReadModel,
    Reset,
    SetGrip,
    SetMode,
    SetParam,
    ShowAxis,
    StateArrived,
    TogglePause,
)
from web_ui.scene import DEFAULT_HANDLE, Scene


@dataclass(frozen=True)
class UiCfg:
    """The web UI's settings."""

    rig: str = text(DEFAULT_RIG)
    host: str = text("127.0.0.1")
    port: int = integer(8080, ge=1, le=65535, unit="-")  # HTTP port
    scene_hz: float = num(30.0, gt=0.0, le=240.0, unit="Hz")  # 3D scene updates
    plot_hz: float = num(10.0, gt=0.0, le=60.0, unit="Hz")  # live plot updates
    panel_hz: float = num(5.0, gt=0.0, le=60.0, unit="Hz")  # FSM text, health, errors
    # leader/hand re-send rate while a tab holds the handle: the simulator calls a target older
    # than 250 ms stale, so at least 4 Hz, and 20 Hz or more keeps the hand smooth
    hold_hz: float = num(30.0, gt=0.0, le=240.0, unit="Hz")
    plot_window: float = num(20.0, gt=0.0, le=600.0, unit="s")
    plot_points: int = integer(400, ge=2, le=100_000, unit="samples")  # per plotted series
    path_hz: float = num(2.0, gt=0.0, le=30.0, unit="Hz")  # the paths in the scene and the top view
    path_points: int = integer(2000, ge=2, le=100_000, unit="samples")  # kept per path (oldest dropped)
    path_step: float = num(0.02, gt=0.0, le=1.0, unit="m")  # a path takes a point this far from its last
    follow_tau: float = num(0.6, gt=0.0, le=10.0, unit="s")  # the cameras follow the robot filtered by this
    model_retry: float = num(2.0, gt=0.0, le=60.0, unit="s")  # between sim/model queries until one answers
    stats_file: str = text("")  # JSON figures rewritten every second (benchmarks read it); "" for none

    def __post_init__(self) -> None:
        check(self)
        check_name("rig", self.rig)


# Every flag that sets a number of the cfg, by the field it sets.
FLAGS = (
    Flag("--port", "port", "HTTP port"),
    Flag("--scene-hz", "scene_hz", "3D scene update rate"),
)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", default=DEFAULT_RIG, help="rig name (keys live under cocarry/<rig>/)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="bind address (default 127.0.0.1); any other needs --insecure: the UI has no "
                             "login, and anyone who reaches the port can lead the robot")
    add_flags(parser, UiCfg(), FLAGS)
    parser.add_argument("--stats-file", default="", metavar="FILE.json",
                        help="rewrite the UI's figures (update rate, drag latency, RSS) to this file every second")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    add_zenoh_args(parser)


def run(args: argparse.Namespace) -> int:
    log = setup_logging("ui", args.verbose)
    cfg = from_flags(UiCfg(rig=args.rig, host=args.host, stats_file=args.stats_file), args, FLAGS)
    zcfg = zenoh_cfg_from_args(args)
    if not is_loopback_host(cfg.host):
        if not args.insecure:
            raise ValueError(f"--host: {cfg.host!r} is not a loopback address, and the UI has no login: anyone "
                             f"who reaches port {cfg.port} could lead the robot; pass --insecure to bind it anyway")
        log.warning("binding %s: anyone who can reach port %d can lead the robot", cfg.host, cfg.port)
    app = App(cfg, zcfg, log)
    app.service.install_signal_handlers()
    return app.run()


class App:
    """The UI process: zenoh service shell + viser server + the leader thread, the worker and the
    view loop (the module docstring says which owns what)."""

    def __init__(self, cfg: UiCfg, zcfg: ZenohCfg, log: logging.Logger) -> None:
        self.cfg = cfg
        self.log = log
        self.service = Service("ui", cfg.rig, zcfg, log)
        self.keys = self.service.keys
        self.client = RigClient(cfg.rig, session=self.service.session)
        self.stop = self.service.stop
        self.clock = time.time  # leader/hand stamps (wall clock) and the arrival times compared with them
        # inboxes: filled by callbacks and threads, each drained by one loop
        self.states: Inbox[StateArrived] = Inbox(2048)
        self.telemetry: Inbox[ControllerTelemetry] = Inbox(2048)
        self.errors: Inbox[ErrorReport] = Inbox(64)
        self.tokens: Inbox[Liveliness] = Inbox(64)
        self.requests: Inbox[PanelInput] = Inbox(256)
        self.answers: Inbox[Answer] = Inbox(256)
        self.sent: Inbox[Publish] = Inbox(4096)
        self.from_leader: Inbox[Refuse | MoveGizmo | LeaderStatus] = Inbox(1024)
        self.to_leader: Inbox[LeaderInput] = Inbox(1024)  # drained by the leader thread
        self.leader_wake = threading.Event()
        self.jobs: queue.Queue[Query | None] = queue.Queue()  # drained by the worker; None stops it
        self.urgent: queue.Queue[Query | None] = queue.Queue()  # the e-stop's, drained by a worker of its own
        # the leader thread's: read by `run` only once that thread has ended
        self._published = 0
        # the view loop's
        self.health = Health()
        self.history = History(window=cfg.plot_window)
        self.paths = Paths(cfg.path_points, cfg.path_step)
        self.follow = Follow(tau=cfg.follow_tau)
        self._framed: dict[int, tuple[float, float]] = {}  # tab -> (aspect, fov [rad]) its camera was framed for
        self.model: SimModel | None = None
        self.state: SimState | None = None
        self.tel: ControllerTelemetry | None = None
        self.leader: LeaderStatus | None = None  # the leader thread's last word
        self._model_pending = False
        self._last_model_try = -math.inf
        self._mode = ModeShown()
        self._rejected_seen = 0
        self._unreported = 0
        self._rejection_key = ""  # the key of the last payload the client refused
        self._last_report = -math.inf
        self._refusal_notice: dict[int, float] = {}
        self._frame_times: list[float] = []
        self.server: viser.ViserServer | None = None

    # -- set-up -------------------------------------------------------------------------------
    def _start_server(self) -> None:
        self.server = viser.ViserServer(host=self.cfg.host, port=self.cfg.port, label="cocarry", verbose=False)
        bound = self.server.get_port()
        if bound != self.cfg.port:  # viser silently moves on to the next free port
            self.server.stop()
            raise ValueError(f"--port {self.cfg.port}: already in use on {self.cfg.host}")
        desc = load_description()
        t0 = time.monotonic()
        self.scene = Scene(self.server, desc.urdf_path)
        self.log.info("robot loaded in %.2f s (%s)", time.monotonic() - t0, desc.urdf_path.name)
        self.panel = Panel(self.server, self.cfg.rig, self._submit)

        @self.scene.gizmo.on_update
        async def _(event: viser.TransformControlsEvent) -> None:  # async: keeps the phase order
            if event.client_id is not None:
                x, y, z = (float(v) for v in event.target.position)
                self._to_leader(GizmoEvent(event.client_id, event.phase, (x, y, z), self.clock()))

        @self.server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            self._to_leader(Disconnect(client.client_id))

    def _subscribe(self) -> None:
        self.client.on_state(lambda m: self.states.put(StateArrived(self.clock(), m)))
        self.client.on_telemetry(self.telemetry.put)
        self.client.on_error(self.errors.put)

        def on_token(sample: zenoh.Sample) -> None:
            name = service_of(str(sample.key_expr))
            if name is not None:
                self.tokens.put(Liveliness(name, sample.kind == zenoh.SampleKind.PUT))

        self.service.declare(self.service.session.liveliness().declare_subscriber(
            self.keys.alive("*"), on_token, history=True))

    def _to_leader(self, item: LeaderInput) -> None:
        self.to_leader.put(item)
        self.leader_wake.set()

    def _submit(self, item: PanelInput) -> None:
        """The panel's callbacks: the grip goes straight to the leader thread, the rest to the view loop."""
        if isinstance(item, SetGrip):
            self._to_leader(item)
        elif isinstance(item, Estop):
            self.urgent.put(item)
        else:
            self.requests.put(item)

    # -- worker: blocking queries -------------------------------------------------------------
    def _ask(self, q: Query) -> Any:
        c = self.client
        match q:
            case ReadModel():
                return c.model(timeout=2.0)
            case ReadConfig():
                return c.config(timeout=2.0)
            case SetMode(mode):
                return c.set_mode(mode, timeout=3.0)
            case SetParam(name, value):
                return c.set_config(timeout=3.0, **{name: value})
            case Reset():
                return c.reset(timeout=10.0)
            case Pause(paused):
                return c.pause(paused, timeout=3.0)
            case Estop(engaged):
                return c.estop(engaged, timeout=3.0)
            case _:
                assert_never(q)

    def _worker(self, jobs: queue.Queue[Query | None]) -> None:
        while True:
            q = jobs.get()
            if q is None:
                return
            try:
                self.answers.put(Answer(q, value=self._ask(q)))
            except (QueryFailed, TimeoutError, ValueError) as exc:
                self.answers.put(Answer(q, error=exc))
            except Exception as exc:  # a query must never kill the worker
                self.log.exception("%s failed", q)
                self.answers.put(Answer(q, error=exc))

    def _query_model(self) -> None:
        if not self._model_pending:
            self._model_pending = True
            self._last_model_try = time.monotonic()
            self.jobs.put(ReadModel())

    # -- leader thread -----------------------------------------------------------------------
    def _leader_loop(self) -> None:
        arb = HandleArbiter(DEFAULT_HANDLE, hold_period=1.0 / self.cfg.hold_hz)
        homed = False  # a Home came: a simulator is up, so the gizmo may follow its hand
        shown: LeaderStatus | None = None
        while not self.stop.is_set():
            # asleep until the next hold re-send is due, or a drag/grip/disconnect wakes it at once
            self.leader_wake.wait(min(max(arb.next_due() - self.clock(), 0.0), 0.05))
            self.leader_wake.clear()
            actions: list[Action] = []
            for item in self.to_leader.drain():
                match item:
                    case GizmoEvent(client_id, phase, pos, t):
                        actions += arb.drag(client_id, phase, pos, t)
                    case SetGrip(client_id, grip):
                        actions += arb.set_grip(client_id, grip, self.clock())
                    case Disconnect(client_id):
                        actions += arb.disconnect(client_id)
                    case Home(pos):
                        actions += arb.home(pos)
                        homed = True
                    case _:
                        assert_never(item)
            now = self.clock()
            st = self.client.latest_state()
            if st is not None and homed:
                actions += arb.follow(st.leader_target, now)
            actions += arb.tick(now)
            for a in actions:
                if isinstance(a, Publish):
                    self._publish(a)
                else:
                    self.from_leader.put(a)
            status = LeaderStatus(arb.describe(), arb.grip, self._published)
            if status != shown:
                self.from_leader.put(status)
                shown = status

    def _publish(self, a: Publish) -> None:
        self.sent.put(a)  # before sending: the echo may come back at once
        try:
            self.client.send_leader(a.pos, grip=a.grip, t=a.t)
            self._published += 1
        except Exception as exc:
            self.log.warning("could not publish leader/hand: %s", exc)

    # -- view loop ---------------------------------------------------------------------------
    def _show_leader(self, item: Refuse | MoveGizmo | LeaderStatus) -> None:
        match item:
            case LeaderStatus():
                if self.leader is None or item.grip != self.leader.grip:
                    set_value(self.panel.grip, item.grip)
                self.leader = item
            case MoveGizmo(pos):
                self.scene.gizmo.position = pos
            case Refuse(client_id, pos, reason):
                self.scene.gizmo.position = pos
                if self.leader is not None:  # a refused grip: the checkbox shows the one in force
                    set_value(self.panel.grip, self.leader.grip)
                now = time.monotonic()
                if now - self._refusal_notice.get(client_id, -math.inf) > 3.0:
                    self._refusal_notice[client_id] = now
                    client = self.server.get_clients().get(client_id) if self.server else None
                    if client is not None:
                        client.add_notification("Handle held elsewhere", reason, auto_close_seconds=4.0,
                                                color="yellow")
            case _:
                assert_never(item)

    def _apply_answer(self, a: Answer) -> None:
        failed = a.error is not None
        match a.query:
            case ReadModel():
                self._model_pending = False
                if a.error is not None:
                    self.health.model_ok = False
                    return
                first = self.model is None
                model: SimModel = a.value
                self.model = model
                self.health.model_ok = True
                self.scene.set_model(model)
                self._to_leader(Home(model.leader_handle_pos))
                self.log.info("%s model: %d joints, beam %.2f m, %.1f kg%s", model.robot, len(model.joint_names),
                              model.beam_length, model.beam_mass, "" if first else " (simulator restarted)")
                self.jobs.put(ReadConfig())
            case SetMode():
                if failed:
                    self.panel.config_status.content = f"**mode refused:** {a.error}"
                    if self.tel is not None:
                        self._show_mode(self.tel.mode)
                else:
                    self._show_mode(a.value)
            case ReadConfig():
                if failed:
                    self.panel.config_status.content = f"_controller/config: {a.error}_"
                else:
                    self.panel.set_params(a.value)
                    self.panel.config_status.content = "_edit a value to send it to the controller_"
            case SetParam(name):
                if failed:
                    self.panel.config_status.content = f"**{name} refused:** {_reason(a.error)}"
                    self.panel.revert_param(name)
                else:
                    self.panel.set_params(a.value)
                    self.panel.config_status.content = f"{name} = {a.value.get(name, float('nan')):g} accepted"
            case Reset():
                self.panel.sim_status.content = f"reset failed: {_reason(a.error)}" if failed else "reset done"
                if not failed and self.model is not None:
                    self._to_leader(Home(self.model.leader_handle_pos))
                    self.history.clear()
                    self.paths.clear()
            case Pause():
                if failed:
                    self.panel.sim_status.content = f"pause failed: {_reason(a.error)}"
                else:
                    self.panel.set_paused(bool(a.value))
            case Estop(engaged):
                if failed:  # every tab is told, until someone closes the notice: the robot may not be stopped
                    title = "E-STOP FAILED" if engaged else "Release failed"
                    for client in (self.server.get_clients().values() if self.server else ()):
                        client.add_notification(title, _reason(a.error), color="red")
                    self.log.error("%s: %s", title, a.error)
                else:
                    self.panel.set_estop(a.value.engaged, a.value.causes)
            case _:
                assert_never(a.query)

    def _handle_request(self, req: PanelInput) -> None:
        match req:
            case SetMode(mode):
                self._mode.chosen(mode, time.monotonic())
                self.jobs.put(req)
            case SetParam():
                self.jobs.put(req)
            case Reset():
                self.panel.sim_status.content = "resetting…"
                self.jobs.put(req)
            case TogglePause():
                self.jobs.put(Pause(not self.panel.paused))
            case SetGrip():
                self._to_leader(req)
            case Estop():
                self.urgent.put(req)
            case ShowAxis(axis):
                self.panel.show_axis(axis)
                self._update_plots()
            case _:
                assert_never(req)

    def _drain(self) -> None:
        h = self.health
        for tok in self.tokens.drain():
            was = tok.service in h.alive
            (h.alive.add if tok.up else h.alive.discard)(tok.service)
            if tok.service == "sim" and tok.up and not was:
                self._query_model()
            if tok.service == "controller" and tok.up and not was:
                self.jobs.put(ReadConfig())
        for answer in self.answers.drain():
            self._apply_answer(answer)
        for req in self.requests.drain():
            self._handle_request(req)
        for item in self.from_leader.drain():
            self._show_leader(item)
        for p in self.sent.drain():
            h.latency.sent(p.t, p.kind)
        for arrived in self.states.drain():
            st = arrived.state
            if h.ticks.add(st.tick, st.t, arrived.wall):
                self.log.info("simulator ticks went back (%d): re-reading sim/model", st.tick)
                self._query_model()
                self.paths.clear()
            h.latency.seen(st.leader_stamp, arrived.wall)
            h.last_state_wall = time.monotonic()
            self.state = st
            self.paths.add_state(st)
        for tel in self.telemetry.drain():
            self.history.add(tel)
            self.paths.add_telemetry(tel)
            h.cycle_ms.append(tel.cycle_ms)
            h.last_telemetry_wall = time.monotonic()
            self.tel = tel
        for err in self.errors.drain():
            h.errors.append(err)
        if self.client.rejected != self._rejected_seen:
            self._unreported += self.client.rejected - self._rejected_seen
            self._rejected_seen = self.client.rejected
            h.rejected = self.client.rejected
            rejection = self.client.last_rejection
            h.last_rejection = str(rejection) if rejection is not None else ""
            self._rejection_key = rejection.key if rejection is not None else ""
        now = time.monotonic()
        if self._unreported and now - self._last_report > 1.0:  # a flood of bad payloads: one report a second
            self._last_report = now
            self.service.report(self._rejection_key, f"refused {self._unreported} payload(s): {h.last_rejection}")
            self._unreported = 0
        if self.model is None and time.monotonic() - self._last_model_try > self.cfg.model_retry:
            self._query_model()

    def _show_mode(self, mode: str) -> None:
        self._mode.shown(mode)
        set_value(self.panel.mode, mode)

    def _update_panel(self) -> None:
        p, h = self.panel, self.health
        if self.tel is not None:
            set_value(p.fsm, fsm_text(self.tel))
            p.set_estop(self.tel.estop, self.tel.estop_causes)
            if (mode := self._mode.follow(self.tel.mode, time.monotonic())) is not None:
                set_value(p.mode, mode)
        if self.state is not None and self.state.paused != p.paused:
            p.set_paused(self.state.paused)
        if self.leader is not None:
            set_value(p.holder, self.leader.holder)
        h.state = self.state
        p.health.content = h.markdown(time.monotonic())
        p.errors.content = h.errors_markdown()

    def _update_plots(self) -> None:
        if not len(self.history):
            return
        for fig in FIGURES:
            self.panel.set_plot(fig, self.history.chart(fig, self.cfg.plot_points, self.panel.axis))

    def _update_paths(self) -> None:
        self.scene.update_paths(self.paths)
        st = self.state
        now = None
        if st is not None:
            ends = self.scene.beam_ends(st)
            supports = tuple(Footprint(s.x, s.y, s.yaw, str(s.side)) for s in self.tel.supports) \
                if self.tel is not None else ()
            now = TopView((st.base_pos[0], st.base_pos[1]), yaw_of(st.base_quat),
                          ((ends[0][0], ends[0][1]), (ends[1][0], ends[1][1])),
                          (st.leader_target[0], st.leader_target[1]), supports)
        svg = top_view_svg(self.paths, now)
        if svg != self.panel.top_view.content:
            self.panel.top_view.content = svg

    def _update_cameras(self, now: float) -> None:
        """Frame each new tab (and a tab whose canvas changed shape) on the pair; carry every tab's
        camera along by the pair's filtered displacement, its orbit and zoom left as they are."""
        st = self.state
        if st is None or self.server is None:
            return
        delta = self.follow.update(middle(st.base_pos, st.leader_target), now)
        clients = self.server.get_clients()
        for gone in set(self._framed) - set(clients):
            del self._framed[gone]
        for cid, client in clients.items():
            cam = client.camera
            try:
                aspect, fov = cam.aspect, cam.fov
            except (AssertionError, ZeroDivisionError):  # no camera report from this tab yet
                continue
            framed = self._framed.get(cid)
            # viser's `position` setter carries `look_at` along by the same offset (a translation);
            # a new look-at point is set after it
            if framed is None or abs(aspect / framed[0] - 1.0) > 0.03 or abs(fov - framed[1]) > 1e-3:
                pos, look = frame(st.base_pos, st.leader_target, aspect, fov) if framed is None else \
                    refit(cam.position, cam.look_at, st.base_pos, st.leader_target, aspect, fov)
                with client.atomic():
                    cam.position = pos
                    cam.look_at = look
            elif delta is not None:
                cam.position = cam.position + delta
            else:
                continue
            self._framed[cid] = (aspect, fov)

    def stats(self) -> dict[str, Any]:
        """The UI's figures (also written to `--stats-file`)."""
        h = self.health
        return {
            "t": time.time(),
            "ui_scene_hz": h.ui_hz,
            "ui_rss_mb": rss_mb(),
            "drag_to_sim_ms": h.latency.stats_ms("drag"),
            "hold_to_sim_ms": h.latency.stats_ms("hold"),
            "leader_published": self.leader.published if self.leader is not None else 0,
            "rejected": self.client.rejected,
            "alive": sorted(h.alive),
            "sim_tick_hz": h.ticks.rate(self.clock()),
            "clients": len(self.server.get_clients()) if self.server else 0,
            "model": self.model is not None,
        }

    def _write_stats(self) -> None:
        if not self.cfg.stats_file:
            return
        path = Path(self.cfg.stats_file)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.stats(), allow_nan=True))
        os.replace(tmp, path)

    def _view_loop(self) -> None:
        sched = Schedule(1.0 / self.cfg.scene_hz)
        next_plot = next_panel = next_stats = next_paths = 0.0
        rendered: SimState | None = None
        errors_logged = 0
        while not self.stop.is_set():
            now = time.monotonic()
            try:
                self._drain()
                if self.state is not None and self.state is not rendered:
                    self.scene.update(self.state, self.tel)
                    rendered = self.state
                    self._frame_times.append(now)
                    self._frame_times = [t for t in self._frame_times if t > now - 2.0]
                    self.health.ui_hz = len(self._frame_times) / 2.0
                    self._update_cameras(now)
                if now >= next_paths:
                    next_paths = now + 1.0 / self.cfg.path_hz
                    self._update_paths()
                if now >= next_plot:
                    next_plot = now + 1.0 / self.cfg.plot_hz
                    self._update_plots()
                if now >= next_panel:
                    next_panel = now + 1.0 / self.cfg.panel_hz
                    self._update_panel()
                if now >= next_stats:
                    next_stats = now + 1.0
                    self._write_stats()
            except Exception as exc:  # a bad value must not take the UI down: report and go on
                errors_logged += 1
                if errors_logged <= 5 or errors_logged % 100 == 0:
                    self.log.exception("view update failed (%d so far)", errors_logged)
                self.service.report(self.keys.key("ui"), f"view update failed: {exc!r}")
                self.state = rendered
            sched.sleep(self.stop)

    # -- lifetime ----------------------------------------------------------------------------
    def run(self) -> int:
        threads = []
        try:
            self._start_server()
            self._subscribe()
            threads = [threading.Thread(target=self._worker, args=(self.jobs,), name="ui-worker", daemon=True),
                       threading.Thread(target=self._worker, args=(self.urgent,), name="ui-estop", daemon=True),
                       threading.Thread(target=self._leader_loop, name="ui-leader", daemon=True)]
            for t in threads:
                t.start()
            self._query_model()
            self.service.announce()
            self.log.info("serving http://%s:%d (rig '%s')", self.cfg.host, self.cfg.port, self.cfg.rig)
            self._view_loop()
        finally:
            self.stop.set()
            self.jobs.put(None)
            self.urgent.put(None)
            for t in threads:
                t.join(timeout=3.0)
            s = self.health.latency.stats_ms("drag")
            self.log.info("leader/hand sent %d; drag->sim latency p50 %.0f ms p95 %.0f ms (n %d)",
                          self._published, s["p50"], s["p95"], s["n"])
            if self.server is not None:
                self.server.stop()
            self.client.close()
            self.service.close()
        return 0


def _reason(exc: Any) -> str:
    return str(exc).split(": ", 1)[-1] if isinstance(exc, Exception) else str(exc)
