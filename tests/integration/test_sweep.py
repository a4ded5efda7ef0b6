"""`cocarry sweep` on a 2 x 2 grid of short trials (the follower and the passive one under a 3 cm
and a 6 cm push, 1.8 s each): it writes its table, an interrupted sweep resumes without running
its finished trials again, a trial that raises is a row with its reason, the process pool and
`--ray local` give the inline run's table (the trials are deterministic), and `--replay` records
a trial whose recording's report gives its row. An optuna search of 4 such trials asks inside its
params, gives the same table for the same seed, resumed or not, and on the pool's batches (its
first trials are TPE's random start, which does not depend on the batches).

The bound on the leader's force: the leader's hand pulls the handle through its arm, F = K dx +
D dv (`LeaderArmCfg`); a push of height A in a sin² pulse of duration T_p moves the hand at most
A·π/T_p, so, the handle moving the same way, |F| <= K·A + D·A·π/T_p; and a higher push of the
same duration stretches the arm more, so it costs the leader more.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from services.cli import run_command
from tools import report as rp
from tools.profiles import ARM_PRESETS
from tools.sweep import results, runner
from tools.sweep.runner import LEDGER, Ledger, run_sweep
from tools.sweep.spec import METRICS, parse_spec
from tools.sweep.trial import TIMING, metrics_of

HOLD_START, PUSH_T, HOLD_END = 0.5, 0.3, 1.0  # [s]
PUSHES = (0.03, 0.06)  # [m]
SPEC_DATA = {
    "name": "grid", "seed": 5,
    "fixed": {"profile": "hit", "lead.hold_start": HOLD_START, "lead.push_time": PUSH_T, "lead.hold_end": HOLD_END},
    "params": {"mode": ["follower", "passive"], "lead.distance": list(PUSHES)},
}
SPEC = parse_spec(SPEC_DATA)
DURATION = HOLD_START + PUSH_T + HOLD_END
DT = 0.005  # [s] a control tick


def deterministic(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def interrupted_then_resumed(spec, out: Path) -> dict:
    """`spec` swept in this process into `out`, interrupted (Ctrl-C) as its third trial starts,
    then resumed; the first outcome, the ledger's rows before the resume, the resumed outcome."""
    calls = []
    real_row = runner.row

    def interrupted_at_the_third(trial, record=None):
        calls.append(trial.id)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_row(trial, record)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner, "row", interrupted_at_the_third)
        first = run_sweep(spec, out, workers=1, progress=False)
    before = dict(Ledger(out / LEDGER).rows)
    resumed = run_sweep(spec, out, workers=1, progress=False)
    results.write_all(spec, resumed.rows, out)
    return {"out": out, "first": first, "before": before, "resumed": resumed}


@pytest.fixture(scope="module")
def inline(tmp_path_factory) -> dict:
    """The grid in this process, interrupted (Ctrl-C) as its third trial starts, then resumed."""
    return interrupted_then_resumed(SPEC, tmp_path_factory.mktemp("inline"))


def test_the_grid_writes_its_table_with_every_parameter_and_metric(inline):
    out = inline["out"]
    table = results.read_table(out / results.RESULTS)
    assert [r["trial"] for r in table] == [0, 1, 2, 3]
    assert {(r["mode"], r["lead.distance"]) for r in table} == {(m, a) for m in ("follower", "passive")
                                                                for a in PUSHES}
    for column in ("profile", "lead.hold_start", "seed", "status", "reason", *METRICS, "effort_ratio_to_passive"):
        assert column in table[0]
    assert all(r["status"] == "ok" and not r["fell"] for r in table)
    assert all(r["sim_s"] == pytest.approx(DURATION, abs=DT) for r in table)
    K, D = ARM_PRESETS["normal"].stiffness, ARM_PRESETS["normal"].damping
    for r in table:
        A = r["lead.distance"]
        assert 0 < r["leader_rms_N"] <= r["leader_peak_N"] <= K * A + D * A * math.pi / PUSH_T
    for mode in ("follower", "passive"):
        low, high = (next(r for r in table if r["mode"] == mode and r["lead.distance"] == a) for a in PUSHES)
        assert high["leader_peak_N"] > low["leader_peak_N"]
    # the passive trials are their own baseline
    assert all(r["effort_ratio_to_passive"] == pytest.approx(1.0) for r in table if r["mode"] == "passive")
    for name in ("tradeoff.png", "params.png", results.BEST):
        assert (out / name).stat().st_size > 0


def test_an_interrupted_sweep_resumes_without_running_its_finished_trials_again(inline):
    first, before, resumed = inline["first"], inline["before"], inline["resumed"]
    assert first.interrupted and first.ran == 2
    assert len(before) == 2
    assert (resumed.ran, resumed.skipped, resumed.interrupted) == (2, 2, False)
    after = Ledger(inline["out"] / LEDGER).rows
    for key, row in before.items():
        assert after[key] == row  # the same row, wall time included: not run again
    assert len((inline["out"] / LEDGER).read_text().splitlines()) == 4


def test_a_ctrl_c_between_the_ledgers_write_and_its_memory_keeps_the_row(tmp_path: Path, monkeypatch):
    # The row is on disk when Ctrl-C lands, before the ledger holds it in memory: the outcome
    # (and so the table) has it, as a resumed sweep would (CI once wrote a table one row short).
    real_append = Ledger.append

    def cut_after_the_write(self, r):
        with open(self.path, "a") as f:
            f.write(__import__("json").dumps(r) + "\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(Ledger, "append", cut_after_the_write)
    out = tmp_path / "out"
    first = run_sweep(SPEC, out, workers=1, progress=False)
    monkeypatch.setattr(Ledger, "append", real_append)
    assert first.interrupted
    assert len(first.rows) == 1 and list(Ledger(out / LEDGER).rows) == [first.rows[0]["key"]]


def test_a_trial_that_raises_is_a_row_with_its_reason(tmp_path: Path):
    spec = parse_spec({"fixed": {"lead.distance": 0.05},  # too short for the paper's task at 0.15 m/s
                       "params": {"profile": ["paper", f"csv:{tmp_path / 'missing.csv'}"]}})
    outcome = run_sweep(spec, tmp_path / "out", workers=1, progress=False)
    results.write_all(spec, outcome.rows, tmp_path / "out")
    paper, csv = results.read_table(tmp_path / "out" / results.RESULTS)
    assert paper["status"] == csv["status"] == "error"
    assert "ValueError" in paper["reason"] and "too short" in paper["reason"]
    assert "missing.csv" in csv["reason"]
    assert paper["leader_rms_N"] is None


def test_the_pool_and_ray_give_the_inline_table(inline, tmp_path: Path):
    expected = deterministic(inline["resumed"].rows)
    pool = run_sweep(SPEC, tmp_path / "pool", workers=2, progress=False)
    assert deterministic(pool.rows) == expected
    ray = run_sweep(SPEC, tmp_path / "ray", workers=2, ray_address="local", progress=False)
    assert deterministic(ray.rows) == expected


def test_replay_records_the_trial_and_its_report_gives_its_row(inline, capsys):
    out = inline["out"]
    assert run_command(["sweep", "--replay", "1", "--out", str(out)]) == 0
    assert "gives trial 1's row" in capsys.readouterr().out
    row = next(r for r in inline["resumed"].rows if r["trial"] == 1)
    recorded = metrics_of(rp.analyse(rp.load_run(out / "replay" / "trial-1.mcap")))
    assert recorded == {k: row[k] for k in recorded}


def test_a_bad_spec_is_refused_by_the_command_naming_the_key(tmp_path: Path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("params:\n  k_xy: {low: 80, high: 20, num: 3}\n")
    assert run_command(["sweep", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "params.k_xy: low (80) must be below high (20)" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


OPTUNA = parse_spec({
    "name": "tpe", "search": "optuna", "trials": 4, "seed": 9,
    "fixed": {"profile": "hit", "lead.hold_start": HOLD_START, "lead.push_time": PUSH_T, "lead.hold_end": HOLD_END,
              "lead.distance": PUSHES[1]},
    "params": {"k_xy": {"low": 20.0, "high": 120.0, "log": True}, "mode": ["follower", "passive"]},
})


@pytest.fixture(scope="module")
def optuna(tmp_path_factory) -> dict:
    """The optuna search in this process: once through, and once interrupted (Ctrl-C) as its third
    trial starts, then resumed."""
    whole = run_sweep(OPTUNA, tmp_path_factory.mktemp("optuna-whole"), workers=1, progress=False)
    return {"whole": whole, **interrupted_then_resumed(OPTUNA, tmp_path_factory.mktemp("optuna"))}


def test_an_optuna_search_asks_inside_its_params_and_writes_its_table(optuna):
    table = results.read_table(optuna["out"] / results.RESULTS)
    assert [r["trial"] for r in table] == [0, 1, 2, 3]
    assert [r["seed"] for r in table] == [9, 10, 11, 12]
    assert all(r["status"] == "ok" and 20.0 <= r["k_xy"] <= 120.0 and r["mode"] in ("follower", "passive")
               for r in table)
    assert len({r["k_xy"] for r in table}) == 4
    assert all(r["profile"] == "hit" and r["sim_s"] == pytest.approx(DURATION, abs=DT) for r in table)
    assert (optuna["out"] / results.BEST).stat().st_size > 0


def test_an_optuna_search_is_reproducible_and_resumes_without_running_its_finished_trials(optuna):
    first, before, resumed = optuna["first"], optuna["before"], optuna["resumed"]
    assert first.interrupted and first.ran == 2 and len(before) == 2
    assert (resumed.ran, resumed.skipped, resumed.total, resumed.interrupted) == (2, 2, 4, False)
    after = Ledger(optuna["out"] / LEDGER).rows
    for key, row in before.items():
        assert after[key] == row  # told to the study again, not run again
    assert deterministic(resumed.rows) == deterministic(optuna["whole"].rows)


def test_an_optuna_search_on_the_pool_asks_the_same_first_trials_and_resumes_with_nothing_to_do(optuna, tmp_path):
    pool = run_sweep(OPTUNA, tmp_path, workers=2, progress=False)
    assert deterministic(pool.rows) == deterministic(optuna["whole"].rows)
    again = run_sweep(OPTUNA, tmp_path, workers=2, progress=False)
    assert (again.ran, again.skipped) == (0, 4)
    assert deterministic(again.rows) == deterministic(pool.rows)


def test_replay_records_a_trial_the_study_asked_for(optuna, capsys):
    assert run_command(["sweep", "--replay", "2", "--out", str(optuna["out"])]) == 0
    assert "gives trial 2's row" in capsys.readouterr().out
    assert run_command(["sweep", "--replay", "7", "--out", str(optuna["out"])]) == 2
    assert "the sweep has trials 0 to 3" in capsys.readouterr().err


def test_a_planar_trials_effort_is_the_leaders_force_on_the_ground_plane():
    # A short sideways step (0.1 m to the left): the leader pulls along y, so its effort along x
    # alone would read near zero; the row gives |F| on the plane, as `cocarry experiment` does.
    from tools.sweep.spec import Trial
    from tools.sweep.trial import row, simulate

    trial = Trial(0, 0, (("task.profile", "sideways"), ("task.lead.distance", 0.1),
                         ("task.lead.hold_start", 0.5), ("task.lead.hold_end", 0.5)))
    got = row(trial)
    assert got["status"] == "ok", got["reason"]
    m = rp.analyse(simulate(trial)[0])
    assert m["planar"]
    assert got["leader_rms_N"] == m["leader_force_plane"]["motion"]["rms"]
    assert got["leader_rms_N"] > m["leader_force_x"]["motion"]["rms"]
