"""A sweep's SPEC file, read and validated, and the trials it stands for.

A trial's settings are the one configuration system's (`cfg`): `TrialCfg` nests the controller's
`CarryCfg` (gains, FSM, walking, the mode), the simulator's `SimCfg` (the leader's arm, sensor
noise, the beam, ...) and the task (`TaskCfg`: the leader's profile and its options, the arm
preset). A parameter is named as `cocarry controller --set` names one: by any dotted tail that
no other field ends with (``k_xy``, ``follower.T``, ``walk.k_c``, ``leader.stiffness``,
``lead.speed``, ``profile``, ``arm``, ``mode``), ``T`` for the follower's T.

The SPEC (YAML)::

    name: effort            # what the sweep is called (the output directory's default name)
    search: grid            # grid: every combination; random: `trials` draws; optuna: a TPE study
    seed: 0                 # trial i's seed is seed + i: the simulator's sensor noise
    repeats: 1              # grid: each combination this many times, each with its own seed
    trials: 20              # random: how many draws; optuna: how many trials the study asks for
    fixed: {lead.short: true}          # the same in every trial
    params:                             # what varies
      mode: [follower, passive]         # a list: these values (optuna: a categorical choice)
      k_xy: {low: 20, high: 80, num: 3} # grid: num values from low to high (log: true for a log grid)
      b_xy: {low: 50, high: 150}        # random: uniform between low and high (log: true: log-uniform);
                                        # optuna: a float (an integer for an integer setting) there
    baseline: {mode: passive}           # first, one trial per task and simulator combination of
                                        # params, with these controller settings instead
    objective: leader_rms_N # the metric the best trials minimise (`maximize: true` to maximise),
                            # the one an optuna study minimises (maximises)

`search: optuna` (`tools.sweep.study`) asks optuna's TPE sampler, seeded from `seed`, for
`trials` settings of `params` in batches of the worker count, each trial told its row's
`objective`; a trial that fell or failed counts as the worst. Its list values are numbers, text
or true/false; with a `baseline`, the task and simulator settings are lists (the baseline runs
every combination of them before the study asks for its first trial), and the objective
`effort_ratio_to_passive` needs `baseline: {mode: passive}`.

Every value is checked against its field's type and range when the SPEC is read; a combination
that a constraint between fields refuses (dt_control not a multiple of dt_physics, a profile too
short for its speed) is a trial that fails with that reason.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cfg import CfgError, Spec, apply, check, choice, num, read, text
from cfg import resolve as cfg_resolve
from control.carry import ALIASES as CARRY_ALIASES
from control.carry import CarryCfg
from sim.config import SimCfg
from tools.profiles import ARM_PRESETS, ProfileOpts


@dataclass(frozen=True)
class TaskCfg:
    """What the leader does in a trial."""

    profile: str = text("paper")  # a scripted leader of `tools.profiles` (paper, trapezoid, minjerk, hit, csv:FILE)
    arm: str = choice("normal", tuple(ARM_PRESETS))  # the leader's arm preset (sets leader.stiffness, .damping)
    until: float | None = num(None, gt=0.0, le=3600.0, unit="s")  # end the trial here (None: the profile's end)
    lead: ProfileOpts = field(default_factory=ProfileOpts)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class TrialCfg:
    """Every setting of one trial: the task, the controller's and the simulator's."""

    task: TaskCfg = field(default_factory=TaskCfg)
    control: CarryCfg = field(default_factory=CarryCfg)
    sim: SimCfg = field(default_factory=SimCfg)

    def __post_init__(self) -> None:
        check(self)


ALIASES = dict(CARRY_ALIASES)  # T: the follower's
SEED_PATH = "sim.noise.seed"  # set from the trial's seed, never a parameter
_ARM_PATHS = ("sim.leader.stiffness", "sim.leader.damping")
SEARCHES = ("grid", "random", "optuna")
_TOP_KEYS = {"name", "search", "seed", "repeats", "trials", "fixed", "params", "baseline", "objective", "maximize"}
OBJECTIVE_DEFAULT = "leader_rms_N"
# Derived from the whole table (`tools.sweep.results`): the trial's leader RMS force over the
# passive follower's under the same task and simulator settings.
DERIVED = ("effort_ratio_to_passive",)
# The metrics of a trial's row (`tools.sweep.trial`), from the report's (`tools.report.analyse`):
# the leader's force along x in motion (RMS, peak [N]) and work [J], the FSM's detection delays
# [s], the four-CVP fit of the beam's velocity, the joints' torque over their limits, the reach
# deviation (the hands off their start about the body: how far the body trails them) [m], the
# fall, and the trial's own simulated and wall seconds, its closed loop's real-time factor (per
# wall second and per second of its process's CPU time) and the
# peak resident memory [MiB] of the process that ran it, its start and end (Unix time [s]).
METRICS = ("leader_rms_N", "leader_peak_N", "leader_work_J", "leader_rms_whole_N",
           "delay_start_s", "delay_move_back_s", "delay_stop_s", "n_fsm_switches",
           "cvp_fit_r", "cvp_fit_rmse_mps", "torque_p99", "torque_peak",
           "reach_rms_dev_m", "reach_max_dev_m", "fell", "fell_at_s", "sim_s", "wall_s", "loop_rtf", "loop_cpu_rtf",
           "worker_rss_mb", "t_start_unix_s", "t_end_unix_s")


class SpecError(ValueError):
    """A SPEC refused: the key (dotted, with list indices) and why."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key = key


@dataclass(frozen=True)
class Grid:
    """A parameter's values, tried in turn (a grid), drawn uniformly (random search) or chosen
    among (optuna)."""

    values: tuple[Any, ...]


@dataclass(frozen=True)
class Range:
    """A parameter drawn between low and high (random or optuna search), log-uniform with `log`."""

    low: float
    high: float
    log: bool
    integer: bool


@dataclass(frozen=True)
class Trial:
    """One trial: its index in the sweep, its seed, and every setting the SPEC gives it."""

    id: int
    seed: int
    params: tuple[tuple[str, Any], ...]  # (name as the SPEC gives it, value), fixed ones first

    @property
    def settings(self) -> dict[str, Any]:
        return dict(self.params)

    def key(self) -> str:
        """What identifies the trial in a ledger: its id, seed and settings (a changed SPEC reruns it)."""
        blob = json.dumps([self.id, self.seed, [list(p) for p in self.params]], sort_keys=False, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SweepSpec:
    """A validated SPEC."""

    name: str
    search: str
    seed: int
    repeats: int
    n_trials: int
    fixed: tuple[tuple[str, Any], ...]
    params: tuple[tuple[str, Grid | Range], ...]
    objective: str
    maximize: bool
    source: str = ""  # the SPEC's YAML text (what the sweep's directory keeps, for --replay)
    # `baseline`'s controller settings, the fixed settings it keeps, and the params it shares
    baseline: tuple[tuple[str, Any], ...] = ()
    baseline_fixed: tuple[tuple[str, Any], ...] = ()
    task_params: tuple[str, ...] = ()

    @property
    def names(self) -> list[str]:
        """Every parameter's name, fixed ones first."""
        return [n for n, _ in self.fixed] + [n for n, _ in self.params]

    def trials(self) -> list[Trial]:
        """Every trial of the sweep known before it runs, in order; the same SPEC gives the same
        list. A grid's and a random search's are all of them; an optuna search's are its baseline's
        (the study asks for the others as it goes, `Trial`s with the ids after them)."""
        names = [n for n, _ in self.params]
        if self.search == "grid":
            axes = [d.values for _, d in self.params if isinstance(d, Grid)]
            combos = [c for c in itertools.product(*axes) for _ in range(self.repeats)]
        elif self.search == "random":
            rng = np.random.default_rng(self.seed)
            combos = [tuple(_draw(d, rng) for _, d in self.params) for _ in range(self.n_trials)]
        else:
            combos = []
        settings = [self.fixed + tuple(zip(names, combo, strict=True)) for combo in combos]
        if self.baseline:  # first: every other trial is compared with them
            tasks: dict[str, tuple[tuple[str, Any], ...]] = {}
            if self.search == "optuna":  # every combination of the task's lists (`parse_spec` checks)
                dims = dict(self.params)
                values = [d.values for n in self.task_params if isinstance(d := dims[n], Grid)]
                for combo in itertools.product(*values):
                    task = tuple(zip(self.task_params, combo, strict=True))
                    tasks.setdefault(json.dumps(task, default=str), task)
            for params in settings:
                task = tuple((n, dict(params)[n]) for n in self.task_params)
                tasks.setdefault(json.dumps(task, default=str), task)
            settings = [self.baseline_fixed + task + self.baseline for task in tasks.values()] + settings
        return [Trial(i, self.seed + i, params) for i, params in enumerate(settings)]

    @property
    def n_total(self) -> int:
        """How many trials the sweep runs in all."""
        return len(self.trials()) + (self.n_trials if self.search == "optuna" else 0)

    def asked_trial(self, r: Mapping[str, Any]) -> Trial | None:
        """The optuna trial that a ledger row is of, when this SPEC's study could have asked for it
        (an id after the baseline's, its seed, every param inside its range or list, and the key of
        these settings); None otherwise (a row of another SPEC, or of the baseline)."""
        if self.search != "optuna":
            return None
        n_baseline = len(self.trials())
        trial_id, seed = r.get("trial"), r.get("seed")
        if not isinstance(trial_id, int) or trial_id < n_baseline or seed != self.seed + trial_id:
            return None
        if any(n not in r or not _inside(d, r[n]) for n, d in self.params):
            return None
        trial = Trial(trial_id, seed, self.fixed + tuple((n, r[n]) for n, _ in self.params))
        return trial if trial.key() == r.get("key") else None


def _inside(d: Grid | Range, value: Any) -> bool:
    """Whether `value` is one that the parameter could take."""
    if isinstance(d, Grid):
        return any(type(value) is type(v) and value == v for v in d.values)
    if isinstance(value, bool) or not isinstance(value, int if d.integer else (int, float)):
        return False
    return d.low <= value <= d.high


def _draw(d: Grid | Range, rng: np.random.Generator) -> Any:
    if isinstance(d, Grid):
        return d.values[int(rng.integers(len(d.values)))]
    if d.log:
        x = math.exp(rng.uniform(math.log(d.low), math.log(d.high)))
    else:
        x = float(rng.uniform(d.low, d.high))
    return round(x) if d.integer else x


def resolve(name: str, key: str | None = None) -> tuple[str, Spec]:
    """A parameter's dotted path in `TrialCfg` and its spec; SpecError naming `key` (default the
    name) when it names no field, names more than one, or is the seed."""
    key = key or str(name)
    if not isinstance(name, str):
        raise SpecError(key, "a parameter's name must be text")
    try:
        leaf = cfg_resolve(TrialCfg(), name, ALIASES)
    except CfgError as e:
        raise SpecError(key, e.reason) from None
    if leaf.path == SEED_PATH:
        raise SpecError(key, "the trials' seeds come from the SPEC's `seed` (trial i gets seed + i)")
    return leaf.path, leaf.spec


def check_value(key: str, name: str, value: Any) -> Any:
    """`value` as parameter `name`'s type; SpecError naming `key` and why it is refused."""
    try:
        return next(iter(read(TrialCfg(), {name: value}, ALIASES).values()))
    except CfgError as e:
        raise SpecError(key, str(e)) from None


def _plain(value: Any) -> Any:
    """A checked value as it goes into the table: an enum as its value, a tuple as a list."""
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, tuple):
        return list(value)
    return value


def _dimension(key: str, name: str, raw: Any, search: str) -> Grid | Range:
    _, spec = resolve(name, key)
    if isinstance(raw, list):
        if not raw:
            raise SpecError(key, "an empty list of values")
        return Grid(tuple(_plain(check_value(f"{key}[{i}]", name, v)) for i, v in enumerate(raw)))
    if not isinstance(raw, Mapping):
        raise SpecError(key, "expected a list of values or {low, high[, num][, log]}")
    unknown = set(raw) - {"low", "high", "num", "log"}
    if unknown:
        raise SpecError(f"{key}.{sorted(unknown)[0]}", "unknown key: expected low, high, num, log")
    if spec.kind not in ("float", "int"):
        raise SpecError(key, f"a range needs a number, and {name} is {spec.describe()}: give a list of values")
    for bound in ("low", "high"):
        if bound not in raw:
            raise SpecError(key, f"a range needs `{bound}`")
    low = check_value(f"{key}.low", name, raw["low"])
    high = check_value(f"{key}.high", name, raw["high"])
    if low is None or high is None or not low < high:
        raise SpecError(key, f"low ({raw['low']!r}) must be below high ({raw['high']!r})")
    log = raw.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"{key}.log", "not true or false")
    if log and low <= 0:
        raise SpecError(f"{key}.low", "a log range needs low > 0")
    if search == "grid":
        n = raw.get("num")
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise SpecError(f"{key}.num", "a grid range needs `num`, an integer >= 2 (how many values)")
        xs = np.geomspace(low, high, n) if log else np.linspace(low, high, n)
        values = [round(float(x)) if spec.kind == "int" else float(x) for x in xs]
        return Grid(tuple(check_value(key, name, v) for v in dict.fromkeys(values)))
    if "num" in raw:
        raise SpecError(f"{key}.num", f"only a grid takes `num`; a {search} search draws `trials` values")
    return Range(float(low), float(high), log, spec.kind == "int")


def _count(key: str, raw: Any, default: int, lo: int) -> int:
    value = default if raw is None else raw
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise SpecError(key, f"expected an integer >= {lo}, got {value!r}")
    return value


def parse_spec(data: Any, source: str = "SPEC") -> SweepSpec:
    """A `SweepSpec` from the parsed YAML; SpecError naming the key and why."""
    if not isinstance(data, Mapping):
        raise SpecError(source, "expected a mapping (name, search, seed, fixed, params, ...)")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise SpecError(str(unknown[0]), f"unknown key: expected one of {', '.join(sorted(_TOP_KEYS))}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name or "/" in name:
        raise SpecError("name", "expected a non-empty name without '/'")
    search = data.get("search", "grid")
    if search not in SEARCHES:
        raise SpecError("search", f"expected grid, random or optuna, got {search!r}")
    seed = _count("seed", data.get("seed"), 0, 0)
    repeats = _count("repeats", data.get("repeats"), 1, 1)
    if search in ("random", "optuna"):
        if "repeats" in data:
            raise SpecError("repeats", f"only a grid repeats its combinations; a {search} search runs `trials`")
        n_trials = _count("trials", data.get("trials"), 0, 1)
    else:
        if "trials" in data:
            raise SpecError("trials", "a grid runs every combination; `trials` is for a random or optuna search")
        n_trials = 0

    raw_fixed = data.get("fixed") or {}
    raw_params = data.get("params") or {}
    raw_baseline = data.get("baseline") or {}
    for key, raw in (("fixed", raw_fixed), ("params", raw_params), ("baseline", raw_baseline)):
        if not isinstance(raw, Mapping):
            raise SpecError(key, "expected a mapping of parameter names")
    fixed: list[tuple[str, Any]] = []
    paths: dict[str, str] = {}  # field -> where the SPEC sets it
    where: dict[str, str] = {}  # the other way round
    for section, names in (("fixed", raw_fixed), ("params", raw_params)):
        for pname in names:
            path, _ = resolve(pname, f"{section}.{pname}")
            if path in paths:
                raise SpecError(f"{section}.{pname}", f"the same field as {paths[path]}")
            paths[path] = f"{section}.{pname}"
            where[f"{section}.{pname}"] = path
    for pname, value in raw_fixed.items():
        fixed.append((pname, _plain(check_value(f"fixed.{pname}", pname, value))))
    params = [(pname, _dimension(f"params.{pname}", pname, raw, search)) for pname, raw in raw_params.items()]
    if "task.arm" in paths:
        for p in _ARM_PATHS:
            if p in paths:
                raise SpecError(paths[p], f"{paths['task.arm']} sets the arm's stiffness and damping already")
    task_params = tuple(n for n in raw_params if not where[f"params.{n}"].startswith("control."))
    baseline, replaced = [], set()
    for pname, value in raw_baseline.items():
        path, _ = resolve(pname, f"baseline.{pname}")
        if not path.startswith("control."):
            raise SpecError(f"baseline.{pname}", "a baseline runs the trials' own tasks and simulator: it sets "
                                                 "controller settings only (mode, gains, FSM, walking)")
        baseline.append((pname, _plain(check_value(f"baseline.{pname}", pname, value))))
        replaced.add(path)
    baseline_fixed = tuple((n, v) for n, v in fixed if where[f"fixed.{n}"] not in replaced)
    if search == "grid" and not params and repeats == 1 and not fixed:
        raise SpecError("params", "nothing to sweep: give params (or fixed settings and repeats)")
    if search == "optuna":
        _check_optuna(params, task_params, bool(baseline))

    objective = data.get("objective", OBJECTIVE_DEFAULT)
    if objective not in METRICS + DERIVED:
        raise SpecError("objective", f"unknown metric {objective!r}: choose one of {', '.join(METRICS + DERIVED)}")
    maximize = data.get("maximize", False)
    if not isinstance(maximize, bool):
        raise SpecError("maximize", "not true or false")
    if search == "optuna" and objective in DERIVED and not any(
            resolve(n)[0] == "control.carry.mode" and v == "passive" for n, v in baseline):
        raise SpecError("objective", f"{objective} in an optuna search needs `baseline: {{mode: passive}}` (the "
                                     "trials each one is measured against, run before the study asks for any)")
    spec = SweepSpec(name, search, seed, repeats, n_trials, tuple(fixed), tuple(params), objective, maximize,
                     yaml.safe_dump(dict(data), sort_keys=False), tuple(baseline), baseline_fixed, task_params)
    first = spec.fixed + tuple((n, d.values[0] if isinstance(d, Grid) else round(d.low) if d.integer else d.low)
                               for n, d in spec.params)
    for settings in [t.params for t in spec.trials()[:1]] + [first]:  # the names and values compose
        read(TrialCfg(), dict(settings), ALIASES)                       # (each was checked alone)
    return spec


def _check_optuna(params: list[tuple[str, Grid | Range]], task_params: tuple[str, ...], baseline: bool) -> None:
    """What an optuna study asks for: SpecError naming the param it cannot."""
    if not params:
        raise SpecError("params", "an optuna search needs params to ask for")
    for pname, d in params:
        if isinstance(d, Grid):
            for i, v in enumerate(d.values):
                if v is not None and not isinstance(v, (bool, int, float, str)):
                    raise SpecError(f"params.{pname}[{i}]", "an optuna search chooses among numbers, text or "
                                                            "true/false, not a list")
        elif baseline and pname in task_params:
            raise SpecError(f"params.{pname}", "an optuna search runs its baseline for every task before it asks "
                                               "for a trial: a task or simulator setting needs a list of values")


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a SPEC file; SpecError (a ValueError) naming the file, the key and why."""
    p = Path(path)
    try:
        text = p.read_text()
        data = yaml.safe_load(text)
    except OSError as e:
        raise ValueError(f"{p}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{p}: not YAML: {e}") from None
    try:
        return dataclasses.replace(parse_spec(data, str(p)), source=text)
    except SpecError as e:
        raise SpecError(f"{p}: {e.key}", str(e)[len(e.key) + 2:]) from None


def trial_cfg(trial: Trial) -> TrialCfg:
    """The trial's settings applied to the defaults; ValueError naming the field when they do not
    compose (a constraint between fields)."""
    base = TrialCfg()
    changes = read(base, trial.settings, ALIASES)
    if "task.arm" in changes:
        preset = ARM_PRESETS[changes["task.arm"]]
        changes["sim.leader.stiffness"] = (preset.stiffness,) * 3
        changes["sim.leader.damping"] = (preset.damping,) * 3
    changes[SEED_PATH] = trial.seed
    return apply(base, changes, startup=True)
