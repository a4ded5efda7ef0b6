"""What `cocarry up` would start: each child's command line from the flags (nothing is started)."""

from __future__ import annotations

import argparse

from services import launcher


def plan(*argv: str) -> dict[str, list[str]]:
    parser = argparse.ArgumentParser()
    launcher.add_args(parser)
    return {c.name: c.argv for c in launcher.plan_children(parser.parse_args(list(argv)))}


def test_the_default_starts_router_sim_controller_and_ui_as_peers_of_one_rig():
    children = plan()
    assert list(children) == ["router", "sim", "controller", "ui"]
    for name in ("sim", "controller", "ui"):
        argv = children[name]
        assert argv[argv.index("--rig") + 1] == "default"
        assert argv[argv.index("--mode") + 1] == "peer"
    assert "--lockstep" not in children["sim"]


def test_each_service_gets_its_own_extra_arguments_and_only_those():
    children = plan("--lockstep", "--sim-arg=--leader-stiffness=200", "--controller-arg=--control-mode=passive",
                    "--ui-arg=--stats-file=ui.json")
    assert children["sim"][-2:] == ["--lockstep", "--leader-stiffness=200"]
    assert children["controller"][-1] == "--control-mode=passive"
    assert children["ui"][-1] == "--stats-file=ui.json"
    assert "--stats-file=ui.json" not in children["sim"] + children["controller"]


def test_headless_and_no_router_leave_those_children_out():
    assert list(plan("--headless", "--no-router")) == ["sim", "controller"]
