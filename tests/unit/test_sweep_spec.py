"""`cocarry sweep`'s SPEC: what it admits, what it refuses (naming the key and why), the trials
it stands for; and the ledger that resumes a sweep, read back after a kill cut its last row."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.profiles import ARM_PRESETS
from tools.sweep.runner import Ledger
from tools.sweep.spec import SpecError, Trial, load_spec, parse_spec, trial_cfg


def refused(data: dict) -> SpecError:
    with pytest.raises(SpecError) as info:
        parse_spec(data, "s.yaml")
    return info.value


@pytest.mark.parametrize(("data", "key", "words"), [
    ({"params": {"k_foo": [1]}}, "params.k_foo", "unknown parameter"),
    ({"params": {"settle_time": [1]}}, "params.settle_time", "ambiguous"),
    ({"params": {"k_xy": [40, "a"]}}, "params.k_xy[1]", "not a number"),
    ({"params": {"k_xy": [-1]}}, "params.k_xy[0]", "out of range"),
    ({"params": {"k_xy": {"low": 80, "high": 20, "num": 3}}}, "params.k_xy", "below high"),
    ({"params": {"k_xy": {"low": 20, "high": 80}}}, "params.k_xy.num", "needs `num`"),
    ({"params": {"k_xy": {"low": 0, "high": 80, "num": 2}}}, "params.k_xy.low", "out of range"),
    ({"params": {"k_xy": {"low": 20, "high": 80, "num": 2, "step": 1}}}, "params.k_xy.step", "unknown key"),
    ({"params": {"mode": {"low": 1, "high": 2, "num": 2}}}, "params.mode", "list of values"),
    ({"params": {"mode": ["flying"]}}, "params.mode[0]", "one of follower"),
    ({"params": {"k_xy": []}}, "params.k_xy", "empty"),
    ({"params": {"k_xy": 40}}, "params.k_xy", "a list of values"),
    ({"params": {"arm": ["stiff"], "leader.stiffness": [[500, 500, 500]]}}, "params.leader.stiffness", "arm"),
    ({"params": {"noise.seed": [1, 2]}}, "params.noise.seed", "seed"),
    ({"params": {"k_xy": [40], "admittance.k_xy": [30]}}, "params.admittance.k_xy", "same field"),
    ({"fixed": {"k_xy": 40}, "params": {"k_xy": [30]}}, "params.k_xy", "same field"),
    ({"fixed": {"profile": 3}, "params": {"k_xy": [30]}}, "fixed.profile", "not text"),
    ({"params": {"k_xy": [40]}, "bogus": 1}, "bogus", "unknown key"),
    ({"params": {"k_xy": [40]}, "search": "bayes"}, "search", "grid, random or optuna"),
    ({"params": {"k_xy": [40]}, "seed": -1}, "seed", "integer >= 0"),
    ({"params": {"k_xy": [40]}, "trials": 5}, "trials", "random or optuna search"),
    ({"search": "random", "params": {"k_xy": [40]}}, "trials", "integer >= 1"),
    ({"search": "random", "trials": 3, "params": {"k_xy": {"low": 20, "high": 80, "num": 3}}},
     "params.k_xy.num", "only a grid"),
    ({"params": {"k_xy": [40]}, "objective": "speed"}, "objective", "unknown metric"),
    ({"search": "optuna", "params": {"k_xy": [40]}}, "trials", "integer >= 1"),
    ({"search": "optuna", "trials": 3, "repeats": 2, "params": {"k_xy": [40]}}, "repeats", "optuna search"),
    ({"search": "optuna", "trials": 3, "params": {"k_xy": {"low": 20, "high": 80, "num": 3}}},
     "params.k_xy.num", "optuna search draws"),
    ({"search": "optuna", "trials": 3, "fixed": {"k_xy": 40}}, "params", "needs params"),
    ({"search": "optuna", "trials": 3, "params": {"leader.stiffness": [[300, 300, 300]]}},
     "params.leader.stiffness[0]", "not a list"),
    ({"search": "optuna", "trials": 3, "params": {"k_xy": [30, 60], "beam.mass": {"low": 2, "high": 6}},
      "baseline": {"mode": "passive"}}, "params.beam.mass", "a list of values"),
    ({"search": "optuna", "trials": 3, "params": {"k_xy": [30, 60]}, "objective": "effort_ratio_to_passive"},
     "objective", "baseline: {mode: passive}"),
    ({}, "params", "nothing to sweep"),
])
def test_a_bad_spec_is_refused_naming_the_key_and_why(data, key, words):
    err = refused(data)
    assert err.key == key
    assert words in str(err)


def test_a_grid_is_every_combination_each_with_its_own_seed():
    spec = parse_spec({"seed": 7, "repeats": 2, "fixed": {"profile": "hit"},
                       "params": {"mode": ["follower", "passive"], "k_xy": {"low": 20, "high": 80, "num": 3}}})
    trials = spec.trials()
    assert len(trials) == 2 * 3 * 2
    assert [t.seed for t in trials] == [7 + i for i in range(12)]
    combos = {(t.settings["mode"], t.settings["k_xy"]) for t in trials}
    assert combos == {(m, k) for m in ("follower", "passive") for k in (20.0, 50.0, 80.0)}
    assert all(t.settings["profile"] == "hit" for t in trials)
    assert len({t.key() for t in trials}) == len(trials)


def test_a_random_search_draws_within_its_ranges_and_the_same_spec_draws_the_same():
    data = {"search": "random", "trials": 50, "seed": 3,
            "params": {"k_xy": {"low": 20, "high": 80, "log": True}, "walk.planned_steps": {"low": 3, "high": 8},
                       "arm": list(ARM_PRESETS)}}
    a, b = parse_spec(data).trials(), parse_spec(data).trials()
    assert a == b
    assert all(20 <= t.settings["k_xy"] <= 80 for t in a)
    assert all(isinstance(t.settings["walk.planned_steps"], int) and 3 <= t.settings["walk.planned_steps"] <= 8
               for t in a)
    assert {t.settings["arm"] for t in a} == set(ARM_PRESETS)


def test_a_trial_gets_its_settings_its_arm_preset_and_its_seed():
    spec = parse_spec({"seed": 11, "params": {"T": [1.5], "arm": ["stiff"], "beam.mass": [3.0],
                                              "walk.k_c": [0.5], "lead.speed": [0.2]}})
    (trial,) = spec.trials()
    cfg = trial_cfg(trial)
    assert cfg.control.controller.follower.T == 1.5
    assert cfg.control.walk.k_c == 0.5
    assert cfg.sim.beam.mass == 3.0
    assert cfg.sim.leader.stiffness == (ARM_PRESETS["stiff"].stiffness,) * 3
    assert cfg.sim.leader.damping == (ARM_PRESETS["stiff"].damping,) * 3
    assert cfg.sim.noise.seed == 11
    assert cfg.task.lead.speed == 0.2


def test_settings_that_do_not_compose_fail_the_trial_not_the_spec():
    (trial,) = parse_spec({"params": {"dt_physics": [0.003]}}).trials()  # 5 ms is no multiple of 3 ms
    with pytest.raises(ValueError, match="dt_control"):
        trial_cfg(trial)


def test_load_spec_names_the_file(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("params:\n  k_xy: [40, oops]\n")
    with pytest.raises(SpecError, match=r"bad\.yaml: params\.k_xy\[1\]: .*not a number"):
        load_spec(bad)
    bad.write_text("params: [\n")
    with pytest.raises(ValueError, match="not YAML"):
        load_spec(bad)


@settings(deadline=None)  # each draw builds the trial's cfgs: slow on a loaded machine, never timed
@given(st.dictionaries(st.text(max_size=12), st.one_of(st.none(), st.integers(), st.text(max_size=8),
                                                         st.lists(st.integers(), max_size=3)), max_size=4))
def test_any_params_mapping_is_either_a_spec_or_a_spec_error(params):
    try:
        parse_spec({"params": params})
    except SpecError as e:
        assert str(e).startswith(e.key)


def test_the_ledger_drops_a_row_cut_short_by_a_kill_and_appends_after_it(tmp_path: Path):
    path = tmp_path / "trials.jsonl"
    path.write_text(json.dumps({"key": "a", "status": "ok"}) + "\n" + '{"key": "b", "sta')
    ledger = Ledger(path)
    assert set(ledger.rows) == {"a"}
    ledger.append({"key": "c", "status": "fell"})
    assert set(Ledger(path).rows) == {"a", "c"}


def test_a_baseline_runs_once_per_task_and_simulator_combination_with_its_controller_settings():
    spec = parse_spec({"fixed": {"mode": "follower", "lead.short": True},
                       "params": {"T": [0.5, 1.0], "profile": ["paper", "hit"], "arm": ["relaxed", "stiff"]},
                       "baseline": {"mode": "passive"}})
    trials = spec.trials()
    base, main = trials[:4], trials[4:]
    assert all(t.settings["mode"] == "follower" for t in main)
    assert len(base) == 4 and all(t.settings["mode"] == "passive" and "T" not in t.settings for t in base)
    assert {(t.settings["profile"], t.settings["arm"]) for t in base} == {
        (p, a) for p in ("paper", "hit") for a in ("relaxed", "stiff")}
    assert all(t.settings["lead.short"] for t in base)
    assert [t.id for t in trials] == list(range(12)) and len({t.seed for t in trials}) == 12


def test_a_baseline_sets_controller_settings_only():
    err = refused({"params": {"k_xy": [40, 60]}, "baseline": {"arm": "stiff"}})
    assert err.key == "baseline.arm" and "controller settings only" in str(err)


def test_the_example_spec_tunes_the_follower_against_the_passive_one():
    spec = load_spec(Path(__file__).resolve().parents[2] / "examples" / "sweep_effort.yaml")
    trials = spec.trials()
    passive = [t for t in trials if t.settings["mode"] == "passive"]
    assert {t.settings["arm"] for t in trials} == set(ARM_PRESETS)
    assert {t.settings["profile"] for t in trials} == {"paper", "trapezoid", "minjerk", "hit"}
    assert len(passive) == 4 * len(ARM_PRESETS)
    assert spec.objective == "effort_ratio_to_passive"


def test_the_circle_spec_walks_nine_paces_of_the_2_m_circle_with_a_rest_after_it():
    spec = load_spec(Path(__file__).resolve().parents[2] / "examples" / "sweep_circle.yaml")
    trials = spec.trials()
    assert [t.settings["lead.speed"] for t in trials] == pytest.approx([0.11 + 0.01 * i for i in range(9)])
    assert all(t.settings["profile"] == "circle" and t.settings["mode"] == "follower" for t in trials)
    assert all(t.settings["lead.hold_end"] == 19.0 for t in trials)


def test_the_brisk_spec_runs_45_reversals_under_both_followers():
    spec = load_spec(Path(__file__).resolve().parents[2] / "examples" / "sweep_brisk.yaml")
    trials = spec.trials()
    tasks = {(t.settings["lead.speed"], t.settings["lead.distance"], t.settings["lead.hold_start"]) for t in trials}
    assert len(tasks) == 45 and len(trials) == 90
    assert sorted(t.settings["mode"] for t in trials) == ["follower"] * 45 + ["passive"] * 45
    assert all(t.settings["profile"] == "paper" for t in trials)


def test_an_optuna_search_runs_its_baseline_for_every_task_before_the_trials_it_asks_for():
    spec = parse_spec({"search": "optuna", "trials": 20, "seed": 2, "fixed": {"mode": "follower"},
                       "params": {"k_xy": {"low": 20, "high": 80}, "profile": ["paper", "hit"],
                                  "arm": ["relaxed", "stiff"]},
                       "baseline": {"mode": "passive"}, "objective": "effort_ratio_to_passive"})
    trials = spec.trials()
    assert [t.id for t in trials] == [0, 1, 2, 3] and spec.n_total == 24
    assert all(t.settings["mode"] == "passive" and "k_xy" not in t.settings for t in trials)
    assert {(t.settings["profile"], t.settings["arm"]) for t in trials} == {
        (p, a) for p in ("paper", "hit") for a in ("relaxed", "stiff")}


def test_a_ledger_row_is_of_an_optuna_trial_when_the_study_could_have_asked_for_it():
    spec = parse_spec({"search": "optuna", "trials": 5, "seed": 3, "fixed": {"profile": "hit"},
                       "params": {"k_xy": {"low": 20, "high": 80, "log": True}, "T": [0.5, 1.0]}})
    trial = Trial(2, 5, (("profile", "hit"), ("k_xy", 33.3), ("T", 1.0)))
    r = {"trial": 2, "seed": 5, "key": trial.key(), "status": "ok", "profile": "hit", "k_xy": 33.3, "T": 1.0}
    assert spec.asked_trial(r) == trial
    assert spec.asked_trial(json.loads(json.dumps(r))) == trial  # as the ledger gives it back
    for change in ({"k_xy": 90.0}, {"T": 2.0}, {"seed": 6}, {"key": "0" * 16}, {"T": 1}):
        assert spec.asked_trial({**r, **change}) is None
    assert parse_spec({"params": {"k_xy": [33.3]}, "fixed": {"profile": "hit"}}).asked_trial(r) is None


def test_the_optuna_example_tunes_the_followers_gains_against_one_passive_trial():
    spec = load_spec(Path(__file__).resolve().parents[2] / "examples" / "sweep_optuna.yaml")
    (baseline,) = spec.trials()
    assert baseline.settings["mode"] == "passive"
    assert spec.search == "optuna" and spec.n_total == 1 + spec.n_trials
    assert [n for n, _ in spec.params] == ["k_xy", "b_xy", "T"]
    assert spec.objective == "effort_ratio_to_passive"
