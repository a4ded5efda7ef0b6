"""Settings of the walking + whole-body IK core (`walking.py`), with units.

Defaults are the values that walked Talos reactively in MuJoCo (shared notes, "Reactive walking"
and the follower-prototype lessons): 0.8 s single support, 0.25 double-support ratio, 0.5
start/end ratio, 0.05 m foot lift, 0.17 m feet spacing, 0.02 m ZMP margin, about 10 pattern
generator timesteps per single support, a 0.18 m/s speed cap and CoM/feet task weights of 100.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class WalkCfg:
    """Walking pattern generator, footstep planner, IK and walk-command settings."""

    dt: float = 0.005  # control period [s] (200 Hz)

    # Walk pattern generator (placo HumanoidParameters)
    single_support_duration: float = 0.8  # [s]
    single_support_timesteps: int = 10  # WPG timesteps per single support (sets the WPG dt)
    double_support_ratio: float = 0.25  # double support duration / single support duration
    startend_double_support_ratio: float = 0.5  # start/end double support / single support
    planned_timesteps: int = 100  # WPG CoM planning horizon [WPG timesteps]
    # CoM height above the soles while walking [m]; None keeps the initial posture's, so that the
    # first plan does not step the CoM target (the simulator's standing posture is built for 0.85).
    com_height: float | None = None
    foot_height: float = 0.05  # swing foot lift [m]
    feet_spacing: float = 0.17  # lateral distance between the feet [m]
    foot_length: float = 0.20  # sole length [m] (the simulator's sole box)
    foot_width: float = 0.12  # sole width [m]
    zmp_margin: float = 0.02  # [m]
    max_step_forward: float = 0.20  # [m per step]
    max_step_backward: float = 0.20  # [m per step]
    max_step_lateral: float = 0.05  # [m per step]
    max_step_yaw: float = 0.20  # [rad per step]

    # Reactive stepping
    planned_steps: int = 3  # N steps planned at each (re)plan; replan cost grows steeply with N
    replan_period: float = 0.1  # minimum time between two replans [s]
    # Replans in the first part of a single support also move the swing foot's landing spot
    # (fraction of the single support; 0 keeps placo's behaviour, the landing fixed at lift-off).
    # Without it a command that changes around lift-off waits a whole step more.
    swing_retarget_ratio: float = 0.3
    replan_delay_ticks: int = 1  # a (re)plan requested at tick k is applied at tick k + d
    stop_delay: float = 0.5  # zero command this long closes the walk with one last step [s]
    v_zero: float = 1e-3  # |v| below this is a zero command [m/s] (and [rad/s] for yaw)

    # Walk-command law: v_walk = V + k_c (hand_x - trunk_x - reach_nominal), capped
    k_c: float = 0.3  # hand-reach correction gain [1/s]; the notes' limit cycle appears above 0.5
    v_max: float = 0.18  # forward/backward speed cap [m/s]
    vy_max: float = 0.05  # lateral speed cap [m/s]
    wz_max: float = 0.2  # yaw rate cap [rad/s]
    # Reach limits (hand midpoint minus trunk, along the forward axis) about the initial posture's
    # nominal reach [m]; the prototype measured 0.10-0.57 m around a 0.37 m nominal.
    reach_forward: float = 0.19
    reach_backward: float = 0.25

    # Whole-body IK (placo KinematicsSolver, all tasks soft)
    com_weight: float = 100.0
    feet_weight: float = 100.0  # position and orientation of both feet
    trunk_orientation_weight: float = 10.0
    hand_position_weight: float = 1.0
    hand_orientation_weight: float = 0.1
    # Joints task on the initial posture (arms, torso, head): only picks among redundant solutions;
    # at 1e-3 it pulled the hands 4-7 mm off their targets, at 1e-5 under 0.1 mm.
    posture_weight: float = 1e-5
    regularization: float = 1e-5  # on the joint steps of each tick
