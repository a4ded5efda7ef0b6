"""`cocarry up`: start the zenoh router, then the simulator, the controller and (unless
`--headless`) the web UI as child processes connected to it; wait for their liveliness tokens;
print the UI address; supervise them; stop them all on Ctrl-C or SIGTERM, leaving no process
behind.

Supervision: a child that exits or is killed is restarted after a backoff that doubles with each
restart of that child within `restart_window` (0.5, 1, 2, 4, 5 s by default), each restart logged
with its cause; the one after `restart_limit` restarts within the window gives up and stops the
rig, saying why. The services recover on their own from a restarted peer: the simulator holds a
safe posture while no controller commands, a restarted controller takes the robot over from the
live `sim/state`, the controller starts afresh with a restarted simulator, and every zenoh
session reconnects to a restarted router. `--no-restart` stops everything at the first death.

`--secure DIR` runs the rig behind zenoh's own security (`services.security`): the router on TLS
with passwords and access control, each service a client of it with its role's configuration.
Without it, listening beyond loopback (`--listen`, `--ui-host`) needs `--insecure`.
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from cfg import CfgError, Flag, add_flags, check, from_flags, integer, num
from protocol.client import QueryFailed, RigClient
from protocol.keys import DEFAULT_RIG, check_name
from protocol.session import (
    DEFAULT_ROUTER_ENDPOINT,
    ZenohCfg,
    is_loopback_endpoint,
    is_loopback_host,
    resolve_zenoh_cfg,
)
from services import security
from services.processes import cocarry_argv, niceness, spawn, wait_port
from services.runtime import setup_logging, stop_on_signals

STOP_GRACE_S = 8.0  # [s] SIGINT, then SIGTERM, then SIGKILL after this much each


@dataclass(frozen=True)
class UpCfg:
    """`cocarry up`'s own numbers (each service's are its own cfg)."""

    ui_port: int = integer(8080, ge=1, le=65535, unit="-")  # the web UI's HTTP port
    ready_timeout: float = num(90.0, gt=0.0, le=3600.0, unit="s")  # wait for every liveliness token
    restart_delay: float = num(0.5, gt=0.0, le=60.0, unit="s")  # before a child's first restart; doubles
    restart_delay_max: float = num(5.0, gt=0.0, le=600.0, unit="s")  # the doubling stops here
    restart_limit: int = integer(5, ge=0, le=1000, unit="restarts")  # within restart_window, then give up
    restart_window: float = num(60.0, gt=0.0, le=86400.0, unit="s")
    # Scheduling niceness of the real-time loop's processes (router, simulator, controller):
    # below 0 they win the cores from a browser rendering the UI or any other busy process,
    # whose turn would delay a command past the simulator's 50 ms watchdog (ros2_control's
    # real-time loop likewise asks for priority). Needs root or CAP_SYS_NICE; refused, they run
    # at the launcher's own with a warning. 0 leaves them as any process.
    rt_nice: int = integer(-10, ge=-20, le=0, unit="-")

    def __post_init__(self) -> None:
        check(self)
        if self.restart_delay_max < self.restart_delay:
            raise CfgError("restart_delay_max", self.restart_delay_max,
                           f"must be at least restart_delay ({self.restart_delay:g} s)")


FLAGS = (
    Flag("--ui-port", "ui_port", "web UI port"),
    Flag("--ready-timeout", "ready_timeout", "wait this long for every service's liveliness token"),
    Flag("--restart-delay", "restart_delay", "wait before restarting a child that died; doubles at each restart"),
    Flag("--restart-delay-max", "restart_delay_max", "the longest wait before a restart"),
    Flag("--restart-limit", "restart_limit", "give up (stop the rig) after this many restarts of one child "
                                             "within --restart-window"),
    Flag("--restart-window", "restart_window", "the window in which restarts are counted"),
    Flag("--rt-nice", "rt_nice", "scheduling niceness of the router, simulator and controller (-20 to 0; "
                                 "below 0 needs root or CAP_SYS_NICE, else a warning)"),
)


class Backoff:
    """When to restart a child that died: a pure policy over the times of its deaths."""

    def __init__(self, cfg: UpCfg) -> None:
        self.cfg = cfg
        self._restarts: collections.deque[float] = collections.deque()  # [s] times of the restarts granted

    def restarts_in_window(self, now: float) -> int:
        window = self.cfg.restart_window
        while self._restarts and now - self._restarts[0] > window:
            self._restarts.popleft()
        return len(self._restarts)

    def after_death(self, now: float) -> float | None:
        """A death at `now` [s]: the delay [s] before the restart, or None to give up (the
        child has already been restarted `restart_limit` times within `restart_window`)."""
        n = self.restarts_in_window(now)
        if n >= self.cfg.restart_limit:
            return None
        self._restarts.append(now)
        return min(self.cfg.restart_delay * 2.0 ** n, self.cfg.restart_delay_max)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--headless", action="store_true", help="do not start the web UI")
    parser.add_argument("--lockstep", action="store_true",
                        help="the simulator steps only when the controller answers (deterministic)")
    parser.add_argument("--rig", default=DEFAULT_RIG, help="rig name (keys live under cocarry/<rig>/)")
    parser.add_argument("--listen", default=None, metavar="ENDPOINT",
                        help=f"the router's endpoint (default {DEFAULT_ROUTER_ENDPOINT}, with --secure "
                             f"{security.DEFAULT_SECURE_ENDPOINT}); beyond loopback it needs --secure or --insecure")
    parser.add_argument("--ui-host", default="127.0.0.1",
                        help="web UI bind address (default 127.0.0.1); any other needs --insecure: the UI has no "
                             "login, and anyone who reaches it can lead the robot")
    parser.add_argument("--service-mode", choices=("client", "peer"), default=None,
                        help="zenoh mode of the services: peers (the default) find each other through the "
                             "router and then talk directly, on loopback (one hop less per message); "
                             "clients send everything through the router (the only mode under --secure)")
    parser.add_argument("--secure", type=Path, default=None, metavar="DIR",
                        help="run behind zenoh's security: the router on TLS with user-password authentication "
                             "and access control, the services as its clients; DIR receives (first use) or "
                             "holds (later ones) the CA, certificates, credentials and one zenoh client "
                             "configuration per role (DIR/<role>.json5)")
    parser.add_argument("--insecure", action="store_true",
                        help="allow --listen or --ui-host beyond loopback without --secure: anyone who reaches "
                             "the port can drive the robot")
    parser.add_argument("--no-router", action="store_true",
                        help="connect to a router already listening on --listen instead of starting one")
    parser.add_argument("--no-restart", action="store_true",
                        help="stop everything when a child exits or is killed, instead of restarting it")
    add_flags(parser, UpCfg(), FLAGS)
    parser.add_argument("--sim-arg", action="append", default=[], metavar="ARG",
                        help="extra argument passed to `cocarry sim` (repeatable)")
    parser.add_argument("--controller-arg", action="append", default=[], metavar="ARG",
                        help="extra argument passed to `cocarry controller` (repeatable)")
    parser.add_argument("--ui-arg", action="append", default=[], metavar="ARG",
                        help="extra argument passed to `cocarry ui` (repeatable), e.g. --ui-arg=--stats-file=ui.json")


REAL_TIME = ("router", "sim", "controller")  # the children `UpCfg.rt_nice` applies to


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    restart_at: float | None = field(default=None)  # [s] monotonic time of a pending restart
    restarts: int = field(default=0)
    nice: int = 0  # the scheduling niceness asked for

    def start(self) -> subprocess.Popen:
        self.proc = spawn(self.argv, nice=self.nice)
        self.restart_at = None
        return self.proc

    def log_start(self, log) -> None:
        """Log the start: the pid and the niceness asked for; a warning when it was refused."""
        assert self.proc is not None
        got = niceness(self.proc.pid)
        if not self.nice or got is None:
            log.info("started %s (pid %d)", self.name, self.proc.pid)
        elif got == self.nice:
            log.info("started %s (pid %d, nice %d)", self.name, self.proc.pid, got)
        else:
            log.warning("started %s (pid %d) at nice %d: nice %d refused (needs root or CAP_SYS_NICE), so a "
                        "busy machine may delay its real-time loop", self.name, self.proc.pid, got, self.nice)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def why(self) -> str:
        rc = self.proc.returncode if self.proc else None
        if rc is None:
            return "still running"
        if rc < 0:
            return f"killed by signal {signal.Signals(-rc).name}"
        return f"exited with status {rc}"


def _endpoint_host_port(endpoint: str) -> tuple[str, int]:
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        raise ValueError(f"--listen: only tcp and tls endpoints are supported by `cocarry up`, got {endpoint!r}")
    host, _, port = addr.rpartition(":")
    try:
        return host.strip("[]"), int(port)
    except ValueError:
        raise ValueError(f"--listen: {endpoint!r} has no numeric port") from None


def stop_children(children: list[Child], log) -> None:
    """SIGINT every child (last started first), then SIGTERM, then SIGKILL the stragglers."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        running = [c for c in reversed(children) if c.alive()]
        if not running:
            return
        procs = [(c, c.proc) for c in running if c.proc is not None]
        for _, proc in procs:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        for c, proc in procs:
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop on %s", c.name, sig.name)


def listen_endpoint(args: argparse.Namespace) -> str:
    """The router's endpoint, checked: TLS under --secure; loopback otherwise, unless --insecure."""
    if args.secure is not None:
        listen = args.listen or security.DEFAULT_SECURE_ENDPOINT
        security.split_tls_endpoint(listen)
        if args.service_mode == "peer":
            raise ValueError("--service-mode peer: under --secure the services are clients of the router, "
                             "since peers talking directly would bypass its access control")
        return listen
    listen = args.listen or DEFAULT_ROUTER_ENDPOINT
    if not is_loopback_endpoint(listen) and not args.insecure:
        raise ValueError(f"--listen: {listen} is reachable from other machines, where anyone could drive the "
                         "robot; pass --secure DIR (TLS, passwords, access control), or --insecure to listen "
                         "there anyway")
    return listen


def check_ui_host(args: argparse.Namespace) -> None:
    if not args.headless and not is_loopback_host(args.ui_host) and not args.insecure:
        raise ValueError(f"--ui-host: {args.ui_host!r} is not a loopback address, and the UI has no login: "
                         "anyone who reaches it could lead the robot; pass --insecure to bind it anyway")


def plan_children(args: argparse.Namespace) -> list[Child]:
    """The processes `cocarry up` starts, in order (none started yet)."""
    listen = listen_endpoint(args)
    if args.secure is not None:
        return secure_plan(args, security.SecureDir(args.secure.absolute()))
    insecure = ["--insecure"] if args.insecure else []
    common = ["--rig", args.rig, "--connect", listen, "--mode", args.service_mode or "peer"]
    children: list[Child] = []
    if not args.no_router:
        children.append(Child("router", cocarry_argv("router", "--listen", listen, *insecure)))
    lockstep = ["--lockstep"] if args.lockstep else []
    children.append(Child("sim", cocarry_argv("sim", *common, *lockstep, *args.sim_arg)))
    children.append(Child("controller", cocarry_argv("controller", *common, *args.controller_arg)))
    if not args.headless:
        children.append(Child("ui", cocarry_argv("ui", *common, "--port", str(args.ui_port), "--host",
                                                 args.ui_host, *insecure, *args.ui_arg)))
    return children


def secure_plan(args: argparse.Namespace, d: security.SecureDir) -> list[Child]:
    """The processes of a secured rig: the router with `DIR/router.json5`, each service a client
    of it with its role's `DIR/<role>.json5` (whose endpoint, CA and credentials it takes)."""
    def role(name: str) -> list[str]:
        return ["--rig", args.rig, "--zenoh-config", str(d.role_config(name))]

    children: list[Child] = []
    if not args.no_router:
        children.append(Child("router", cocarry_argv("router", "--zenoh-config", str(d.router_config))))
    lockstep = ["--lockstep"] if args.lockstep else []
    children.append(Child("sim", cocarry_argv("sim", *role("sim"), *lockstep, *args.sim_arg)))
    children.append(Child("controller", cocarry_argv("controller", *role("controller"), *args.controller_arg)))
    if not args.headless:
        insecure = ["--insecure"] if args.insecure else []
        children.append(Child("ui", cocarry_argv("ui", *role("ui"), "--port", str(args.ui_port), "--host",
                                                 args.ui_host, *insecure, *args.ui_arg)))
    return children


def readiness_zenoh(args: argparse.Namespace, listen: str) -> ZenohCfg:
    """How the launcher itself joins the rig to wait for the services: a client of the router
    (under --secure, with the `observer` role)."""
    if args.secure is not None:
        d = security.SecureDir(args.secure.absolute())
        return resolve_zenoh_cfg(config_file=d.role_config("observer"), connect=[security.client_endpoint(listen)])
    return ZenohCfg(mode="client", connect=(listen,))


class Supervisor:
    """Restarts the children that die, as `UpCfg` says; `check` raises RuntimeError (saying why)
    when the rig must stop instead."""

    def __init__(self, children: list[Child], cfg: UpCfg, restart: bool, log) -> None:
        self.children = children
        self.cfg = cfg
        self.restart = restart
        self.log = log
        self.backoffs = {c.name: Backoff(cfg) for c in children}
        self.coming_back: dict[str, float] = {}  # restarted services not yet seen alive: when restarted

    def check(self, now: float) -> None:
        for c in self.children:
            if c.proc is None:
                continue
            if c.restart_at is not None:
                if now >= c.restart_at:
                    c.restarts += 1
                    pid = c.start().pid
                    self.log.info("restarted %s (pid %d, restart %d)", c.name, pid, c.restarts)
                    if c.name != "router":
                        self.coming_back[c.name] = now
                continue
            if c.alive():
                continue
            why = c.why()
            if not self.restart:
                raise RuntimeError(f"{c.name} {why}; stopping everything (--no-restart)")
            delay = self.backoffs[c.name].after_death(now)
            if delay is None:
                raise RuntimeError(
                    f"{c.name} {why}, after {self.cfg.restart_limit} restarts within "
                    f"{self.cfg.restart_window:g} s; giving up: stopping everything")
            c.restart_at = now + delay
            self.log.warning("%s %s; restarting it in %.1f s (restart %d of at most %d within %g s)",
                             c.name, why, delay, self.backoffs[c.name].restarts_in_window(now),
                             self.cfg.restart_limit, self.cfg.restart_window)

    def note_alive(self, up: set[str], now: float) -> None:
        """Log the restarted services whose liveliness tokens are back."""
        for name in sorted(set(self.coming_back) & up):
            self.log.info("%s is back (alive %.1f s after its restart)", name, now - self.coming_back.pop(name))


def run(args: argparse.Namespace) -> int:
    log = setup_logging("up")
    check_name("rig", args.rig)
    cfg = from_flags(UpCfg(), args, FLAGS)
    listen = listen_endpoint(args)
    check_ui_host(args)
    if args.secure is not None:
        security.ensure(args.secure, listen, say=log.info)
    host, port = _endpoint_host_port(listen)
    children = plan_children(args)
    for c in children:
        c.nice = cfg.rt_nice if c.name in REAL_TIME else 0
    supervisor = Supervisor(children, cfg, restart=not args.no_restart, log=log)

    stop = stop_on_signals()
    code = 0
    client = None
    try:
        if not args.no_router:
            children[0].start()
            children[0].log_start(log)
            try:
                wait_port(port, 15.0, host, alive=children[0].alive)
            except (TimeoutError, RuntimeError) as exc:
                raise RuntimeError(f"router {children[0].why()}: {exc}") from None
            log.info("router listening on %s", listen)
        for c in children:
            if c.proc is None:
                c.start()
                c.log_start(log)
        client = RigClient(args.rig, readiness_zenoh(args, listen))
        services = [c.name for c in children if c.name != "router"]
        deadline = time.monotonic() + cfg.ready_timeout
        up: set[str] = set()
        while not stop.is_set() and not set(services) <= up:
            supervisor.check(time.monotonic())
            if time.monotonic() > deadline:
                raise RuntimeError(f"not alive after {cfg.ready_timeout} s: "
                                   f"{', '.join(sorted(set(services) - up))}")
            try:
                up = client.alive(timeout=0.5)
            except (QueryFailed, zenoh.ZError):
                pass
            stop.wait(0.2)
        supervisor.coming_back.clear()
        if not stop.is_set():
            mode = "lockstep" if args.lockstep else "real time"
            log.info("all services alive on rig '%s' (%s): %s", args.rig, mode, ", ".join(services))
            if not args.headless:
                print(f"cocarry UI: http://{args.ui_host}:{cfg.ui_port}", flush=True)
            print("cocarry up: ready (Ctrl-C to stop)", flush=True)
        while not stop.is_set():
            now = time.monotonic()
            supervisor.check(now)
            if supervisor.coming_back:
                try:
                    supervisor.note_alive(client.alive(timeout=0.5), time.monotonic())
                except (QueryFailed, zenoh.ZError):  # the router itself may be restarting
                    pass
            stop.wait(0.2)
    except RuntimeError as exc:
        log.error("%s", exc)
        code = 1
    finally:
        if client is not None:
            client.close()
        log.info("stopping %s", ", ".join(c.name for c in children if c.alive()) or "nothing")
        stop_children(children, log)
        log.info("all stopped")
    return code
