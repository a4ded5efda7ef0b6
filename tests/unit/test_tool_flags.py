"""The numeric flags of `cocarry up`, `record`, `replay`, `watch` and `report` go through the one
configuration mechanism: a bad value is refused naming the flag, the field and its range."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import pytest

from cfg import from_flags
from services import launcher
from tools import lead, profiles, record, report, watch


def parser_of(add_args: Callable[[argparse.ArgumentParser], None]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    add_args(parser)
    return parser


CASES = [
    (launcher.add_args, launcher.UpCfg, launcher.FLAGS, ["--ui-port", "0"],
     "--ui-port 0: out of range, must be >= 1; ui_port is an integer in [1, 65535]"),
    (launcher.add_args, launcher.UpCfg, launcher.FLAGS, ["--ready-timeout", "-1"],
     "--ready-timeout -1: out of range, must be > 0"),
    (record.add_record_args, record.RecordCfg, record.RECORD_FLAGS, ["x.mcap", "--chunk-size", "0"],
     "--chunk-size 0: out of range, must be >= 1; chunk_kib is an integer in [1, 1048576] [KiB]"),
    (record.add_record_args, record.RecordCfg, record.RECORD_FLAGS, ["x.mcap", "--flush-interval", "0"],
     "--flush-interval 0: out of range, must be > 0"),
    (record.add_replay_args, record.ReplayCfg, record.REPLAY_FLAGS, ["x.mcap", "--speed", "1000"],
     "--speed 1000: out of range, must be < 1000"),
    (watch.add_args, watch.WatchCfg, watch.FLAGS, ["--every", "0"],
     "--every 0: out of range, must be >= 1; every is an integer in [1, 1e+06] [messages]"),
    (watch.add_args, watch.WatchCfg, watch.FLAGS, ["--duration", "soon"], "--duration soon: not a number"),
    (report.add_args, report.ReportCfg, report.FLAGS, ["x.mcap", "--until", "-1"],
     "--until -1: out of range, must be >= 0"),
    (report.add_args, report.ReportCfg, report.FLAGS, ["x.mcap", "--until", "nan"], "--until nan:"),
    (lead.add_args, lead.LeadCfg, lead.FLAGS, ["paper", "--rate", "10"],
     "--rate 10: out of range, must be >= 50; rate is a number in [50, 1000] [Hz]"),
    (lead.add_args, profiles.ProfileOpts, lead.PROFILE_FLAGS, ["paper", "--speed", "0"],
     "--speed 0: out of range, must be > 0; speed is a number in (0, 2] [m/s], or none"),
    (lead.add_args, profiles.ProfileOpts, lead.PROFILE_FLAGS, ["paper", "--hold-start", "-1"],
     "--hold-start -1: out of range, must be >= 0"),
    (lead.add_args, profiles.ProfileOpts, lead.PROFILE_FLAGS, ["circle", "--radius", "0"],
     "--radius 0: out of range, must be > 0; radius is a number in (0, 100] [m], or none"),
]


@pytest.mark.parametrize(("add_args", "cfg_cls", "flags", "argv", "words"), CASES)
def test_a_bad_value_names_the_flag_and_the_range(add_args, cfg_cls, flags, argv, words) -> None:
    args = parser_of(add_args).parse_args(argv)
    with pytest.raises(ValueError) as err:
        from_flags(cfg_cls(), args, flags)
    assert str(err.value).startswith(words), str(err.value)


def test_defaults_and_good_values_are_read() -> None:
    args = parser_of(record.add_record_args).parse_args(["x.mcap", "--chunk-size", "64", "--flush-interval", "0.2"])
    cfg = from_flags(record.RecordCfg(), args, record.RECORD_FLAGS)
    assert (cfg.chunk_kib, cfg.flush_interval, cfg.duration) == (64, 0.2, 0.0)
    assert from_flags(report.ReportCfg(), parser_of(report.add_args).parse_args(["x.mcap"]), report.FLAGS).until is None
    until = parser_of(report.add_args).parse_args(["x.mcap", "--until", "12.5"])
    assert from_flags(report.ReportCfg(), until, report.FLAGS).until == 12.5
    up = from_flags(launcher.UpCfg(), parser_of(launcher.add_args).parse_args([]), launcher.FLAGS)
    assert (up.ui_port, up.ready_timeout) == (8080, 90.0)


def test_lead_profile_flags_left_out_keep_the_profiles_defaults() -> None:
    args = parser_of(lead.add_args).parse_args(["paper", "--speed", "0.2", "--short"])
    opts = lead.opts_from_args(args)
    assert (opts.speed, opts.distance, opts.hold_start, opts.short) == (0.2, None, None, True)
    assert profiles.paper(opts).duration < profiles.paper(profiles.ProfileOpts()).duration


def test_the_foxglove_forms_flag_without_the_form_is_refused() -> None:
    args = parser_of(record.add_record_args).parse_args(["x.mcap", "--joints-period", "0.1"])
    with pytest.raises(ValueError, match="--joints-period .* needs --foxglove"):
        record.run_record(args)
    args = parser_of(record.add_record_args).parse_args(["x.mcap", "--foxglove", "--joints-period", "11"])
    with pytest.raises(ValueError, match=r"--joints-period 11: out of range, must be <= 10"):
        record.run_record(args)


def test_lead_takes_a_planar_profile_with_its_radius_and_distance() -> None:
    args = parser_of(lead.add_args).parse_args(["corner", "--radius", "0.3", "--distance", "1.2"])
    p = profiles.build_profile(args.profile, lead.opts_from_args(args))
    assert p.offset(p.duration) == pytest.approx((1.2, 1.2, 0.0))  # the L's far end
    assert p.length == pytest.approx(2 * (1.2 - 0.3) + math.pi / 2 * 0.3)
