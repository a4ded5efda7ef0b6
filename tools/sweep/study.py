"""The study of a `search: optuna` SPEC: optuna's TPE sampler asked for trials in batches, each
told its row's objective when its batch is done.

A param is one of the study's distributions: a range `{low, high[, log]}` a float between low
and high (an integer for an integer setting), log-uniform with `log`; a list a categorical choice
among its values. The study's direction is the SPEC's: it minimises the objective, or maximises
it with `maximize: true`.

Trial i (the ids go on after the baseline's) is asked with the sampler seeded `seed + i`, as its
simulator is: the same SPEC asked in the same batches gives the same trials, and its first 10
(TPE's random start, which depends on no other trial) the same in any batches. A batch's trials are
asked before any of them is told (the sampler holds the ones running as if they scored the worst
so far, optuna's constant liar, so a batch spreads out), then told in id order. A sweep resumed
from its ledger tells the study its finished trials again, in id order, and asks for the next
ones from there (stopped between two batches, as the sweep that was not stopped would have).

The objective told is the row's value of the SPEC's `objective` metric, `effort_ratio_to_passive`
against the baseline trials of the trial's task; a trial that fell or failed counts as the worst
(+inf minimising, -inf maximising); one whose objective has no value (the delay of a leader's
move back in a profile without one) is told as failed, which the sampler leaves out.
"""

from __future__ import annotations

import math
from typing import Any

from tools.sweep.results import with_passive_ratio
from tools.sweep.spec import DERIVED, Grid, SweepSpec, Trial


class Study:
    """An in-memory optuna study over a SPEC's params (optuna is imported here only, by the sweep's
    own process: its workers never load it)."""

    def __init__(self, spec: SweepSpec, baseline_rows: list[dict[str, Any]]) -> None:
        import optuna
        from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self._optuna = optuna
        self.spec = spec
        self.baseline_rows = baseline_rows  # what `effort_ratio_to_passive` compares with
        self.distributions: dict[str, Any] = {}
        for name, d in spec.params:
            if isinstance(d, Grid):
                self.distributions[name] = CategoricalDistribution(d.values)
            elif d.integer:
                self.distributions[name] = IntDistribution(round(d.low), round(d.high), log=d.log)
            else:
                self.distributions[name] = FloatDistribution(d.low, d.high, log=d.log)
        self.study = optuna.create_study(direction="maximize" if spec.maximize else "minimize",
                                         sampler=self._sampler(0))
        self._asked: dict[int, Any] = {}  # trial id -> optuna's trial, asked and not yet told

    def _sampler(self, trial_id: int) -> Any:
        return self._optuna.samplers.TPESampler(seed=self.spec.seed + trial_id, constant_liar=True)

    @property
    def worst(self) -> float:
        return -math.inf if self.spec.maximize else math.inf

    def objective(self, row: dict[str, Any]) -> float | None:
        """What the study is told of a row: its objective, the worst for a trial that fell or
        failed, None when it has no value."""
        if row["status"] != "ok":
            return self.worst
        if self.spec.objective in DERIVED:
            row = with_passive_ratio(self.spec, [*self.baseline_rows, row])[-1]
        value = row.get(self.spec.objective)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            return None
        return float(value)

    def ask(self, ids: list[int]) -> list[Trial]:
        """The trials with these ids, each asked with its own seed, none told yet."""
        trials = []
        for i in ids:
            self.study.sampler = self._sampler(i)
            asked = self.study.ask(self.distributions)
            self._asked[i] = asked
            params = tuple((name, asked.params[name]) for name, _ in self.spec.params)
            trials.append(Trial(i, self.spec.seed + i, self.spec.fixed + params))
        return trials

    def tell(self, trial: Trial, row: dict[str, Any]) -> None:
        """Tell the study an asked trial's row."""
        value = self.objective(row)
        asked = self._asked.pop(trial.id)
        if value is None:
            self.study.tell(asked, state=self._optuna.trial.TrialState.FAIL)
        else:
            self.study.tell(asked, value)

    def tell_finished(self, trial: Trial, row: dict[str, Any]) -> None:
        """Tell the study a trial that an earlier run of the sweep asked for and finished."""
        value = self.objective(row)
        settings = trial.settings
        params = {name: settings[name] for name, _ in self.spec.params}
        state = self._optuna.trial.TrialState
        self.study.add_trial(self._optuna.trial.create_trial(
            params=params, distributions=self.distributions, value=value,
            state=state.FAIL if value is None else state.COMPLETE))
