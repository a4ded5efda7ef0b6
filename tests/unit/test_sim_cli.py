"""`cocarry sim` options: parsed into the simulator's configuration, bad values refused by name."""

from __future__ import annotations

import argparse
import re

import pytest

from services.simulator import add_args, cfg_from_args


def parse(*argv: str):
    parser = argparse.ArgumentParser()
    add_args(parser)
    return cfg_from_args(parser.parse_args(list(argv)))


def test_sensor_noise_is_off_by_default_and_set_by_the_flags() -> None:
    assert parse().sim.noise.force_std == 0.0 and parse().sim.noise.force_bias == (0.0, 0.0, 0.0)
    noise = parse("--force-noise", "0.5", "--torque-noise", "0.05", "--force-bias", "1,0,-2",
                  "--torque-bias", "0,0.1,0", "--noise-seed", "7").sim.noise
    assert (noise.force_std, noise.torque_std, noise.seed) == (0.5, 0.05, 7)
    assert noise.force_bias == (1.0, 0.0, -2.0) and noise.torque_bias == (0.0, 0.1, 0.0)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (("--force-noise", "-1"), "--force-noise -1: out of range, must be >= 0; "
                                  "noise.force_std is a number in [0, 100] [N]"),
        (("--torque-noise", "nan"), "--torque-noise nan: not a finite number; noise.torque_std is a number in [0, 20]"),
        (("--force-bias", "1,2"), "--force-bias 1,2: not 3 numbers; noise.force_bias is 3 numbers in [-200, 200] [N]"),
        (("--force-bias", "a,b,c"), "--force-bias a,b,c: element 0: not a number"),
        (("--torque-bias", "0,0,1e9"), "--torque-bias 0,0,1e9: element 2: out of range, must be <= 50; "
                                       "noise.torque_bias is 3 numbers in [-50, 50]"),
        (("--beam-mass", "0"), "--beam-mass 0: out of range, must be > 0; beam.mass is a number in (0, 50] [kg]"),
        (("--leader-stiffness", "6000"), "--leader-stiffness 6000: out of range, must be <= 5000; "
                                         "each element of leader.stiffness is a number in (0, 5000] [N/m]"),
        (("--command-timeout", "soon"), "--command-timeout soon: not a number; command_timeout is a number in (0, 10]"),
        (("--noise-seed", "1.5"), "--noise-seed 1.5: must be an integer"),
    ],
)
def test_bad_values_are_refused_naming_the_flag_and_the_fields_range(argv: tuple[str, ...], words: str) -> None:
    with pytest.raises(ValueError, match=re.escape(words)):
        parse(*argv)


def test_one_number_sets_every_axis_of_the_leader_arm() -> None:
    leader = parse("--leader-stiffness", "200", "--leader-damping", "40").sim.leader
    assert leader.stiffness == (200.0, 200.0, 200.0) and leader.damping == (40.0, 40.0, 40.0)


def test_soles_hold_their_yaw_unless_told_not_to() -> None:
    assert parse().sim.sole.holds_yaw and parse("--soles-hold-yaw").sim.sole.holds_yaw
    assert not parse("--no-soles-hold-yaw").sim.sole.holds_yaw
    sole = parse("--noslip-iterations", "4").sim.sole
    assert sole.holds_yaw and sole.noslip_iterations == 4
    with pytest.raises(ValueError, match=re.escape("--noslip-iterations 0: out of range, must be >= 1")):
        parse("--soles-hold-yaw", "--noslip-iterations", "0")
