"""Configuration of the simulator: one nested dataclass per component, built once and passed down.

Every number carries its unit in a trailing comment. `SimCfg.validate()` refuses inconsistent
settings before any model is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class ActuatorCfg:
    """Position servos on the 32 joints (gains from the walking trials, shared/notes/feasibility.md).

    They exceed the URDF effort limits on purpose (kp 3000 sags and falls, 7000 passes); the
    simulator reports the peak |torque| / effort ratio so the excess can be watched.
    """

    legs_torso_kp: float = 10000.0  # [N·m/rad] leg_* and torso_* joints
    legs_torso_kv: float = 200.0  # [N·m·s/rad]
    arms_kp: float = 800.0  # [N·m/rad] arm_* joints
    arms_kv: float = 16.0  # [N·m·s/rad]
    head_kp: float = 200.0  # [N·m/rad]
    head_kv: float = 4.0  # [N·m·s/rad]
    gripper_kp: float = 100.0  # [N·m/rad]
    gripper_kv: float = 2.0  # [N·m·s/rad]
    armature: float = 0.2  # [kg·m²] reflected rotor inertia, every joint (stabilises the stiff servos)
    joint_damping: float = 0.0  # [N·m·s/rad] passive joint damping, every joint


@dataclass(frozen=True)
class SoleCfg:
    """The primitive box under each foot: the robot's only contact with the floor."""

    size: tuple[float, float, float] = (0.20, 0.12, 0.02)  # [m] full length, width, thickness
    friction: float = 1.0  # [-] sliding friction coefficient (floor uses the same)


@dataclass(frozen=True)
class BeamCfg:
    """The paper's table-like object: a rigid beam along the robot's forward axis (+x).

    Two robot handles sit on a cross-bar at the near end (one per hand, where the hands are in the
    standing posture), one leader handle at the far end. `mass` defaults to 4 kg, not the trials'
    10 kg, so that the leader can let go without toppling the robot (which has no balance
    controller): alone, the robot holds the beam's whole moment, which shifts its centre of
    pressure by mass·(hand reach + length/2)/(total mass) = 4·1.25/94 = 5.3 cm, and the arms'
    underdamped response (kp 800, kv 16) nearly doubles that for ~0.3 s, touching the sole's
    10 cm toe edge. Measured on release: 4 kg recovers quickly, 5 kg rocks on its toes for ~1 s,
    6 kg and 10 kg (12.5 cm static shift, beyond the sole) topple it.
    """

    length: float = 1.8  # [m] from the robot handles' cross-bar to the leader handle, along +x
    mass: float = 4.0  # [kg] uniform along the length
    section: tuple[float, float] = (0.04, 0.04)  # [m] bar cross-section (width, height), for inertia
    collide_with_floor: bool = True  # the beam (not the robot) may rest on the floor if dropped


@dataclass(frozen=True)
class PostureCfg:
    """The initial standing posture, solved once with placo's KinematicsSolver (then cached)."""

    feet_spacing: float = 0.17  # [m] lateral distance between the sole centres, feet flat at z = 0
    com_height: float = 0.85  # [m] CoM above the floor, CoM over the feet midpoint
    # Robot handle (hand grasp point) positions relative to the feet midpoint [m]: forward reach,
    # half the lateral spacing of the two handles, height ("waist height": the pelvis is at ~0.97 m).
    hand_forward: float = 0.35  # [m]
    hand_half_spacing: float = 0.20  # [m]
    hand_height: float = 0.85  # [m]
    ik_iterations: int = 300  # [-] KinematicsSolver.solve() calls
    cache: bool = True  # cache the solution on disk (keyed by URDF and this cfg)


@dataclass(frozen=True)
class LeaderArmCfg:
    """The person at the far end: a human-arm impedance between their hand and the leader handle.

    F = K (p_hand - p_handle) + D (v_hand - v_handle) + share·m·g·z, clipped to `max_force`.
    K: human arm endpoint stiffness is a few hundred N/m in relaxed postures (Mussa-Ivaldi, Hogan &
    Bizzi, J. Neurosci. 1985: ~200-700 N/m; Burdet et al., Nature 2001: ~300-1000 N/m when
    co-contracting); 350 N/m is the middle of the relaxed range and the value the trials walked
    with. D: measured endpoint damping is ~5-50 N·s/m (Tsuji et al., IEEE SMC 1995); 60 N·s/m,
    the upper end, makes the coupling to the leader's half of the beam (m/2 = 2.5 kg) overdamped,
    so a still leader does not oscillate the beam.
    The hand follows the target through a critically damped 2nd-order filter with time constant
    `filter_tau`: 0.1 s (bandwidth 1.6 Hz, above deliberate carrying motions, which stay under
    ~1 Hz) turns the browser's 20 Hz position steps (50 ms) into a smooth hand motion.
    """

    stiffness: tuple[float, float, float] = (350.0, 350.0, 350.0)  # [N/m] K, world x, y, z
    damping: tuple[float, float, float] = (60.0, 60.0, 60.0)  # [N·s/m] D, world x, y, z
    weight_share: float = 0.5  # [-] fraction of the beam's weight the leader carries (feed-forward)
    max_force: float = 150.0  # [N] bound on |F| (a person pulling hard with one arm)
    filter_tau: float = 0.1  # [s] time constant of the target smoothing filter


@dataclass(frozen=True)
class SensorNoiseCfg:
    """Wrist force-torque sensor imperfections, off by default; seeded so runs are repeatable."""

    force_std: float = 0.0  # [N] white noise per axis, drawn at each state() call
    torque_std: float = 0.0  # [N·m]
    force_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [N] constant offset, world frame
    torque_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [N·m]
    seed: int = 0  # RNG seed, re-applied by reset()


@dataclass(frozen=True)
class SimCfg:
    """The whole simulated scene: robot, beam, leader, floor, and the stepping rates."""

    # 1 ms: the issue's 1-2 ms range and one of the feasibility trials' two working steps (0.002
    # does not divide the 5 ms control tick: it would need 2.5 substeps). 5 substeps per tick also
    # spread the service's per-tick cost (state readout, encoding, publishing) over more physics.
    # 2.5 ms (2 substeps) walked as well, ~20% faster in closed loop: `SimCfg(dt_physics=0.0025)`.
    dt_physics: float = 0.001  # [s]
    dt_control: float = 0.005  # [s] one step_control() tick (200 Hz)
    gravity: float = 9.81  # [m/s²]
    solver_iterations: int = 50  # [-] MuJoCo constraint solver iterations
    settle_time: float = 2.0  # [s] simulated once at build to start in static equilibrium
    joint_limit_tolerance: float = 1e-3  # [rad] commands this far past a limit are clipped, beyond refused
    fallen_height_ratio: float = 0.6  # [-] fallen when the base is below this x its standing height
    fallen_tilt: float = math.radians(45.0)  # [rad] ... or the trunk tilts past this
    weld_solref: tuple[float, float] = (0.005, 1.0)  # [s, -] hand-handle welds: time constant, damping ratio
    weld_solimp: tuple[float, float, float] = (0.99, 0.999, 0.001)  # [-, -, m] weld impedance d0, dwidth, width
    actuator: ActuatorCfg = field(default_factory=ActuatorCfg)
    sole: SoleCfg = field(default_factory=SoleCfg)
    beam: BeamCfg = field(default_factory=BeamCfg)
    posture: PostureCfg = field(default_factory=PostureCfg)
    leader: LeaderArmCfg = field(default_factory=LeaderArmCfg)
    noise: SensorNoiseCfg = field(default_factory=SensorNoiseCfg)

    @property
    def n_substeps(self) -> int:
        """Physics steps per control tick."""
        return round(self.dt_control / self.dt_physics)

    def validate(self) -> None:
        """Raise ValueError naming the first inconsistent field."""
        if not self.dt_physics > 0.0:
            raise ValueError(f"SimCfg.dt_physics: must be > 0, got {self.dt_physics}")
        ratio = self.dt_control / self.dt_physics
        if self.n_substeps < 1 or abs(ratio - self.n_substeps) > 1e-9 * ratio:
            raise ValueError(
                f"SimCfg.dt_control: {self.dt_control} s must be a whole multiple of dt_physics "
                f"{self.dt_physics} s (ratio {ratio:g})"
            )
        if not 2.0 * self.dt_physics <= self.weld_solref[0]:
            raise ValueError(f"SimCfg.weld_solref: time constant must be >= 2 dt_physics, got {self.weld_solref}")
        if not (self.beam.length > 0.0 and self.beam.mass > 0.0):
            raise ValueError(f"BeamCfg: length and mass must be > 0, got {self.beam.length}, {self.beam.mass}")
        if not self.leader.filter_tau > 0.0:
            raise ValueError(f"LeaderArmCfg.filter_tau: must be > 0, got {self.leader.filter_tau}")
        if not self.leader.max_force >= 0.0:
            raise ValueError(f"LeaderArmCfg.max_force: must be >= 0, got {self.leader.max_force}")
        if self.settle_time < 0.0:
            raise ValueError(f"SimCfg.settle_time: must be >= 0, got {self.settle_time}")
