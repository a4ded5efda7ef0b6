"""A sweep's results by task: trials of different leaders or arms are grouped apart, each task
has its own Pareto front of effort against tracking and its own ranking of best trials.

The rows are made here, not simulated: a task whose leader pushes harder costs more under every
controller setting (the stiff arm's trials at about three times the relaxed one's force), so a
front or a ranking drawn across tasks would hold the cheap task's trials only.
"""

from __future__ import annotations

from typing import Any

from tools.sweep.results import best, by_task, front, task_names
from tools.sweep.spec import parse_spec

SPEC = parse_spec({"params": {"profile": ["paper", "hit"], "arm": ["relaxed", "stiff"], "k_xy": [30, 60, 90]}})


def trial(i: int, profile: str, arm: str, k_xy: float, rms: float, dev: float, status: str = "ok") -> dict[str, Any]:
    return {"trial": i, "status": status, "fell": status == "fell", "profile": profile, "arm": arm, "k_xy": k_xy,
            "leader_rms_N": rms, "reach_rms_dev_m": dev}


# (profile, arm) -> the three k_xy's (leader RMS [N], reach deviation RMS [m])
EFFORTS = {
    ("paper", "relaxed"): [(4.0, 0.030), (5.0, 0.020), (6.0, 0.025)],  # the last dominated by the second
    ("paper", "stiff"): [(12.0, 0.030), (15.0, 0.020), (18.0, 0.010)],  # all three on the front
    ("hit", "relaxed"): [(2.0, 0.010), (2.5, 0.012), (3.0, 0.015)],  # the first dominates the others
    ("hit", "stiff"): [(6.0, 0.020), (7.0, 0.010), (1.0, 0.005)],  # the cheapest fell
}


def rows() -> list[dict[str, Any]]:
    out = []
    for (profile, arm), points in EFFORTS.items():
        for k, (rms, dev) in zip((30, 60, 90), points, strict=True):
            status = "fell" if (profile, arm, k) == ("hit", "stiff", 90) else "ok"
            out.append(trial(len(out), profile, arm, k, rms, dev, status))
    return out


def test_the_task_is_the_listed_settings_outside_the_controller():
    assert task_names(SPEC) == ["profile", "arm"]
    drawn = parse_spec({"search": "random", "trials": 4,
                        "params": {"profile": ["paper", "hit"], "beam.mass": {"low": 2.0, "high": 6.0},
                                   "k_xy": {"low": 20, "high": 80}}})
    assert task_names(drawn) == ["profile"]  # a mass drawn from a range makes no task


def test_trials_are_grouped_by_task_in_the_order_of_their_first_trial():
    tasks = by_task(SPEC, rows())
    assert [t.settings for t in tasks] == [(("profile", p), ("arm", a)) for p, a in EFFORTS]
    assert all(len(t.rows) == 3 for t in tasks)
    assert tasks[0].label == "profile=paper, arm=relaxed"
    assert all({r["profile"] for r in t.rows} == {t.settings[0][1]} for t in tasks)
    (alone,) = by_task(parse_spec({"params": {"k_xy": [30, 60]}}), rows())
    assert alone.label == "all trials" and len(alone.rows) == len(rows())


def test_each_task_has_its_own_pareto_front_of_standing_trials():
    fronts = {t.settings: [r["k_xy"] for r in front(t.rows)] for t in by_task(SPEC, rows())}
    assert fronts == {
        (("profile", "paper"), ("arm", "relaxed")): [60, 30],
        (("profile", "paper"), ("arm", "stiff")): [90, 60, 30],
        (("profile", "hit"), ("arm", "relaxed")): [30],
        (("profile", "hit"), ("arm", "stiff")): [60, 30],  # not the fallen one, the cheapest of all
    }
    # across the tasks the relaxed `hit` would hide every trial of the stiff arm
    across = {(r["profile"], r["arm"]) for r in front(rows())}
    assert ("paper", "stiff") not in across


def test_the_best_trials_are_ranked_within_their_task():
    top = best(SPEC, rows() + [trial(12, "paper", "relaxed", 30, 0.0, 0.0, status="error")], n=2)
    ranked = {t.settings: [(r["rank"], r["k_xy"]) for r in task_rows] for t, task_rows in top}
    assert ranked == {
        (("profile", "paper"), ("arm", "relaxed")): [(1, 30), (2, 60)],
        (("profile", "paper"), ("arm", "stiff")): [(1, 30), (2, 60)],
        (("profile", "hit"), ("arm", "relaxed")): [(1, 30), (2, 60)],
        (("profile", "hit"), ("arm", "stiff")): [(1, 30), (2, 60)],  # the fallen trial is not ranked
    }
    highest = parse_spec({"params": {"profile": ["paper", "hit"], "arm": ["relaxed", "stiff"],
                                     "k_xy": [30, 60, 90]}, "maximize": True})
    assert [r["k_xy"] for _, task_rows in best(highest, rows(), n=1) for r in task_rows] == [90, 90, 90, 60]
