"""The simulator's pure core: MuJoCo Talos + beam + a simulated leader, stepped by its caller."""

from sim.config import (
    ActuatorCfg,
    BeamCfg,
    LeaderArmCfg,
    PostureCfg,
    SensorNoiseCfg,
    SimCfg,
    SoleCfg,
)
from sim.posture import StandingPosture
from sim.simulator import ModelInfo, Simulator, SimulatorState

__all__ = [
    "ActuatorCfg",
    "BeamCfg",
    "LeaderArmCfg",
    "ModelInfo",
    "PostureCfg",
    "SensorNoiseCfg",
    "SimCfg",
    "Simulator",
    "SimulatorState",
    "SoleCfg",
    "StandingPosture",
]
