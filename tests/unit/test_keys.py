"""A protocol key splits into its rig and its suffix one way, wherever it is read."""

from __future__ import annotations

import pytest

from protocol.keys import RigKeys, service_of, split_key


@pytest.mark.parametrize(("key", "parts"), [
    ("cocarry/default/sim/state", ("default", "sim/state")),
    ("cocarry/rig-2/errors/sim", ("rig-2", "errors/sim")),
    ("cocarry/default", None),
    ("cocarry//sim/state", None),
    ("other/default/sim/state", None),
    ("sim/state", None),
])
def test_split_key(key: str, parts: tuple[str, str] | None) -> None:
    assert split_key(key) == parts


def test_suffix_of_keeps_a_key_of_another_rig_whole() -> None:
    keys = RigKeys("a")
    assert keys.suffix_of(keys.sim_state) == "sim/state"
    assert keys.suffix_of(RigKeys("b").sim_state) == "cocarry/b/sim/state"


def test_service_of_names_the_service_of_alive_and_errors_keys_only() -> None:
    assert service_of("cocarry/default/alive/sim") == "sim"
    assert service_of("cocarry/lab-2/errors/controller") == "controller"
    assert service_of("cocarry/default/sim/state") is None
    assert service_of("cocarry/default/alive/") is None
    assert service_of("other/default/alive/sim") is None
