"""A flood of garbage while a scripted leader leads: `cocarry up --headless` in real time, `cocarry
lead` moving the beam 10 cm forward and back, and an intruder putting up to 10 kHz of bad payloads on
`leader/hand` and `robot/command` and bad queries on every queryable of the simulator and the
controller, for 10 s.

Nothing crashes; the robot keeps standing and following (the leader's targets and the
controller's commands still get through: garbage never displaces the newest valid input, and a
refused command does not feed the command watchdog); `sim/reset` with garbage attached resets
nothing; and `errors/*` stays readable: reports on a key come at least half a second apart (one
a second as sent; delivery jitters), each saying how many more came that it stands for, never
more than were sent.

The leader's move stays within the arms' reach: on a 2-core machine a flood of queries at about
3 kHz (the flooder's own process sharing the cores) makes a *walking* robot fall in most runs,
every bad query refused: the extra work delays the walking loop (see the README's status).

The simulator's real-time figure (simulated seconds per wall second, from the `sim/state`
stamps) with and without the flood is printed, not asserted: it depends on the machine (the
flood's own client shares its cores here). `-s` shows it.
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
DISTANCE = 0.1  # [m] the leader's move: within the arms' reach (see the module docstring)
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
QUERIES = [  # (suffix, parameters, payload): each must be refused
    ("sim/model", "x=1", None), ("sim/reset", "now=please", None), ("sim/reset", "", b"\x00"),
    ("sim/pause", "set=maybe", None), ("sim/pause", "set=true;x", None),
    ("controller/mode", "set=dancing", None), ("controller/config", "k_xy=nan", None),
    ("controller/config", "no_such_gain=1", None), ("controller/plan", "", b"\xc1"),
    ("controller/plan", "", msgpack.packb({"v": 1, "t": 0.0, "primitives": [{"kind": "fly", "V": 9, "T": 0}]})),
]


@dataclass
class Flooder:
    """Puts garbage on `leader/hand` and `robot/command` and sends bad queries, round robin, at
    `RATE` on an absolute schedule (in 1 ms batches); counts what it sent per key."""

    session: zenoh.Session
    client: RigClient
    sent: collections.Counter[str] = field(default_factory=collections.Counter)
    replies: collections.Counter[str] = field(default_factory=collections.Counter)

    def run(self, duration: float) -> None:
        keys = self.client.keys
        pubs = [self.session.declare_publisher(keys.leader_hand), self.session.declare_publisher(keys.robot_command)]
        targets: list[tuple[str, object]] = [(str(p.key_expr), p) for p in pubs] * 8  # 16 puts for each 10 queries
        targets += [(keys.key(suffix), (params, payload)) for suffix, params, payload in QUERIES]
        batch = RATE // 1000
        i, t0 = 0, time.monotonic()
        next_t = t0
        while (now := time.monotonic()) < t0 + duration:
            for _ in range(batch):
                key, target = targets[i % len(targets)]
                if isinstance(target, zenoh.Publisher):
                    target.put(GARBAGE[i % len(GARBAGE)])
                else:
                    params, payload = target  # type: ignore[misc]
                    selector = f"{key}?{params}" if params else key
                    self.session.get(selector, self._on_reply, payload=payload, timeout=2.0)
                self.sent[key] += 1
                i += 1
            next_t += 1e-3
            if next_t > now:
                time.sleep(next_t - now)
            else:
                next_t = now  # behind: re-anchor, as the services' loops do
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


def test_a_flood_of_garbage_crashes_nothing_and_is_reported_once_a_second_per_key() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    up = cocarry("up", "--headless", "--rig", RIG, "--listen", endpoint,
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
            # forward and back within the arms' reach (the robot stands and follows with its arms)
            lead = cocarry("lead", "minjerk", "--rig", RIG, "--connect", endpoint, "--distance", str(DISTANCE),
                           "--speed", "0.05", "--hold-start", "1", "--hold-end", "30", "--quiet",
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            first = client.wait_state(timeout=60, predicate=lambda s: s.leader_active)
            time.sleep(QUIET)  # led without a flood: the real-time figure to compare with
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
            quiet_rt = watch.realtime(t_flood - QUIET, t_flood)
            flood_rt = watch.realtime(t_flood, t_end)
    finally:
        if lead is not None:
            stop(lead)
        stop(up, timeout=60)

    print(f"\nflood: {sum(flooder.sent.values())} bad inputs in {t_end - t_flood:.1f} s "
          f"({sum(flooder.sent.values()) / (t_end - t_flood):.0f} /s), query replies {dict(flooder.replies)}; "
          f"simulator real-time ratio {quiet_rt:.2f} before, {flood_rt:.2f} under the flood")
    fallen = next(((w, s) for w, s in watch.states if s.fallen), None)
    if fallen is not None:
        holds = [f"{w - t_flood:+.2f} s {r.reason}" for w, _, r in watch.reports if r.reason.startswith("no ")]
        print(f"fallen {fallen[0] - t_flood:+.1f} s from the flood's start (sim t {fallen[1].t:.2f} s); watchdog: "
              + "; ".join(holds))
    flood_states = [s for w, s in watch.states if t_flood <= w <= t_end]
    # it kept stepping, standing, and following: the leader's targets and the controller's
    # commands got through the garbage
    assert flood_states and flood_states[-1].tick > flood_states[0].tick
    assert not any(s.fallen for _, s in watch.states)
    assert last.leader_stamp > first.leader_stamp and last.leader_active
    # the hand went where the leader led (forward, and back: the profile returns)
    assert max(s.leader_target[0] for _, s in watch.states) - first.leader_target[0] > DISTANCE / 2
    with watch.lock:
        answered = [m.tick for w, m in watch.telemetry if t_flood <= w <= t_end]
    assert answered and answered[-1] > answered[0]  # the controller kept answering
    assert flooder.replies["ok"] == 0  # no bad query was taken for a good one (nor did a reset happen)
    assert all(s.tick >= flood_states[0].tick for s in flood_states)

    # errors/* under the flood: at most one report per key per second, each standing for the ones held back
    by_key: dict[tuple[str, str], list[tuple[float, ErrorReport]]] = collections.defaultdict(list)
    for w, service, r in watch.reports:
        if t_flood <= w and not r.reason.startswith("no "):  # a watchdog's own sentence is not a refusal
            by_key[(service, r.key)].append((w, r))
    flooded = {k for k, n in flooder.sent.items() if n}
    reported = {key for _, key in by_key}
    assert flooded <= reported, f"keys flooded but never reported: {flooded - reported}"
    for (service, key), items in by_key.items():
        times = [w for w, _ in items]
        assert len(items) <= FLOOD + 3, (service, key, len(items))
        assert all(b - a > 0.5 for a, b in itertools.pairwise(times)), (service, key, times)
        held = sum(int(m[1]) for _, r in items if (m := HELD.search(r.reason)))
        assert held > 0, f"{key}: no report says how many more came"
        if key in flooder.sent:
            assert len(items) + held <= flooder.sent[key], (key, len(items) + held, flooder.sent[key])
