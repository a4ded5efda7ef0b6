"""A flood of garbage while a scripted leader leads: `cocarry up --headless`, `cocarry lead`, and
an intruder putting up to 10 kHz of bad payloads on `leader/hand` and `robot/command` and bad
queries on every queryable of the simulator and the controller, for 10 s.

Nothing crashes; the simulator keeps stepping and the leader's targets and the controller's
commands still get through (garbage never displaces the newest valid input, and a refused
command does not feed the command watchdog); no bad query is answered as a good one
(`sim/reset` with garbage attached resets nothing); and `errors/*` stays readable: reports on a
key come at least half a second apart (one a second as sent; delivery jitters), each saying how
many more came that it stands for, never more than were sent.

In lockstep the robot walks 0.6 m after the leader through the flood and must not fall: the
world steps on the controller's and the leader's answers alone, so the machine's load cannot
topple it. In real time the leader's move stays within the arms' reach and a fall is printed,
not asserted: on a 2-core machine a walking robot falls in most runs under about 3 kHz of bad
queries (every one refused; the flooder's own process shares the cores), a standing one now
and then, and the command watchdog fires under the machine's load alone, before the flood
starts. The fraction of states the controller answered is printed beside it: its core jumps over
the states it skips (see the README's Supervision and recovery).

The simulated seconds per wall second before and under the flood (real time: the real-time
ratio; lockstep: its speed) are printed, not asserted: they depend on the machine. `-s` shows
them.
"""

from __future__ import annotations

import collections
import itertools
import re
import subprocess
import threading
import time
from dataclasses import dataclass, field

import msgpack
import pytest
import zenoh

from protocol.client import RigClient
from protocol.codec import decode, encode
from protocol.keys import service_of
from protocol.messages import ControllerTelemetry, ErrorReport, LeaderHand, RobotCommand, SimState
from protocol.session import ZenohCfg, open_session
from tests.conftest import cocarry, free_port, stop, wait_port

pytestmark = pytest.mark.e2e

RIG = "flood"
FLOOD = 10.0  # [s]
RATE = 10_000  # [Hz] bad inputs per second, every key and queryable together
QUIET = 4.0  # [s] led without a flood first, for the real-time figure to compare with
WALK = 0.6  # [m] the leader's move in lockstep: the robot walks
REACH = 0.1  # [m] and in real time: within the arms' reach
# [s] of simulated time the leader holds still after its move: it must still be leading when the
# flood ends, and lockstep runs several times faster than real time (at 30 s a quiet machine's
# lockstep finished the whole profile, 4 + 10 s of wall time, before the check that it still runs)
LEAD_HOLD_END = 600.0
HELD = re.compile(r"\(and (\d+) more refused on this key")

GARBAGE = [  # payloads for the subscribed keys: any of these must be refused
    b"", b"\xc1", b"\xa4\x00\x00\x00\x80", msgpack.packb([1, 2, 3]), msgpack.packb({"v": 2, "t": 0.0}),
    msgpack.packb({"v": 1, "t": float("nan"), "tick": 0, "q": [0.0]}),
    msgpack.packb({"v": 1, "t": 1.0, "pos": [0.0, float("inf"), 0.0], "grip": True}),
    msgpack.packb({"v": 1, "t": 1.0, "pos": [1e9, 0.0, 0.0], "grip": 1}),
    msgpack.packb({"v": 1, "t": 1.0, "tick": -1, "q": "up"}),
    encode(RobotCommand(t=1.0, tick=0, q=(0.0,) * 3)),  # valid msgpack, the wrong number of joints
    encode(LeaderHand(t=1.0, pos=(0.0, 0.0, 0.0), grip=True))[:-3],  # cut short
    b"\xff" * 300,
]
QUERIES: list[tuple[str, str, bytes | None]] = [  # (suffix, parameters, payload): each must be refused
    ("sim/model", "x=1", None), ("sim/reset", "now=please", None), ("sim/reset", "", b"\x00"),
    ("sim/pause", "set=maybe", None), ("sim/pause", "set=true;x", None),
    ("controller/mode", "set=dancing", None), ("controller/config", "k_xy=nan", None),
    ("controller/config", "no_such_gain=1", None), ("controller/plan", "", b"\xc1"),
    ("controller/plan", "", msgpack.packb({"v": 1, "t": 0.0, "primitives": [{"kind": "fly", "V": 9, "T": 0}]})),
]


@dataclass
class Flooder:
    """Puts garbage on `leader/hand` and `robot/command` and sends bad queries, round robin, at
    `RATE` on an absolute schedule: by each moment it has sent RATE times the time elapsed (what
    a late batch owes is sent at once, never dropped; a flooder that re-anchored its schedule when
    late sent 7.8 kHz of a 10 kHz target with no rig running at all); counts what it sent per key."""

    session: zenoh.Session
    client: RigClient
    sent: collections.Counter[str] = field(default_factory=collections.Counter)
    replies: collections.Counter[str] = field(default_factory=collections.Counter)

    def run(self, duration: float) -> None:
        keys = self.client.keys
        pubs = [self.session.declare_publisher(keys.leader_hand), self.session.declare_publisher(keys.robot_command)]
        targets: list[tuple[str, zenoh.Publisher | tuple[str, bytes | None]]] = []
        targets += [(str(p.key_expr), p) for p in pubs] * 8  # 16 puts for each 10 queries
        targets += [(keys.key(suffix), (params, payload)) for suffix, params, payload in QUERIES]
        i, t0 = 0, time.monotonic()
        while (now := time.monotonic()) < t0 + duration:
            owed = int(RATE * (now - t0)) - i
            if owed <= 0:
                time.sleep(min(1e-3, (i + 1) / RATE - (now - t0)))
                continue
            for _ in range(min(owed, max(1, RATE // 100))):  # then the clock is read again
                key, target = targets[i % len(targets)]
                if isinstance(target, zenoh.Publisher):
                    target.put(GARBAGE[i % len(GARBAGE)])
                else:
                    params, payload = target
                    selector = f"{key}?{params}" if params else key
                    self.session.get(selector, self._on_reply, payload=payload, timeout=2.0)
                self.sent[key] += 1
                i += 1
        for p in pubs:
            p.undeclare()

    def _on_reply(self, reply: zenoh.Reply) -> None:
        self.replies["ok" if reply.ok is not None else "error"] += 1


@dataclass
class Watch:
    """What the test sees of the rig: every state and error report, stamped on arrival."""

    states: list[tuple[float, SimState]] = field(default_factory=list)
    telemetry: list[tuple[float, ControllerTelemetry]] = field(default_factory=list)
    reports: list[tuple[float, str, ErrorReport]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_state(self, s: SimState) -> None:
        with self.lock:
            self.states.append((time.monotonic(), s))

    def on_telemetry(self, m: ControllerTelemetry) -> None:
        with self.lock:
            self.telemetry.append((time.monotonic(), m))

    def on_report(self, sample: zenoh.Sample) -> None:
        report = decode(str(sample.key_expr), ErrorReport, sample.payload.to_bytes())
        with self.lock:
            self.reports.append((time.monotonic(), service_of(str(sample.key_expr)) or "?", report))

    def realtime(self, t0: float, t1: float) -> float:
        """Simulated seconds per wall second between the wall times t0 and t1."""
        with self.lock:
            window = [(w, s.t) for w, s in self.states if t0 <= w <= t1]
        (w0, s0), (w1, s1) = window[0], window[-1]
        return (s1 - s0) / (w1 - w0)


@dataclass
class Run:
    """What one flooded run gave."""

    watch: Watch
    flooder: Flooder
    first: SimState  # the first state the leader drove
    last: SimState  # the state just after the flood
    t_flood: float  # [s] monotonic wall time at the flood's start
    t_end: float  # [s] and at its end
    speed: tuple[float, float] = (0.0, 0.0)  # simulated seconds per wall second before and under the flood

    def fallen(self) -> bool:
        return any(s.fallen for _, s in self.watch.states)

    def answered(self, t0: float, t1: float) -> float:
        """The fraction of the states between the wall times t0 and t1 that the controller answered."""
        with self.watch.lock:
            ticks = [s.tick for w, s in self.watch.states if t0 <= w <= t1]
            answered = {m.tick for w, m in self.watch.telemetry if t0 <= w <= t1 + 0.1}
        return len(answered.intersection(ticks)) / max(1, len(ticks))


def flood(lockstep: bool, distance: float, speed: float) -> Run:
    """`cocarry up --headless` (in lockstep if asked), `cocarry lead minjerk` forward `distance`
    [m] at up to `speed` [m/s] and back, `QUIET` s of leading, then `FLOOD` s of garbage."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    up = cocarry("up", "--headless", "--rig", RIG, "--listen", endpoint, *(["--lockstep"] if lockstep else []),
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    lead: subprocess.Popen | None = None
    watch = Watch()
    try:
        wait_port(port)
        zcfg = ZenohCfg(connect=(endpoint,))
        with RigClient(RIG, zcfg) as client:
            client.wait_alive(["sim", "controller"], timeout=180)
            client.wait_telemetry(timeout=60)
            client.on_state(watch.on_state)
            client.on_telemetry(watch.on_telemetry)
            sub = client.session.declare_subscriber(client.keys.errors("*"), watch.on_report)
            lead = cocarry("lead", "minjerk", "--rig", RIG, "--connect", endpoint, "--distance", str(distance),
                           "--speed", str(speed), "--hold-start", "1", "--hold-end", str(LEAD_HOLD_END), "--quiet",
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            first = client.wait_state(timeout=60, predicate=lambda s: s.leader_active)
            time.sleep(QUIET)  # led without a flood: the speed to compare with
            session = open_session(zcfg)
            flooder = Flooder(session, client)
            t_flood = time.monotonic()
            flooder.run(FLOOD)
            t_end = time.monotonic()
            last = client.wait_state(timeout=10)
            time.sleep(1.5)  # the reports held back at the flood's end go out once their second is up
            assert up.poll() is None and lead.poll() is None, "a process died under the flood"
            assert {"sim", "controller"} <= client.alive()
            sub.undeclare()
            session.close()
    finally:
        if lead is not None:
            stop(lead)
        stop(up, timeout=60)
    run = Run(watch, flooder, first, last, t_flood, t_end)
    run.speed = (watch.realtime(t_flood - QUIET, t_flood), watch.realtime(t_flood, t_end))
    n = sum(flooder.sent.values())
    print(f"\n{'lockstep' if lockstep else 'real time'}: {n} bad inputs in {t_end - t_flood:.1f} s "
          f"({n / (t_end - t_flood):.0f} /s), query replies {dict(flooder.replies)}; simulated s per wall s "
          f"{run.speed[0]:.2f} before, {run.speed[1]:.2f} under the flood; states the controller answered "
          f"{run.answered(t_flood - QUIET, t_flood):.0%} before, {run.answered(t_flood, t_end):.0%} under it")
    fallen = next(((w, s) for w, s in watch.states if s.fallen), None)
    if fallen is not None:
        holds = [f"{w - t_flood:+.2f} s {r.reason}" for w, _, r in watch.reports if r.reason.startswith("no ")]
        print(f"fallen {fallen[0] - t_flood:+.1f} s from the flood's start (sim t {fallen[1].t:.2f} s); watchdog: "
              + "; ".join(holds))
    return run


def check_kept_going(run: Run, distance: float) -> None:
    """It kept stepping and following: the leader's targets and the controller's commands got
    through the garbage, and no bad query was taken for a good one (nor did a reset happen)."""
    watch = run.watch
    flood_states = [s for w, s in watch.states if run.t_flood <= w <= run.t_end]
    assert flood_states and flood_states[-1].tick > flood_states[0].tick
    assert all(s.tick >= flood_states[0].tick for s in flood_states)
    assert run.last.leader_stamp > run.first.leader_stamp
    # the hand went where the leader led (forward, and back: the profile returns)
    assert max(s.leader_target[0] for _, s in watch.states) - run.first.leader_target[0] > distance / 2
    with watch.lock:
        answered = [m.tick for w, m in watch.telemetry if run.t_flood <= w <= run.t_end]
    assert answered and answered[-1] > answered[0]  # the controller kept answering
    assert run.flooder.replies["ok"] == 0


def check_reports(run: Run) -> None:
    """errors/* under the flood: at most one report per key per second, each standing for the
    ones held back."""
    by_key: dict[tuple[str, str], list[tuple[float, ErrorReport]]] = collections.defaultdict(list)
    for w, service, r in run.watch.reports:
        if run.t_flood <= w and not r.reason.startswith("no "):  # a watchdog's own sentence is not a refusal
            by_key[(service, r.key)].append((w, r))
    sent = run.flooder.sent
    flooded = {k for k, n in sent.items() if n}
    reported = {key for _, key in by_key}
    assert flooded <= reported, f"keys flooded but never reported: {flooded - reported}"
    for (service, key), items in by_key.items():
        times = [w for w, _ in items]
        assert len(items) <= FLOOD + 3, (service, key, len(items))
        assert all(b - a > 0.5 for a, b in itertools.pairwise(times)), (service, key, times)
        held = sum(int(m[1]) for _, r in items if (m := HELD.search(r.reason)))
        assert held > 0, f"{key}: no report says how many more came"
        if key in sent:
            assert len(items) + held <= sent[key], (key, len(items) + held, sent[key])


def test_lockstep_a_walking_robot_is_led_through_a_flood_of_garbage() -> None:
    """Lockstep: the world steps on the controller's and the leader's answers alone, so the
    machine's load cannot make the robot fall; garbage must not stall or steer it."""
    run = flood(lockstep=True, distance=WALK, speed=0.1)
    check_kept_going(run, WALK)
    assert not run.fallen()
    # it walked after the leader: most of the way, within the arms' reach (about 0.2 m)
    assert max(s.base_pos[0] for _, s in run.watch.states) - run.first.base_pos[0] > WALK - 0.3
    check_reports(run)


def test_real_time_a_flood_of_garbage_crashes_nothing_and_is_reported_once_a_second_per_key() -> None:
    """Real time: the simulator keeps stepping, the leader and the controller keep getting
    through; whether the robot keeps its balance here depends on the machine's load as much as
    on the flood (see the module docstring): printed, not asserted."""
    run = flood(lockstep=False, distance=REACH, speed=0.05)
    check_kept_going(run, REACH)
    check_reports(run)
