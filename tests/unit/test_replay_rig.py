"""`tools.record.replay_rig`: the rig a replay publishes onto, with and without the `replay` role;
`tools.record.ModelAnswerer`: which recorded `sim/model` the replay answers with, and when."""

from __future__ import annotations

import pytest

from protocol.codec import encode
from protocol.keys import RigKeys
from tests.integration.test_record import model, state
from tools.record import ModelAnswerer, Recorded, replay_rig


def test_without_the_replay_role_the_recorded_rig_or_the_one_asked_for():
    assert replay_rig(None, "default", None) == "default"
    assert replay_rig("other", "default", "leader") == "other"


def test_the_replay_role_goes_to_rig_replay_or_a_replay_rig_asked_for():
    assert replay_rig(None, "default", "replay") == "replay"
    assert replay_rig("replay-run7", "default", "replay") == "replay-run7"


@pytest.mark.parametrize("asked", ["default", "xreplay", "lab"])
def test_the_replay_role_refuses_any_other_rig_naming_the_flag(asked):
    with pytest.raises(ValueError, match=f"--rig {asked}: the 'replay' role may publish only onto rigs"):
        replay_rig(asked, "default", "replay")


def test_a_bad_rig_name_is_refused():
    with pytest.raises(ValueError, match="rig name"):
        replay_rig("replay/x", "default", "replay")


def _rec(key: str, msg, t_ns: int) -> Recorded:
    return Recorded(key, t_ns, t_ns, encode(msg), type(msg).__name__)


def test_the_model_in_force_is_the_last_one_reached_and_the_first_before_any():
    keys = RigKeys("default")
    recs = [_rec(keys.sim_state, state(1), 5_000_000), _rec(keys.sim_model, model(10.0), 6_000_000),
            _rec(keys.sim_state, state(2), 10_000_000), _rec(keys.sim_model, model(12.0), 11_000_000),
            _rec(keys.sim_state, state(3), 15_000_000)]
    answerer = ModelAnswerer("replay-x", recs)
    assert answerer.current is not None and answerer.current.beam_mass == 10.0  # before any is reached
    assert answerer.current.rig == "replay-x"
    seen = [(answerer.reached(r), answerer.current.beam_mass, answerer.t) for r in recs]
    assert seen == [(False, 10.0, 0.005), (True, 10.0, 0.005), (False, 10.0, 0.01), (True, 12.0, 0.01),
                    (False, 12.0, 0.015)]
    assert answerer.current.rig == "replay-x"


def test_a_refused_model_is_skipped_and_a_recording_without_one_has_none():
    keys = RigKeys("default")
    bad = Recorded(keys.sim_model, 1, 1, b"\xc1", "SimModel")
    answerer = ModelAnswerer("replay", [bad, _rec(keys.sim_state, state(1), 5)])
    assert answerer.current is None
    assert answerer.reached(bad)  # still not republished as a put
    assert answerer.current is None
