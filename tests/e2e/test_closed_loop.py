"""The acceptance of the follower, end to end: `cocarry up --headless --lockstep` and a scripted
leader that moves its hand 1 m forward at about 0.2 m/s, holds, comes back and holds.

The move is minimum-jerk (peak 0.2 m/s, the paper's V_default for HRP-2). The robot must walk
forward and back under the beam without falling, keep the beam level, and its FSM must go
0 -> TV -> V -> T0 -> 0 once per motion with the motion's sign, while the leader's force stays
moderate. The same task in `passive` mode runs for comparison.

The force bounds come from the physics, as in the in-process twin
(tests/integration/test_closed_loop_inprocess.py): a passive damper needs b·V to keep up with a
leader at the peak speed V (Fig. 7; b is the controller's `b_xy`, 85 N·s/m × 0.2 m/s = 17 N), so
the proactive law's RMS force while the leader moves stays below b·V, and its peak, over the
whole run, below 2·b·V.
"""

from __future__ import annotations

import math
import subprocess
from dataclasses import dataclass, field

import pytest

from protocol.client import RigClient
from protocol.messages import ControllerTelemetry, SimState
from protocol.session import ZenohCfg
from tests.conftest import cocarry, free_port, stop, wait_port
from tools.profiles import ProfileOpts, minjerk

pytestmark = pytest.mark.e2e

DISTANCE = 1.0  # [m]
SPEED = 0.2  # [m/s]
HOLD = 5.0  # [s] at the far point and at the end
PROFILE = minjerk(ProfileOpts(distance=DISTANCE, speed=SPEED, hold_start=2.0, hold_mid=HOLD, hold_end=HOLD))
ONSETS = (PROFILE.hold_start, PROFILE.hold_start + PROFILE.move_time + PROFILE.hold_mid)  # [s] forward, back


@dataclass
class Run:
    states: list[SimState] = field(default_factory=list)
    t: list[float] = field(default_factory=list)  # [s] profile time of each state
    telemetry: list[ControllerTelemetry] = field(default_factory=list)
    b: float = math.nan  # [N·s/m] the controller's damping b on x and y

    def moving(self) -> list[SimState]:
        """The states while the leader's hand moves."""
        return [s for s, t in zip(self.states, self.t, strict=True)
                if any(on <= t < on + PROFILE.move_time for on in ONSETS)]


def pitch_deg(q: tuple[float, ...]) -> float:
    """Beam pitch [deg] from its quaternion (w, x, y, z): the angle of its x axis out of the floor plane."""
    w, x, y, z = q
    axis_z = 2.0 * (x * z - w * y)  # z component of the rotated x axis
    return math.degrees(math.asin(max(-1.0, min(1.0, axis_z))))


def lead(mode: str) -> Run:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    rig = f"closed{mode}"
    up = cocarry("up", "--headless", "--lockstep", "--rig", rig, "--listen", endpoint,
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run = Run()
    try:
        wait_port(port)
        with RigClient(rig, ZenohCfg(connect=(endpoint,))) as client:
            client.wait_alive(["sim", "controller"], timeout=120)
            # from tick 0, as `cocarry experiment` leads: paused through the reset, resumed once
            # the first target is sent, so the run does not depend on how long the services took
            # to come up (the robot stood for a machine-dependent while before)
            assert client.pause(True)
            assert client.set_mode(mode) == mode
            client.on_telemetry(run.telemetry.append)
            run.b = client.config()["b_xy"]
            model = client.model()
            x0, y0, z0 = model.leader_handle_pos
            assert client.reset()
            state = client.wait_state(timeout=30, predicate=lambda s: s.tick == 0)
            t0 = state.t
            paused = True
            while state.t - t0 < PROFILE.duration and not state.fallen:
                dx, dy, dz = PROFILE.offset(state.t - t0)
                # stamped with the state's simulation time: the lockstep simulator applies it on the
                # next tick, so the run is the same whatever the machine's load
                client.send_leader((x0 + dx, y0 + dy, z0 + dz), grip=True, t=state.t)
                if paused:
                    assert not client.pause(False)
                    paused = False
                tick = state.tick
                state = client.wait_state(timeout=10, predicate=lambda s, tick=tick: s.tick > tick)
                run.states.append(state)
                run.t.append(state.t - t0)
    finally:
        stop(up, timeout=60)
    return run


def fsm_sequence(telemetry: list[ControllerTelemetry]) -> list[tuple[str, int]]:
    """The FSM's successive states with the sign of V when it was entered."""
    seq: list[tuple[str, int]] = []
    for m in telemetry:
        sign = 0 if abs(m.V) < 1e-9 else (1 if m.V > 0 else -1)
        if not seq or seq[-1][0] != m.fsm:
            seq.append((m.fsm, sign if m.fsm in ("TV", "V") else 0))
    return seq


@pytest.fixture(scope="module")
def follower_run() -> Run:
    return lead("follower")


def test_follower_walks_forward_and_back_without_falling(follower_run: Run) -> None:
    states = follower_run.states
    assert states and not any(s.fallen for s in states)
    x_start = states[0].base_pos[0]
    x_far = max(s.base_pos[0] for s in states)
    # it walked under the beam: most of the leader's 1 m, within the arms' reach (about 0.2 m)
    assert x_far - x_start > DISTANCE - 0.3
    assert abs(states[-1].base_pos[0] - x_start) < 0.3


def test_follower_keeps_the_beam_level(follower_run: Run) -> None:
    # both ends held at hand height: a few cm over the 1.8 m beam is a few degrees
    assert max(abs(pitch_deg(s.beam_quat)) for s in follower_run.states) < 5.0


def test_follower_fsm_detects_each_motion_with_its_sign(follower_run: Run) -> None:
    seq = fsm_sequence(follower_run.telemetry)
    expected = [("0", 0), ("TV", 1), ("V", 1), ("T0", 0), ("0", 0), ("TV", -1), ("V", -1), ("T0", 0), ("0", 0)]
    assert seq == expected


def leader_force(s: SimState) -> float:
    """[N] the leader's force in the floor plane."""
    return math.hypot(s.leader_force[0], s.leader_force[1])


def rms(forces: list[float]) -> float:
    return math.sqrt(sum(f * f for f in forces) / len(forces))


def test_follower_leader_force_stays_below_the_passive_damper(follower_run: Run) -> None:
    b, V = follower_run.b, SPEED
    moving = follower_run.moving()
    assert moving, "the leader never moved"
    assert rms([leader_force(s) for s in moving]) < b * V
    assert max(leader_force(s) for s in follower_run.states) < 2 * b * V


def test_passive_follower_is_a_pure_damper_that_makes_the_leader_work_harder(follower_run: Run) -> None:
    """Section III-C / Fig. 7: in passive mode x_0 follows the hands, so F = -b v exactly, and the
    leader pays for every motion; the proactive follower takes part of that work off the leader
    (Fig. 8): while the leader moves, the passive follower costs more. How much more is the
    experiment's result (`cocarry experiment paper`), not a bound to assert here."""
    run = lead("passive")
    assert run.states and run.telemetry
    assert {m.mode for m in run.telemetry} == {"passive"}
    assert {m.fsm for m in run.telemetry} == {"0"}  # no FSM: the planner's x_0 is the hands' x
    moving = [m for m in run.telemetry if abs(m.xdot) > 0.02]
    assert len(moving) > 200, "the passive follower never moved"
    assert all(abs(m.x_0 - m.x) < 1e-9 and abs(m.F - m.F_passive) < 1e-6 for m in moving)
    passive = rms([leader_force(s) for s in run.moving()])
    proactive = rms([leader_force(s) for s in follower_run.moving()])
    print(f"\nleader RMS force while moving: passive {passive:.1f} N, proactive {proactive:.1f} N")
    assert passive > proactive
