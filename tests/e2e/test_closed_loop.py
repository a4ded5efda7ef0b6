"""The acceptance of the follower, end to end: `cocarry up --headless --lockstep` and a scripted
leader that moves its hand 1 m forward at about 0.2 m/s, holds, comes back and holds.

The move is minimum-jerk (peak 0.2 m/s, the paper's V_default for HRP-2; the walking cap is
0.18 m/s). The robot must walk forward and back under the beam without falling, keep the beam level, and its
FSM must go 0 -> TV -> V -> T0 -> 0 once per motion with the motion's sign, while the leader's
force stays moderate. The same task in `passive` mode runs for comparison.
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


@dataclass
class Run:
    states: list[SimState] = field(default_factory=list)
    telemetry: list[ControllerTelemetry] = field(default_factory=list)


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
            assert client.set_mode(mode) == mode
            client.on_telemetry(run.telemetry.append)
            model = client.model()
            x0, y0, z0 = model.leader_handle_pos
            profile = minjerk(ProfileOpts(distance=DISTANCE, speed=SPEED, hold_start=2.0, hold_mid=HOLD,
                                          hold_end=HOLD))
            state = client.wait_state(timeout=30)
            t0 = state.t
            while state.t - t0 < profile.duration and not state.fallen:
                dx, dy, dz = profile.offset(state.t - t0)
                client.send_leader((x0 + dx, y0 + dy, z0 + dz), grip=True)
                state = client.wait_state(timeout=10)
                run.states.append(state)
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


def test_follower_leader_force_stays_moderate(follower_run: Run) -> None:
    forces = [math.hypot(s.leader_force[0], s.leader_force[1]) for s in follower_run.states]
    rms = math.sqrt(sum(f * f for f in forces) / len(forces))
    # the proactive law should beat the passive damper's force at the leader's peak speed, b·V = 17 N
    # (Fig. 7); the peak stays well below a person's one-arm effort and the sim's 150 N bound
    assert rms < 17.0
    assert max(forces) < 60.0


def rms_leader_force(run: Run) -> float:
    forces = [math.hypot(s.leader_force[0], s.leader_force[1]) for s in run.states]
    return math.sqrt(sum(f * f for f in forces) / len(forces))


def test_passive_follower_is_a_pure_damper_that_makes_the_leader_work_harder(follower_run: Run) -> None:
    """Section III-C / Fig. 7: in passive mode x_0 follows the hands, so F = -b v exactly, and the
    leader pays for every motion; the proactive follower halves that (Fig. 8)."""
    run = lead("passive")
    assert run.states and run.telemetry
    assert {m.mode for m in run.telemetry} == {"passive"}
    assert {m.fsm for m in run.telemetry} == {"0"}  # no FSM: the planner's x_0 is the hands' x
    moving = [m for m in run.telemetry if abs(m.xdot) > 0.02]
    assert len(moving) > 200, "the passive follower never moved"
    assert all(abs(m.x_0 - m.x) < 1e-9 and abs(m.F - m.F_passive) < 1e-6 for m in moving)
    assert rms_leader_force(run) > 1.5 * rms_leader_force(follower_run)
