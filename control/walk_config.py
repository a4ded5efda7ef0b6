"""Settings of the walking + whole-body IK core (`walking.py`).

Defaults are the values that walk torque-limited Talos reactively in MuJoCo: 0.4 s single
support, 0.25 double-support ratio (a 0.5 s step), 0.5 start/end ratio, 0.05 m foot lift, 0.17 m
feet spacing, 0.02 m ZMP margin, about 10 pattern generator timesteps per single support, CoM/feet
task weights of 100, and a 0.5 m/s speed cap, 0.25 m steps every 0.5 s.

The step period bounds the speed (v_max = max step / step period): a person carries at 0.3-0.5
m/s, and a body that starts its walk a step behind such a partner catches up only if it can walk
faster than they do, so the cap sits above the 0.4 m/s the follower is asked to keep up with.
Short, quick steps rather than long ones: each moves the CoM less far over the sole, so the leg
torques stay inside their URDF limits.

Live fields are read at each tick or replan; the others only when the walker is built (the placo
pattern generator and IK tasks are configured once), so they may change only at start-up.
"""

from __future__ import annotations

from dataclasses import dataclass

from cfg import check, integer, num


@dataclass(frozen=True)
class WalkCfg:
    """Walking pattern generator, footstep planner, IK and walk-command settings."""

    dt: float = num(0.005, gt=0.0, le=0.1, unit="s")  # control period (200 Hz)

    # Walk pattern generator (placo HumanoidParameters)
    single_support_duration: float = num(0.4, ge=0.1, le=5.0, unit="s")
    # WPG timesteps per single support (sets the WPG dt)
    single_support_timesteps: int = integer(10, ge=2, le=1000, unit="timesteps")
    # double support duration / single support duration
    double_support_ratio: float = num(0.25, ge=0.0, le=5.0, unit="-")
    # start/end double support / single support
    startend_double_support_ratio: float = num(0.5, ge=0.0, le=10.0, unit="-")
    planned_timesteps: int = integer(100, ge=10, le=10_000, unit="timesteps")  # WPG CoM planning horizon
    # CoM height above the soles while walking; None keeps the initial posture's, so that the
    # first plan does not step the CoM target (the simulator's standing posture is built for 0.85).
    com_height: float | None = num(None, ge=0.5, le=1.0, unit="m")
    foot_height: float = num(0.05, ge=0.0, le=0.3, unit="m")  # swing foot lift
    feet_spacing: float = num(0.17, ge=0.05, le=0.5, unit="m")  # lateral distance between the feet
    foot_length: float = num(0.20, ge=0.05, le=0.5, unit="m")  # sole length (the simulator's sole box)
    foot_width: float = num(0.12, ge=0.02, le=0.3, unit="m")  # sole width
    zmp_margin: float = num(0.02, ge=0.0, le=0.1, unit="m")
    max_step_forward: float = num(0.25, ge=0.0, le=0.5, unit="m/step")
    max_step_backward: float = num(0.25, ge=0.0, le=0.5, unit="m/step")
    max_step_lateral: float = num(0.05, ge=0.0, le=0.3, unit="m/step")
    max_step_yaw: float = num(0.20, ge=0.0, le=1.0, unit="rad/step")

    # Reactive stepping
    # N steps planned at each (re)plan; replan cost grows steeply with N
    planned_steps: int = integer(3, ge=2, le=20, unit="steps", live=True)
    replan_period: float = num(0.1, ge=0.0, le=10.0, unit="s", live=True)  # minimum time between two replans
    # Replans in the first part of a single support also move the swing foot's landing spot
    # (fraction of the single support; 0 keeps placo's behaviour, the landing fixed at lift-off).
    # Without it a command that changes around lift-off waits a whole step more.
    swing_retarget_ratio: float = num(0.3, ge=0.0, le=1.0, unit="-", live=True)
    # a (re)plan requested at tick k is applied at tick k + d
    replan_delay_ticks: int = integer(1, ge=0, le=100, unit="ticks", live=True)
    # zero command this long closes the walk with one last step
    stop_delay: float = num(0.5, ge=0.0, le=10.0, unit="s", live=True)
    # |v| below this is a zero command ([rad/s] for yaw)
    v_zero: float = num(1e-3, ge=0.0, le=0.1, unit="m/s", live=True)

    # Walk-command law: v_walk = V + k_c (hand_x - trunk_x - reach_nominal), capped
    # Hand-reach correction gain: above 0.5 the correction and the walker's lag form a limit cycle.
    k_c: float = num(0.3, ge=0.0, le=1.0, unit="1/s", live=True)
    v_max: float = num(0.5, ge=0.0, le=1.0, unit="m/s", live=True)  # forward/backward speed cap
    # Largest change of the forward walk command per second: a walker whose step length jumps
    # (a partner's sudden pull, the hands reaching their limit) lands off its balance.
    a_max: float = num(2.0, gt=0.0, le=1e3, unit="m/s²", live=True)
    vy_max: float = num(0.05, ge=0.0, le=0.3, unit="m/s", live=True)  # lateral speed cap
    # A lateral cap for a walker that does not walk forward (None: vy_max at every forward
    # speed): vy_max_side at vx = 0, going linearly to vy_max at |vx| = vy_side_fade and beyond
    # (`vy_cap`). Off by default. At 0.1 m/s, the sideways profile's pace, the 0.5 m side step is
    # followed 0.48 m (0.36 m at vy_max alone) at 30% less leader force (RMS 3.5 N against 5.0 N
    # over the whole run), but round the 2 m circle a body near the centre walks slowly forward
    # while it side-steps: at 0.13 m/s the leader's force RMS rose to 13.4-13.8 N against 7.5-8.5 N
    # (two start times), and one start gave peaks of 69.7 N at 0.11 m/s and 48.5 N at 0.14 m/s
    # (against 50-56 and 22-24 N); at 0.12 m/s it was cheaper (peaks 40 N against 51-54 N), at the
    # other paces within 1.3 N RMS of vy_max alone over the same two starts (`cocarry sweep
    # examples/sweep_circle.yaml`).
    vy_max_side: float | None = num(None, ge=0.0, le=0.3, unit="m/s", live=True)
    vy_side_fade: float = num(0.1, gt=0.0, le=1.0, unit="m/s", live=True)
    wz_max: float = num(0.2, ge=0.0, le=1.0, unit="rad/s", live=True)  # yaw rate cap
    # Reach limits (hand midpoint minus trunk, along the forward axis) about the initial posture's
    # nominal reach: the arms reach from about 0.10 to 0.57 m about a 0.37 m nominal.
    reach_forward: float = num(0.19, ge=0.0, le=0.4, unit="m", live=True)
    reach_backward: float = num(0.25, ge=0.0, le=0.4, unit="m", live=True)

    # Whole-body IK (placo KinematicsSolver, all tasks soft)
    com_weight: float = num(100.0, ge=0.0, le=1e6, unit="-")
    feet_weight: float = num(100.0, ge=0.0, le=1e6, unit="-")  # position and orientation of both feet
    trunk_orientation_weight: float = num(10.0, ge=0.0, le=1e6, unit="-")
    hand_position_weight: float = num(1.0, ge=0.0, le=1e6, unit="-")
    hand_orientation_weight: float = num(0.1, ge=0.0, le=1e6, unit="-")
    # Joints task on the initial posture (arms, torso, head): it only picks among redundant
    # solutions, so it is weak enough not to pull the hands off their targets.
    posture_weight: float = num(1e-5, ge=0.0, le=1e6, unit="-")
    # The hands hold their world target while the measured body sways about the IK's planned one with
    # each step (`WalkingController._sway`): this fraction of the sway along the heading and in
    # height, and of the trunk's tilts, is taken off the hand targets (across the heading and about
    # the vertical the planar law answers it), so that the beam moves with the partner and not with
    # the trunk (hands that ride with it shake the beam by about 0.05 m/s at the step frequency, and
    # its velocity no longer fits the paper's four CVPs). The body's drift slower than
    # `body_drift_tau` is left alone (a body a step behind its plan drifts by ~0.1 m as it speeds up
    # or brakes, and holding that would spend the arms' reach), and the hands are moved against at
    # most `hold_hands_max` (the step's sway is 1-3 cm; a body that lurches further off its plan keeps
    # the beam with it, and the partner steadies it through the beam). The hold fades in over
    # `hold_fade` as a walk starts and out as soon as the walk command is zero (a standing body does
    # not sway; a braking one is steadied by the beam through its arms) or the controller skips states
    # (the sway it answers is then old). Held hands leave a ripple of the object's velocity at the
    # step frequency in a phase that would lengthen or shorten every step alike: the walk command
    # takes the object's velocity through a notch there (`CouplingCfg.step_notch_q`), without which
    # the passive follower's planned body fell behind its command braking out of a backward walk.
    hold_hands_gain: float = num(1.0, ge=0.0, le=1.0, unit="-", live=True)
    body_drift_tau: float = num(1.5, gt=0.0, le=100.0, unit="s", live=True)
    hold_hands_max: float = num(0.03, ge=0.0, le=0.2, unit="m", live=True)
    hold_fade: float = num(1.0, gt=0.0, le=10.0, unit="s", live=True)
    # The hold fades out too (over `hold_fade`) while the walk command is faster than this: a
    # brisk body lurches off its plan by more than the sway, and held against it the follower
    # fell at 0.3-0.35 m/s in 4 of 8 paper reversals where it stood with the hands riding.
    hold_pace_max: float = num(0.25, ge=0.0, le=2.0, unit="m/s", live=True)
    regularization: float = num(1e-5, ge=0.0, le=1e6, unit="-")  # on the joint steps of each tick
    # The stance ankles turned against the measured body's tilt off the IK's planned one
    # (`WalkingController._stabilized`): dq = tilt_gain * tilt + tilt_rate_gain * d(tilt)/dt, in
    # roll and pitch about the planned heading, on the fast part of the tilt (its part slower than
    # `body_drift_tau`, a body settled a little off its plan, is left alone: fed back too, with a
    # proportional gain alone, 6 of 9 circles fell). Without it the walker had no feedback of the
    # measured body: the circle of issue 14 fell at 4 of 9 paces between 0.11 and 0.19 m/s, and
    # the proactive follower's peak leader force in the 45 brisk reversals was 59 N against the
    # passive one's 51 N. The rate term is what holds the body up: it damps its rocking from
    # foot to foot. With 0.05 s alone, the 9 circles and the 45 brisk reversals stand under both
    # followers (peak 55.6 N proactive, 59.9 N passive), and the paper task's beam fits its four
    # CVPs with r = 0.991; all stand with 0.1 s too, and with tilt_gain 0.5 or 1.0 beside it. A
    # proportional gain alone (0.5, 1.0) only moved the falls about (7 of 9 circles stood, 3-10 of
    # 45 brisk reversals fell); beside the rate term, 1.0 lowers the brisk peak to 38 N, but leans
    # the body back at the reversal: the move-back is seen up to 0.545 s late (0.395-0.445 s
    # without it) and r falls to 0.98. Faded out at a brisk pace, like the hands' hold, 7 of 45
    # brisk reversals fell.
    tilt_gain: float = num(0.0, ge=0.0, le=10.0, unit="rad/rad", live=True)
    tilt_rate_gain: float = num(0.05, ge=0.0, le=10.0, unit="s", live=True)
    # the correction's bound: a body tipping over by more is past what its ankles can save
    tilt_max: float = num(0.15, ge=0.0, le=1.0, unit="rad", live=True)

    def vy_cap(self, vx: float) -> float:
        """The lateral speed cap [m/s] at the forward speed vx [m/s]: vy_max_side at vx = 0,
        vy_max from |vx| = vy_side_fade on, linear between; vy_max without a vy_max_side."""
        if self.vy_max_side is None:
            return self.vy_max
        f = min(abs(vx) / self.vy_side_fade, 1.0)
        return self.vy_max_side + f * (self.vy_max - self.vy_max_side)

    def __post_init__(self) -> None:
        check(self)
