"""`cocarry bench [--json] [--only SECTION ...]`: cocarry's speed and memory figures.

Each section measures its figure beside its baseline in the same run (these machines are shared
and noisy: compare ratios, not absolute numbers). `--json` prints one JSON object; otherwise a
table with the goals.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.processes import cocarry_argv, free_port, interrupt, rss_mb, spawn, wait_port

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Goal:
    """A goal on a figure: `figure <= limit` or `figure >= limit` (optionally of a ratio)."""

    text: str
    check: Callable[[dict], bool]


class Router:
    """A `cocarry router` subprocess on a free loopback port."""

    def __init__(self) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = spawn(cocarry_argv("router", "--listen", self.endpoint), cwd=REPO, quiet=True)
        wait_port(self.port)

    def close(self) -> None:
        interrupt(self.proc)


def percentile_us(samples: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(samples) * 1e6, q))


def bench_protocol(n: int = 2000, rounds: int = 4) -> dict:
    """Round trip of a typed LeaderHand (encode + put + subscribe + decode + reply) between two
    processes through `cocarry router`, and the same bytes through bare zenoh."""
    import zenoh

    from protocol.codec import decode, encode
    from protocol.messages import LeaderHand

    router = Router()
    prefix = f"bench/{os.getpid()}"
    echo, session = _start_echo(router, prefix, "client")
    try:
        cc = zenoh.CongestionControl.BLOCK
        got = threading.Event()
        pong_key = f"{prefix}/typed/pong"

        def on_typed(sample: zenoh.Sample) -> None:
            decode(pong_key, LeaderHand, sample.payload.to_bytes())
            got.set()

        def on_raw(sample: zenoh.Sample) -> None:
            sample.payload.to_bytes()
            got.set()

        subs = [session.declare_subscriber(pong_key, on_typed),
                session.declare_subscriber(f"{prefix}/raw/pong", on_raw)]
        pubs = {kind: session.declare_publisher(f"{prefix}/{kind}/ping", congestion_control=cc, express=True)
                for kind in ("typed", "raw")}
        raw_bytes = encode(LeaderHand(t=time.time(), pos=(1.0, 0.0, 0.9), grip=True))
        samples: dict[str, list[float]] = {"typed": [], "raw": []}

        def once(kind: str) -> float | None:
            got.clear()
            t0 = time.perf_counter()
            if kind == "typed":
                pubs[kind].put(encode(LeaderHand(t=time.time(), pos=(1.0, 0.0, 0.9), grip=True)))
            else:
                pubs[kind].put(raw_bytes)
            if not got.wait(1.0):
                return None
            return time.perf_counter() - t0

        for kind in ("typed", "raw"):  # warm up both paths
            for _ in range(200):
                once(kind)
        for _ in range(rounds):  # interleave blocks so drift of the machine hits both alike
            for kind in ("typed", "raw"):
                for _ in range(n // rounds):
                    dt = once(kind)
                    if dt is not None:
                        samples[kind].append(dt)
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        interrupt(echo)
        router.close()
    out = {
        "protocol_rtt_p50_us": percentile_us(samples["typed"], 50),
        "protocol_rtt_p99_us": percentile_us(samples["typed"], 99),
        "raw_zenoh_rtt_p50_us": percentile_us(samples["raw"], 50),
        "raw_zenoh_rtt_p99_us": percentile_us(samples["raw"], 99),
        "protocol_rtt_samples": len(samples["typed"]),
    }
    out["protocol_to_raw_rtt_ratio"] = out["protocol_rtt_p50_us"] / out["raw_zenoh_rtt_p50_us"]
    return out


def _start_echo(router: Router, prefix: str, mode: str):
    """The echo process (`benchmarks.echo`) and a session of this process, both in zenoh `mode`
    and connected to `router`, once the echo answers; returns (process, session)."""
    from protocol.session import ZenohCfg, close_session, open_session

    echo = spawn([sys.executable, "-P", "-m", "benchmarks.echo", "--connect", router.endpoint, "--prefix", prefix,
                  "--mode", mode], cwd=REPO)
    session = open_session(ZenohCfg(mode=mode, connect=(router.endpoint,)))
    deadline = time.monotonic() + 20
    while not list(session.liveliness().get(f"{prefix}/ready", timeout=1.0)):
        if time.monotonic() > deadline or echo.poll() is not None:
            close_session(session)
            interrupt(echo)
            raise RuntimeError("benchmark echo peer did not start")
    return echo, session


def peer_rtt_p50_us(payload_bytes: int, n: int = 1000) -> float:
    """Bare zenoh round trip between two peers on loopback with `payload_bytes` each way, p50
    [µs]: the two hops of every lockstep tick (state out, command back) with nothing else. Each
    ping is numbered and only its own echo, byte for byte, ends its round trip; fewer than half
    of them coming back raises RuntimeError."""
    import zenoh

    from protocol.session import close_session

    router = Router()  # discovery only: the two peers then talk directly, as the services do
    prefix = f"benchpeer/{os.getpid()}"
    echo, session = _start_echo(router, prefix, "peer")
    try:
        got = threading.Event()
        payload = b""

        def on_pong(sample: zenoh.Sample) -> None:
            if sample.payload.to_bytes() == payload:  # this ping's echo, not a late one of an earlier ping
                got.set()

        sub = session.declare_subscriber(f"{prefix}/raw/pong", on_pong)
        pub = session.declare_publisher(f"{prefix}/raw/ping", congestion_control=zenoh.CongestionControl.BLOCK,
                                        express=True)
        samples = []
        for i in range(n + 200):
            payload = i.to_bytes(8, "little") + bytes(max(payload_bytes - 8, 0))
            got.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if got.wait(1.0) and i >= 200:  # the first 200: warm-up
                samples.append(time.perf_counter() - t0)
        sub.undeclare()
    finally:
        close_session(session)
        interrupt(echo)
        router.close()
    if len(samples) < n // 2:
        raise RuntimeError(f"only {len(samples)} of {n} peer round trips came back with the bytes sent")
    return percentile_us(samples, 50)


def lockstep_ceiling(dt_control: float, physics_tick_s: float, ik_solve_s: float, rtt_s: float) -> float:
    """The fastest any sequential lockstep can run [x real time]: every tick must at least step
    the physics, solve the IK once and cross zenoh twice, one after the other."""
    return dt_control / (physics_tick_s + ik_solve_s + rtt_s)


def bare_steps_per_s(model, data, n: int) -> float:
    """`n` bare `mj_step`s from the current state, one Python call each: steps per wall second."""
    import mujoco

    t_start = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    return n / (time.perf_counter() - t_start)


def bench_sim(ticks: int = 3000) -> dict:
    """The simulator service stepping as fast as it can while publishing every `sim/state`
    (free run, no controller), beside bare `mj_step` on the same model in this process."""

    from protocol.client import RigClient
    from protocol.codec import decode
    from protocol.messages import SimState
    from protocol.session import ZenohCfg
    from sim import Simulator

    sim = Simulator()
    n_sub = sim.cfg.n_substeps
    router = Router()
    rig = f"bench{os.getpid()}"
    proc = spawn(cocarry_argv("sim", "--rig", rig, "--connect", router.endpoint, "--free-run", "--max-ticks",
                              str(ticks + 100_000)), cwd=REPO, quiet=True)
    client = RigClient(rig, ZenohCfg(connect=(router.endpoint,)))
    try:
        client.wait_alive(["sim"], timeout=60)
        # The benchmark watches as lightly as it can: the machine's two cores share more than a
        # socket (a Python loop on one slows mj_step on the other by ~12%), so a Python callback
        # per state, or a decoding stream (client.wait_state()), would slow the simulator it
        # measures. A one-slot ring channel receives every state in zenoh's threads; the state
        # and its arrival time are read in Python only at the two ends of the window.
        import zenoh

        sub = client.session.declare_subscriber(client.keys.sim_state, zenoh.handlers.RingChannel(1))

        def fresh(timeout: float = 60.0) -> tuple[int, float]:
            while sub.try_recv() is not None:  # drop what waited in the slot
                pass
            deadline = time.monotonic() + timeout
            while (sample := sub.try_recv()) is None:  # the next state, as it arrives
                if time.monotonic() > deadline:
                    raise RuntimeError(f"no sim/state from the simulator within {timeout} s")
                time.sleep(0.0002)
            return decode(client.keys.sim_state, SimState, sample.payload.to_bytes()).tick, time.perf_counter()

        k0, t0 = fresh()
        time.sleep(ticks * sim.cfg.dt_control / 2.0)  # about `ticks` states at ~2x real time
        k1, t1 = fresh()
        sub.undeclare()
        sim_rss = rss_mb(proc.pid)
    finally:
        client.close()
        interrupt(proc)
        router.close()
    if k1 - k0 < ticks // 4:
        raise RuntimeError(f"the simulator published only {k1 - k0} states in {t1 - t0:.1f} s")
    service_rate = (k1 - k0) * n_sub / (t1 - t0)
    m, d = sim.model, sim.data
    n_bare = (k1 - k0) * n_sub
    bare_rate = bare_steps_per_s(m, d, n_bare)
    # the machine's own penalty, for reading the ratio: bare mj_step again while a pure-Python
    # loop runs in another process (on a machine whose cores share a physical core, < 1)
    spinner = spawn([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        busy_rate = bare_steps_per_s(m, d, n_bare)
    finally:
        spinner.kill()
        spinner.wait()
    return {
        "physics_steps_per_s": service_rate,
        "bare_mujoco_steps_per_s": bare_rate,
        "sim_service_to_bare_ratio": service_rate / bare_rate,
        "bare_mujoco_with_a_busy_core_ratio": busy_rate / bare_rate,
        "sim_rss_mb": sim_rss,
    }


LEADER_EVERY = 2  # the benchmark's leader sends a target every 2nd tick: 100 Hz of simulated time,
# `cocarry lead`'s default rate (the browser sends 20 Hz)


def bench_lockstep(sim_seconds: float = 12.0, wall_limit: float = 120.0, service_mode: str = "peer") -> dict:
    """Simulated seconds per wall second of router + simulator + controller in lockstep over zenoh
    (200 Hz control), with a leader walking the beam forward so that the walker replans.

    The leader decodes only the states it answers (every `LEADER_EVERY`-th) and answers from
    the subscriber's callback: the benchmark should cost the two cores as little as a real
    scripted leader would."""
    from protocol.client import RigClient
    from protocol.codec import decode
    from protocol.messages import SimState
    from protocol.session import ZenohCfg

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    rig = f"benchls{os.getpid()}"
    up = spawn(cocarry_argv("up", "--headless", "--lockstep", "--rig", rig, "--listen", endpoint,
                            "--service-mode", service_mode), cwd=REPO, quiet=True)
    try:
        wait_port(port, timeout=30)
        client = RigClient(rig, ZenohCfg(connect=(endpoint,)))
        try:
            client.wait_alive(["sim", "controller"], timeout=120)
            x0, y0, z0 = client.model().leader_handle_pos
            controller_pid = _pid_of(f"services.cli controller --rig {rig}")
            key = client.keys.sim_state
            first: list[tuple[float, float]] = []  # (sim time, wall time) of the first answered state
            last: list[tuple[float, float, bool]] = []
            done = threading.Event()
            seen = [0]

            def on_sample(sample) -> None:
                seen[0] += 1
                if seen[0] % LEADER_EVERY or done.is_set():
                    return
                state = decode(key, SimState, sample.payload.to_bytes())
                now = time.perf_counter()
                if state.tick == 0:
                    return  # the initial state, published before the controller answered
                if not first:
                    first.append((state.t, now))
                t_sim0, t_wall0 = first[0]
                dx = min(1.0, 0.15 * max(0.0, state.t - t_sim0 - 1.0))  # a leader walking forward
                client.send_leader((x0 + dx, y0, z0), grip=True)
                last[:] = [(state.t, now, state.fallen)]
                if state.t - t_sim0 >= sim_seconds or now - t_wall0 >= wall_limit:
                    done.set()

            sub = client.session.declare_subscriber(key, on_sample)
            if not done.wait(wall_limit + 60):
                raise RuntimeError(f"lockstep did not reach {sim_seconds} s of simulated time")
            sub.undeclare()
            (t_sim0, t_wall0), (t_sim1, t_wall1, fallen) = first[0], last[0]
            rtf = (t_sim1 - t_sim0) / (t_wall1 - t_wall0)
            controller_rss = rss_mb(controller_pid) if controller_pid else float("nan")
        finally:
            client.close()
    finally:
        interrupt(up, timeout=30)
    return {"lockstep_rtf": rtf, "lockstep_fallen": bool(fallen), "controller_rss_mb": controller_rss}


def _pid_of(fragment: str) -> int | None:
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if fragment in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode():
                    return int(entry.name)
            except OSError:
                continue
    return None


def bench_closed_loop() -> dict:
    """The same simulator and controller cores stepped in one process, then as three processes in
    lockstep over zenoh, in one run: their ratio is the price of the distribution. Beside them,
    `lockstep_ceiling_rtf`: what this machine allows any lockstep at all (`lockstep_ceiling`)."""

    from benchmarks.inprocess import bench_inprocess
    from protocol.codec import encode
    from services.simulator import state_message
    from sim import Simulator

    results = {k: v for k, v in bench_inprocess(10.0).items() if k not in ("sim_seconds", "fallen")}
    results.update(bench_lockstep())  # services as zenoh peers (the default of `cocarry up`)
    results["lockstep_rtf_client_mode"] = bench_lockstep(service_mode="client")["lockstep_rtf"]
    results["lockstep_to_inprocess_ratio"] = results["lockstep_rtf"] / results["inprocess_rtf"]
    # The ceiling of this machine: one tick's bare physics, one IK solve and a bare zenoh round
    # trip of a sim/state-sized payload, with no controller logic, no readout and no Python.
    sim = Simulator()
    physics_tick_s = sim.cfg.n_substeps / bare_steps_per_s(sim.model, sim.data, 400 * sim.cfg.n_substeps)
    sim.reset()
    state_bytes = len(encode(state_message(sim.state(), 0.0, False, True)))
    results["peer_rtt_p50_us"] = peer_rtt_p50_us(state_bytes)
    results["lockstep_ceiling_rtf"] = lockstep_ceiling(
        sim.cfg.dt_control, physics_tick_s, results["ik_solve_p50_ms"] * 1e-3, results["peer_rtt_p50_us"] * 1e-6)
    return results


REALTIME_LOADS = ("idle", "busy", "browser")


def realtime_gaps(seconds: float, load: str) -> dict:
    """`cocarry up` in real time with a leader swinging the beam 1 m forward and back (peak
    0.16 m/s, so the robot starts, walks, replans and stops), beside `load`: nothing (`idle`),
    a busy core (`busy`: a pure-Python loop in another process), or headless Chromium rendering
    the rig's web UI for the whole run (`browser`: the UI started by `cocarry up`, the page
    only watched, the leader still the script). How often the simulator's 50 ms command watchdog
    fires (each firing is an `errors/sim` report on robot/command), and the robot's fall."""
    from protocol.client import RigClient
    from protocol.session import ZenohCfg

    if load not in REALTIME_LOADS:
        raise ValueError(f"load {load!r}: one of {', '.join(REALTIME_LOADS)}")
    port, ui_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    rig = f"benchrt{os.getpid()}{REALTIME_LOADS.index(load)}"
    spinner = spawn([sys.executable, "-c", "while True: pass"]) if load == "busy" else None
    ui = ["--ui-port", str(ui_port)] if load == "browser" else ["--headless"]
    up = spawn(cocarry_argv("up", *ui, "--rig", rig, "--listen", endpoint, "--no-restart"), cwd=REPO, quiet=True)
    gaps: list[float] = []
    fallen = [False]
    done = threading.Event()
    page_up = threading.Event()
    page_error: list[BaseException] = []

    def watch_page() -> None:  # the page renders the scene until the run is over
        from benchmarks.browser import open_page, wait_for_scene

        try:
            with open_page(f"http://127.0.0.1:{ui_port}", width=1280, height=800) as page:
                wait_for_scene(page)
                page_up.set()
                while not done.wait(0.5):
                    page.wait_for_timeout(1)  # let Playwright's loop breathe; the page renders on its own
        except BaseException as exc:  # noqa: BLE001 - reported by the run
            page_error.append(exc)
            page_up.set()

    browser = threading.Thread(target=watch_page, daemon=True) if load == "browser" else None
    try:
        wait_port(port, timeout=30)
        client = RigClient(rig, ZenohCfg(connect=(endpoint,)))
        try:
            client.wait_alive(["sim", "controller", *(["ui"] if browser else [])], timeout=180)
            client.wait_telemetry(timeout=60)
            if browser is not None:
                browser.start()
                page_up.wait(timeout=180)
                if page_error:
                    raise RuntimeError(f"the browser did not show the UI: {page_error[0]}")
            x0, y0, z0 = client.model().leader_handle_pos
            t_start = time.monotonic()

            def on_error(report) -> None:
                if report.key.endswith("/robot/command") and "no robot/command for" in report.reason:
                    gaps.append(time.monotonic() - t_start)

            client.on_error(on_error)
            client.on_state(lambda s: fallen.__setitem__(0, fallen[0] or s.fallen))
            next_t = t_start
            while (now := time.monotonic()) - t_start < seconds:
                dx = 0.5 * (1.0 - math.cos(2.0 * math.pi * (now - t_start) / 20.0))
                client.send_leader((x0 + dx, y0, z0))
                next_t += 0.02
                time.sleep(max(0.0, next_t - time.monotonic()))
        finally:
            client.close()
    finally:
        done.set()
        if browser is not None and browser.is_alive():
            browser.join(timeout=30)
        interrupt(up, timeout=30)
        if spinner is not None:
            spinner.kill()
            spinner.wait()
    return {"gaps_per_min": len(gaps) * 60.0 / seconds, "fallen": fallen[0]}


def bench_realtime(seconds: float = 60.0) -> dict:
    """Command gaps over 50 ms per minute of a real-time rig walking, beside a busy core, beside
    headless Chromium rendering the UI (where /usr/bin/chromium is installed; None otherwise) and
    (the baseline, in the same run) alone."""
    from benchmarks.browser import CHROMIUM

    busy = realtime_gaps(seconds, "busy")
    browser = realtime_gaps(seconds, "browser") if Path(CHROMIUM).exists() else None
    idle = realtime_gaps(seconds, "idle")
    return {"command_gaps_per_min": busy["gaps_per_min"], "command_gaps_per_min_idle": idle["gaps_per_min"],
            "command_gaps_per_min_browser": None if browser is None else browser["gaps_per_min"],
            "realtime_fallen": busy["fallen"] or idle["fallen"] or bool(browser and browser["fallen"])}


def bench_ui() -> dict:
    """Drag the handle from headless Chromium: browser drag event to `leader_target` in
    `sim/state`, and the UI's memory (needs /usr/bin/chromium)."""
    from benchmarks.ui import measure

    return measure()


def bench_recording(ticks: int = 2000, rounds: int = 3) -> dict:
    """The recorder's sink, per control tick (one `sim/state` of the real simulator and one
    `controller/telemetry`): CPU time and bytes written in the Foxglove form (JSON, the transforms
    of the base, the beam, the leader's hand, and the robot's links every `joints_period`; and with
    the links at every state) beside the msgpack form, best of `rounds` each."""
    import io

    import msgspec

    from protocol.codec import encode
    from protocol.keys import RigKeys
    from protocol.messages import ControllerTelemetry
    from protocol.vocabulary import FsmState, Mode
    from services.simulator import state_message
    from sim import Simulator
    from tools.foxglove import FoxgloveSink, RobotFrames
    from tools.record import FoxgloveCfg, McapSink

    keys = RigKeys("bench")
    sim = Simulator()  # standing, its posture held: states that change as real ones do, for the compression
    tel = ControllerTelemetry(t=0.0, tick=0, mode=Mode.FOLLOWER, fsm=FsmState.V, x=0.1, x_d=0.1, x_0=0.12, X=0.1,
                              xdot=0.2, v_d=0.2, V=0.2, F=3.0, F_passive=-2.0, cycle_ms=0.5, walking=True, walk_vx=0.2)
    payloads = []
    for _ in range(ticks):
        state = sim.state()
        x = 0.2 * state.t  # [m] a follower carrying at 0.2 m/s
        payloads += [(keys.sim_state, encode(state_message(state, 0.0, False, True))),
                     (keys.controller_telemetry, encode(msgspec.structs.replace(
                         tel, t=state.t, tick=state.tick, x=x, x_d=x, x_0=x + 0.02, X=x,
                         F=float(state.leader_force[0]))))]
        sim.step_control()
    robot = RobotFrames.load()
    forms: dict[str, Callable[[io.BytesIO], McapSink | FoxgloveSink]] = {
        "msgpack": lambda out: McapSink(out, keys.rig),
        "foxglove": lambda out: FoxgloveSink(out, keys.rig, FoxgloveCfg(), robot),
        "foxglove_all_joints": lambda out: FoxgloveSink(out, keys.rig, FoxgloveCfg(joints_period=0.0), robot),
    }
    res: dict[str, float] = {}
    for name, make in forms.items():
        best, size = math.inf, 0
        for _ in range(rounds):
            out = io.BytesIO()
            sink = make(out)
            t0 = time.process_time()
            for key, payload in payloads:
                sink.write(key, payload, 0)
            sink.close()
            best, size = min(best, time.process_time() - t0), len(out.getvalue())
        res[f"record_{name}_us_per_tick"] = best / ticks * 1e6
        res[f"record_{name}_bytes_per_tick"] = size / ticks
    res["record_foxglove_to_msgpack_cpu_ratio"] = res["record_foxglove_us_per_tick"] / res["record_msgpack_us_per_tick"]
    res["record_foxglove_to_msgpack_size_ratio"] = (res["record_foxglove_bytes_per_tick"]
                                                    / res["record_msgpack_bytes_per_tick"])
    res["record_foxglove_core_share_200hz"] = res["record_foxglove_us_per_tick"] * 1e-6 * 200
    return res


def bench_sweep() -> dict:
    """`cocarry sweep`: one trial beside the in-process loop, the pool's scaling over the cores,
    Ray beside the pool, a worker's memory (`benchmarks.sweep`)."""
    from benchmarks.sweep import bench_sweep as measure

    return measure()


SECTIONS: dict[str, Callable[[], dict]] = {
    "protocol": bench_protocol,
    "sim": bench_sim,
    "closedloop": bench_closed_loop,
    "realtime": bench_realtime,
    "ui": bench_ui,
    "recording": bench_recording,
    "sweep": bench_sweep,
}

GOALS: list[Goal] = [
    Goal("protocol/raw round-trip p50 ratio <= 1.3", lambda r: r["protocol_to_raw_rtt_ratio"] <= 1.3),
    Goal("simulator service >= 80% of bare mj_step", lambda r: r["sim_service_to_bare_ratio"] >= 0.8),
    Goal("simulator RSS < 400 MB", lambda r: r["sim_rss_mb"] < 400),
    Goal("controller tick p99 <= 1 ms", lambda r: r["controller_tick_p99_ms"] <= 1.0),
    Goal("lockstep >= 10x real time", lambda r: r["lockstep_rtf"] >= 10.0),
    Goal("lockstep >= 0.6 of in-process", lambda r: r["lockstep_to_inprocess_ratio"] >= 0.6),
    Goal("UI drag to sim p95 < 80 ms", lambda r: r["ui_drag_to_sim_ms_p95"] < 80.0),
    Goal("no command gap > 50 ms beside a busy core", lambda r: r["command_gaps_per_min"] == 0),
    Goal("the Foxglove form's recorder <= 5% of a core at 200 Hz",
         lambda r: r["record_foxglove_core_share_200hz"] <= 0.05),
    Goal("sweep trial >= 0.9 of the in-process loop", lambda r: r["sweep_trial_to_inprocess_ratio"] >= 0.9),
    Goal("sweep scaling efficiency >= 0.8", lambda r: r["sweep_scaling_efficiency"] >= 0.8),
    Goal("sweep on Ray >= 0.9 of the pool", lambda r: r["sweep_ray_to_pool_ratio"] >= 0.9),
    Goal("sweep worker RSS <= 300 MB", lambda r: r["sweep_worker_rss_mb"] <= 300),
]


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--only", action="append", choices=sorted(SECTIONS), help="run only these sections")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="run each section N times (1-20); figures are the medians, and every "
                             "ratio also gets its <name>_min and <name>_max")


def combine(runs: list[dict]) -> dict:
    """One result from repeated runs of a section: the median of every number (booleans: true if
    any run was), with the min and max of each ratio, so that the spread is on record."""
    out: dict = {}
    for key in runs[0]:
        values = [r[key] for r in runs if key in r]
        if isinstance(values[0], bool):
            out[key] = any(values)
        elif isinstance(values[0], (int, float)):
            out[key] = float(np.median(values)) if isinstance(values[0], float) else int(np.median(values))
            if "ratio" in key and len(values) > 1:
                out[f"{key}_min"], out[f"{key}_max"] = float(min(values)), float(max(values))
        else:
            out[key] = values[0]
    if len(runs) > 1:
        out["repeats"] = len(runs)
    return out


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.repeat <= 20:
        print(f"cocarry bench: error: --repeat: {args.repeat} is out of range [1, 20]", file=sys.stderr)
        return 2
    results: dict[str, float | int | str] = {}
    for name in args.only or list(SECTIONS):
        runs = []
        for i in range(args.repeat):
            print(f"bench: {name} ({i + 1}/{args.repeat}) ...", file=sys.stderr, flush=True)
            runs.append(SECTIONS[name]())
        results.update(combine(runs))
    if args.json:
        print(json.dumps(results, sort_keys=True))
        return 0
    width = max(len(k) for k in results)
    for k, v in results.items():
        print(f"{k:<{width}}  {v:.4g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    print()
    for goal in GOALS:
        try:
            verdict = "met" if goal.check(results) else "NOT met"
        except KeyError:
            continue
        print(f"goal: {goal.text}: {verdict}")
    if "lockstep_ceiling_rtf" in results:
        print(f"(no sequential lockstep can pass {results['lockstep_ceiling_rtf']:.1f}x real time on this machine: "
              "lockstep_ceiling_rtf, one tick's bare physics + one IK solve + one bare zenoh round trip)")
    if args.repeat > 1:
        print(f"(medians of {args.repeat} runs per section; the goals are checked on the medians)")
    return 0
