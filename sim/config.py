"""Configuration of the simulator: one nested dataclass per component, built once and passed down.

Every field declares its range and unit next to its default (`cfg`); the constraints between
fields follow in `__post_init__`, so an inconsistent cfg is refused before any model is built.
None of these may change while the simulator runs: the scene is built from them once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cfg import CfgError, check, flag, integer, num, vec


@dataclass(frozen=True)
class ActuatorCfg:
    """Position servos on the 32 joints, each clamped at `torque_scale` times its URDF effort.

    The clamp is Talos's: a servo asks for the torque its gains give and gets at most what the
    joint's motor delivers, so `peak_torque_ratio` in the state never exceeds `torque_scale`.
    The leg and torso gains are stiff so that the legs do not sag under the robot's weight; the
    clamp, not a softer gain, bounds what they take.
    """

    legs_torso_kp: float = num(10000.0, gt=0.0, le=1e6, unit="N·m/rad")  # leg_* and torso_* joints
    legs_torso_kv: float = num(200.0, ge=0.0, le=1e5, unit="N·m·s/rad")
    arms_kp: float = num(800.0, gt=0.0, le=1e6, unit="N·m/rad")  # arm_* joints
    arms_kv: float = num(16.0, ge=0.0, le=1e5, unit="N·m·s/rad")
    head_kp: float = num(200.0, gt=0.0, le=1e6, unit="N·m/rad")
    head_kv: float = num(4.0, ge=0.0, le=1e5, unit="N·m·s/rad")
    gripper_kp: float = num(100.0, gt=0.0, le=1e6, unit="N·m/rad")
    gripper_kv: float = num(2.0, ge=0.0, le=1e5, unit="N·m·s/rad")
    # reflected rotor inertia, every joint (stabilises the stiff servos)
    armature: float = num(0.2, ge=0.0, le=100.0, unit="kg·m²")
    joint_damping: float = num(0.0, ge=0.0, le=1e4, unit="N·m·s/rad")  # passive joint damping, every joint
    # every actuator's force range is ±(torque_scale × URDF effort): 1 is Talos, other values are
    # for studies of a weaker or stronger robot
    torque_scale: float = num(1.0, gt=0.0, le=100.0, unit="-")

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class SoleCfg:
    """The primitive box under each foot: the robot's only contact with the floor.

    Talos' foot (the URDF's `ankle_X_collision.stl`) is within 3 mm of the floor on a 0.208 x
    0.124 m outline, x -0.110 to +0.099 m and y ±0.062 m in the sole frame. The box, 0.20 x 0.12 m
    on the sole frame, has the same toe (to 1 mm), ends 1 cm short of the heel and 2 mm inside each
    side: a support polygon no larger than the real one. It is also the walker's foot
    (control/walk_config.py `foot_length`, `foot_width`).

    `holds_yaw` (the default) makes the soles hold their yaw as rubber soles do (sim/scene.py
    `sole_torsional_friction`): torsional friction (condim 4), and MuJoCo's noslip pass, which makes
    friction hard inside its cone. Without the pass, soft contacts creep under any tangential load:
    a standing robot under a twist 80 % of what its soles can hold turns by degrees in seconds and
    keeps turning (tests/integration/test_sole_contact.py). With it the soles get their own,
    overdamped contact (`solref`): on MuJoCo's own (0.02 s, 1) the 90° corner falls (a side step
    begun while the body sways toward the foot it lifts: tests/integration/test_planar_inprocess.py)
    and at 0.1 m/s the follower's FSM runs two cycles more (test_closed_loop_inprocess.py).
    On soles that no longer slip the walker's sideways sway is what decides whether a walk stays
    up, and until the walker damped its measured tilt (`WalkCfg.tilt_rate_gain`) these soles were
    not the default: a controller that answered every 2nd state tilted past 6.7° or fell on them
    (test_skipped_states.py), and the simulator's safe hold fell when the controller went at the
    start of a left stance at a brisk walk (test_safe_hold.py). With the damping those pass, the
    circle of 2 m radius keeps the beam within 6.6° of the heading and the footprints within 3.7°
    of the body (on the soft soles the body turned 37-45° off its footprints), and 9 circles at
    0.11-0.19 m/s and 90 brisk reversals (0.3-0.4 m/s, both followers) stand. False (`cocarry sim
    --no-soles-hold-yaw`) is MuJoCo's soft friction, condim 3: about 20 % less physics time.
    """

    size: tuple[float, float, float] = vec((0.20, 0.12, 0.02), gt=0.0, le=1.0, unit="m")  # length, width, thickness
    friction: float = num(1.0, gt=0.0, le=10.0, unit="-")  # sliding friction coefficient (floor uses the same)
    holds_yaw: bool = flag(True)  # torsional friction and the noslip pass (above); False: condim 3, soft
    # MuJoCo noslip iterations with `holds_yaw` (opt.noslip_iterations, for every contact: the
    # soles', and a dropped beam's): 3 already stops the creep, 10 leaves a margin
    noslip_iterations: int = integer(10, ge=1, le=1000, unit="-")
    # The soles' contact with `holds_yaw` (MuJoCo solref: time constant, damping ratio; MuJoCo's
    # own (0.02, 1) without it): its stiffness, k ∝ 1/(τ ζ)², so the same 0.55 mm sink at the
    # standing robot's sole corners, and twice its damping, b ∝ 1/τ: an overdamped contact, a
    # rubber sole that lands without bouncing. Time constant at least 2 dt_physics.
    solref: tuple[float, float] = vec((0.01, 2.0), gt=0.0, le=10.0, unit="s, -")

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class BeamCfg:
    """The paper's table-like object: a rigid beam along the robot's forward axis (+x).

    Two robot handles sit on a cross-bar at the near end (one per hand, where the hands are in the
    standing posture), one leader handle at the far end. `mass` defaults to 4 kg, not the trials'
    10 kg, so that the leader can let go without toppling the robot (which has no balance
    controller): alone, the robot holds the beam's whole moment, which shifts its centre of
    pressure by mass·(hand reach + length/2)/(total mass) = 4·1.25/94 = 5.3 cm, and the arms'
    underdamped response (kp 800, kv 16) nearly doubles that for a moment, close to the sole's
    10 cm toe edge; 10 kg would shift it 12.5 cm, beyond the sole.
    """

    length: float = num(1.8, gt=0.0, le=5.0, unit="m")  # from the robot handles' cross-bar to the leader handle
    mass: float = num(4.0, gt=0.0, le=50.0, unit="kg")  # uniform along the length
    # bar cross-section (width, height), for inertia
    section: tuple[float, float] = vec((0.04, 0.04), gt=0.0, le=0.5, unit="m")
    collide_with_floor: bool = flag(True)  # the beam (not the robot) may rest on the floor if dropped

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class PostureCfg:
    """The initial standing posture, solved once with placo's KinematicsSolver (then cached)."""

    # lateral distance between the sole centres, feet flat at z = 0
    feet_spacing: float = num(0.17, ge=0.05, le=0.5, unit="m")
    com_height: float = num(0.85, ge=0.5, le=1.0, unit="m")  # CoM above the floor, CoM over the feet midpoint
    # Robot handle (hand grasp point) positions relative to the feet midpoint: forward reach,
    # half the lateral spacing of the two handles, height ("waist height": the pelvis is at ~0.97 m).
    hand_forward: float = num(0.35, ge=0.0, le=1.0, unit="m")
    hand_half_spacing: float = num(0.20, gt=0.0, le=0.5, unit="m")
    hand_height: float = num(0.85, ge=0.3, le=1.5, unit="m")
    ik_iterations: int = integer(300, ge=1, le=100_000, unit="-")  # KinematicsSolver.solve() calls
    cache: bool = flag(True)  # cache the solution on disk (keyed by URDF and this cfg)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class LeaderArmCfg:
    """The person at the far end: a human-arm impedance between their hand and the leader handle.

    F = K (p_hand - p_handle) + D (v_hand - v_handle) + share·m·g·z, clipped to `max_force`.
    K: human arm endpoint stiffness is a few hundred N/m in relaxed postures (Mussa-Ivaldi, Hogan &
    Bizzi, J. Neurosci. 1985: ~200-700 N/m; Burdet et al., Nature 2001: ~300-1000 N/m when
    co-contracting); 350 N/m is the middle of the relaxed range. D: measured endpoint damping is
    ~5-50 N·s/m (Tsuji et al., IEEE SMC 1995); 60 N·s/m, the upper end, makes the coupling to the
    leader's half of the beam (m/2 = 2.5 kg) overdamped, so a still leader does not oscillate the
    beam.
    The hand follows the target through a critically damped 2nd-order filter with time constant
    `filter_tau`: 0.1 s (bandwidth 1.6 Hz, above deliberate carrying motions, which stay under
    ~1 Hz) turns the browser's 20 Hz position steps (50 ms) into a smooth hand motion.
    """

    # K and D along world x, y, z
    stiffness: tuple[float, float, float] = vec((350.0, 350.0, 350.0), gt=0.0, le=5000.0, unit="N/m")
    damping: tuple[float, float, float] = vec((60.0, 60.0, 60.0), gt=0.0, le=1000.0, unit="N·s/m")
    # fraction of the beam's weight the leader carries (feed-forward)
    weight_share: float = num(0.5, ge=0.0, le=1.0, unit="-")
    max_force: float = num(150.0, ge=0.0, unit="N")  # bound on |F| (a person pulling hard with one arm)
    filter_tau: float = num(0.1, gt=0.0, le=10.0, unit="s")  # time constant of the target smoothing filter

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class SensorNoiseCfg:
    """Wrist force-torque sensor imperfections, off by default; seeded so runs are repeatable."""

    force_std: float = num(0.0, ge=0.0, le=100.0, unit="N")  # white noise per axis, drawn at each state() call
    torque_std: float = num(0.0, ge=0.0, le=20.0, unit="N·m")
    # constant offset, world frame
    force_bias: tuple[float, float, float] = vec((0.0, 0.0, 0.0), ge=-200.0, le=200.0, unit="N")
    torque_bias: tuple[float, float, float] = vec((0.0, 0.0, 0.0), ge=-50.0, le=50.0, unit="N·m")
    seed: int = integer(0, ge=0, le=2**32 - 1, unit="-")  # RNG seed, re-applied by reset()

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class SimCfg:
    """The whole simulated scene: robot, beam, leader, floor, and the stepping rates."""

    # Physics step: 1 ms divides the 5 ms control tick (0.002 would need 2.5 substeps), and 5
    # substeps per tick spread the service's per-tick cost (state readout, encoding, publishing)
    # over more physics. 2.5 ms (2 substeps) walks as well, with fewer steps per tick.
    dt_physics: float = num(0.001, gt=0.0, le=0.01, unit="s")
    dt_control: float = num(0.005, gt=0.0, le=0.1, unit="s")  # one step_control() tick (200 Hz)
    gravity: float = num(9.81, ge=0.0, le=100.0, unit="m/s²")
    solver_iterations: int = integer(50, ge=1, le=10_000, unit="-")  # MuJoCo constraint solver iterations
    settle_time: float = num(2.0, ge=0.0, le=60.0, unit="s")  # simulated once at build to start in static equilibrium
    # commands this far past a joint limit are clipped, beyond it refused
    joint_limit_tolerance: float = num(1e-3, ge=0.0, le=0.1, unit="rad")
    # fallen when the base is below this times its standing height ...
    fallen_height_ratio: float = num(0.6, gt=0.0, lt=1.0, unit="-")
    fallen_tilt: float = num(math.radians(45.0), gt=0.0, le=math.pi, unit="rad")  # ... or the trunk tilts past this
    # hand-handle welds: time constant, damping ratio
    weld_solref: tuple[float, float] = vec((0.005, 1.0), gt=0.0, le=10.0, unit="s, -")
    # weld impedance d0, dwidth, width
    weld_solimp: tuple[float, float, float] = vec((0.99, 0.999, 0.001), gt=0.0, lt=1.0, unit="-, -, m")
    actuator: ActuatorCfg = field(default_factory=ActuatorCfg)
    sole: SoleCfg = field(default_factory=SoleCfg)
    beam: BeamCfg = field(default_factory=BeamCfg)
    posture: PostureCfg = field(default_factory=PostureCfg)
    leader: LeaderArmCfg = field(default_factory=LeaderArmCfg)
    noise: SensorNoiseCfg = field(default_factory=SensorNoiseCfg)

    def __post_init__(self) -> None:
        check(self)
        ratio = self.dt_control / self.dt_physics
        if self.n_substeps < 1 or abs(ratio - self.n_substeps) > 1e-9 * ratio:
            raise CfgError("dt_control", self.dt_control,
                           f"must be a whole multiple of dt_physics={self.dt_physics!r} (ratio {ratio:g})")
        if self.sole.holds_yaw and not 2.0 * self.dt_physics <= self.sole.solref[0]:
            raise CfgError("sole.solref", self.sole.solref,
                           f"time constant must be >= 2 dt_physics = {2.0 * self.dt_physics!r}")
        if not 2.0 * self.dt_physics <= self.weld_solref[0]:
            raise CfgError("weld_solref", self.weld_solref,
                           f"time constant must be >= 2 dt_physics = {2.0 * self.dt_physics!r}")

    @property
    def n_substeps(self) -> int:
        """Physics steps per control tick."""
        return round(self.dt_control / self.dt_physics)
