"""The optuna study of a `search: optuna` SPEC, told made-up rows (no simulation): its params'
distributions, what it is told of a trial that fell, failed or has no objective, and a study
resumed from finished trials asking for what the uninterrupted one asks for.

The made-up objective is the distance of log k_xy from log 50 (and 0.5 more for T = 0.5): its
best is k_xy = 50, T = 1, and TPE, once past its random start, asks nearer to it.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

from tools.sweep.spec import Trial, parse_spec
from tools.sweep.study import Study

STARTUP = 10  # optuna's TPE draws its first trials at random
PARAMS = {"k_xy": {"low": 10, "high": 250, "log": True}, "T": [0.5, 1.0]}


def spec(**extra: Any):
    return parse_spec({"search": "optuna", "trials": 30, "seed": 4, "params": PARAMS, **extra})


def made_up_row(t: Trial, maximize: bool = False) -> dict[str, Any]:
    cost = abs(math.log(t.settings["k_xy"] / 50.0)) + (0.5 if t.settings["T"] == 0.5 else 0.0)
    return {"trial": t.id, "status": "ok", "leader_rms_N": -cost if maximize else cost}


def run(study: Study, ids: range, maximize: bool = False) -> list[Trial]:
    trials = []
    for i in ids:
        (t,) = study.ask([i])
        study.tell(t, made_up_row(t, maximize))
        trials.append(t)
    return trials


def test_a_range_is_a_float_or_an_integer_and_a_list_a_choice():
    s = Study(parse_spec({"search": "optuna", "trials": 3,
                          "params": {**PARAMS, "walk.planned_steps": {"low": 3, "high": 8}}}), [])
    assert s.distributions == {"k_xy": FloatDistribution(10.0, 250.0, log=True),
                               "T": CategoricalDistribution((0.5, 1.0)),
                               "walk.planned_steps": IntDistribution(3, 8)}


def test_a_trial_that_fell_or_failed_counts_as_the_worst_and_one_without_a_value_is_not_counted():
    s = Study(spec(), [])
    assert s.objective({"status": "ok", "leader_rms_N": 4.5}) == 4.5
    assert s.objective({"status": "fell", "leader_rms_N": 0.1}) == math.inf
    assert s.objective({"status": "error", "leader_rms_N": None}) == math.inf
    assert s.objective({"status": "ok", "leader_rms_N": None}) is None
    assert Study(spec(maximize=True), []).objective({"status": "fell", "leader_rms_N": 9.0}) == -math.inf


def test_the_effort_ratio_is_measured_against_the_baseline_of_the_trials_task():
    s = spec(params={**PARAMS, "arm": ["relaxed", "stiff"]}, fixed={"mode": "follower"},
             baseline={"mode": "passive"}, objective="effort_ratio_to_passive")
    base = [{"trial": t.id, "status": "ok", **t.settings, "leader_rms_N": 10.0 if t.settings["arm"] == "relaxed"
             else 20.0} for t in s.trials()]
    study = Study(s, base)
    trial = {"status": "ok", "mode": "follower", "arm": "stiff", "k_xy": 40.0, "T": 1.0, "leader_rms_N": 5.0}
    assert study.objective(trial) == pytest.approx(0.25)


def test_the_same_seed_asks_the_same_trials_and_trials_are_asked_inside_the_params():
    a, b = run(Study(spec(), []), range(30)), run(Study(spec(), []), range(30))
    assert a == b
    assert all(10 <= t.settings["k_xy"] <= 250 and t.settings["T"] in (0.5, 1.0) for t in a)
    assert [t.seed for t in a] == [4 + i for i in range(30)]
    assert run(Study(spec(seed=5), []), range(30)) != a


def test_a_study_told_the_finished_trials_again_asks_what_the_uninterrupted_one_asks():
    uninterrupted = run(Study(spec(), []), range(30))
    resumed = Study(spec(), [])
    for t in uninterrupted[:STARTUP + 5]:  # past the random start: TPE's asks depend on what it was told
        resumed.tell_finished(t, made_up_row(t))
    assert run(resumed, range(STARTUP + 5, 30)) == uninterrupted[STARTUP + 5:]


@pytest.mark.parametrize("maximize", [False, True])
def test_past_its_random_start_the_study_asks_nearer_the_best(maximize):
    trials = run(Study(spec(maximize=maximize), []), range(30), maximize)

    def mean_cost(ts: list[Trial]) -> float:
        return sum(abs(made_up_row(t)["leader_rms_N"]) for t in ts) / len(ts)

    assert mean_cost(trials[-10:]) < 0.5 * mean_cost(trials[:STARTUP])
