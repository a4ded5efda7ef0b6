"""`cocarry ui` options: parsed into the UI's configuration, bad values refused by name."""

from __future__ import annotations

import argparse

import pytest

from web_ui.app import FLAGS, UiCfg, add_args, from_flags


def parse(*argv: str) -> UiCfg:
    parser = argparse.ArgumentParser()
    add_args(parser)
    args = parser.parse_args(list(argv))
    return from_flags(UiCfg(rig=args.rig, host=args.host, stats_file=args.stats_file), args, FLAGS)


def test_defaults_and_flags() -> None:
    assert (parse().port, parse().scene_hz, parse().stats_file) == (8080, 30.0, "")
    cfg = parse("--port", "9000", "--scene-hz", "12.5", "--stats-file", "ui.json", "--rig", "lab_2")
    assert (cfg.port, cfg.scene_hz, cfg.stats_file, cfg.rig) == (9000, 12.5, "ui.json", "lab_2")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (("--port", "0"), "--port 0: out of range, must be >= 1; port is an integer in [1, 65535]"),
        (("--port", "70000"), "--port 70000: out of range, must be <= 65535"),
        (("--port", "80.5"), "--port 80.5: "),
        (("--scene-hz", "0"), "--scene-hz 0: out of range, must be > 0; scene_hz is a number in (0, 240] [Hz]"),
        (("--scene-hz", "fast"), "--scene-hz fast: not a number"),
    ],
)
def test_bad_values_are_refused_naming_the_flag_and_the_range(argv: tuple[str, ...], words: str) -> None:
    with pytest.raises(ValueError) as err:
        parse(*argv)
    assert str(err.value).startswith(words), str(err.value)


def test_a_bad_rig_name_is_refused() -> None:
    with pytest.raises(ValueError, match="rig name 'a/b' is invalid"):
        parse("--rig", "a/b")
