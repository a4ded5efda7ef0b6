"""The simulator and the carrying controller stepped in one process, as the services step them in
lockstep, without zenoh: the leader's target for the last state, the controller's answer to it,
the walker's slow work after the command is out, then one control tick of physics.

`closed_loop` is the one in-process loop of the tree: `cocarry bench` times it (`inprocess_rtf`)
and `cocarry sweep` runs each trial through it. It reads the clock only to time the controller's
step and its pending work for the observer.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from control.carry import CarryController, TickOutput
from sim import Simulator, SimulatorState


class Leader(Protocol):
    """A scripted leader (`tools.profiles.Profile`): the hand's offset [m] at time t [s]."""

    def offset(self, t: float) -> tuple[float, float, float]: ...


class Observer(Protocol):
    """Called after each tick with the state the controller answered, its answer, the seconds its
    step took and the seconds of its pending work (0 when it had none)."""

    def __call__(self, state: SimulatorState, out: TickOutput, step_s: float, work_s: float) -> None: ...


def closed_loop(sim: Simulator, cc: CarryController, leader: Leader, n_ticks: int,
                observe: Observer | None = None, stop_on_fall: bool = False,
                timer: Callable[[], float] = time.perf_counter) -> SimulatorState:
    """Step `n_ticks` control ticks from the simulator's current state (or until the robot has
    fallen, with `stop_on_fall`); returns the last state. The leader's hand is its start
    (`leader_handle_pos`) plus `leader.offset(t)` at each state's simulation time t."""
    p_leader0 = np.array(sim.model_info().leader_handle_pos)
    state = sim.state()
    for _ in range(n_ticks):
        sim.set_leader_target(p_leader0 + np.array(leader.offset(state.t)))
        t0 = timer()
        out = cc.step(state)
        t1 = timer()
        worked = cc.do_pending_work()
        work_s = timer() - t1 if worked else 0.0
        if observe is not None:
            observe(state, out, t1 - t0, work_s)
        sim.apply_command(out.q_target)
        sim.step_control()
        state = sim.state()
        if stop_on_fall and state.fallen:
            break
    return state
