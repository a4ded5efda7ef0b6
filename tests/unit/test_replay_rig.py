"""`tools.record.replay_rig`: the rig a replay publishes onto, with and without the `replay` role."""

from __future__ import annotations

import pytest

from tools.record import replay_rig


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
