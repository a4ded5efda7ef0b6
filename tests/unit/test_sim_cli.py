"""`cocarry sim` options: parsed into the simulator's configuration, bad values refused by name."""

from __future__ import annotations

import argparse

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
        (("--force-noise", "-1"), "--force-noise: -1.0 is out of range"),
        (("--torque-noise", "nan"), "--torque-noise: nan is out of range"),
        (("--force-bias", "1,2"), "--force-bias: '1,2' must be three numbers"),
        (("--force-bias", "a,b,c"), "--force-bias: 'a,b,c' is not three numbers"),
        (("--torque-bias", "0,0,1e9"), "--torque-bias: '0,0,1e9' must be three numbers"),
        (("--beam-mass", "0"), "--beam-mass: 0.0 is out of range"),
    ],
)
def test_bad_values_are_refused_naming_the_flag(argv: tuple[str, ...], words: str) -> None:
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(".", r"\.")):
        parse(*argv)
