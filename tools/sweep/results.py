"""A sweep's results: the table, the best trials and the plots, from the ledger's rows.

Written into the sweep's directory:

- results.parquet: one row per trial (every parameter, every metric, status and reason), and
  `effort_ratio_to_passive` where the sweep has passive trials to compare with;
- best.csv: the best trials of each task by the SPEC's objective, among those that finished
  standing, ranked within their task (`rank`);
- tradeoff.png: the leader's effort (RMS force in motion) against how far the body trails the
  hands (reach deviation RMS), one panel per task, one point per trial, the task's Pareto front
  drawn;
- params.png: the objective against each parameter the SPEC varies.

A task is what the leader does and what it pulls through: the values of the parameters that the
SPEC lists outside the controller (`profile`, `arm`, `lead.*`, the simulator's settings), every
combination of them one task (`task_names`). Efforts of different tasks do not compare (a stiffer
arm or a longer push costs the leader more under any follower), so fronts and rankings are drawn
within a task. A setting drawn from a range (a random or optuna search) makes no task: each of its
trials would be one alone.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tools.report import fmt
from tools.sweep.spec import Grid, SweepSpec, resolve

RESULTS = "results.parquet"
BEST = "best.csv"
N_BEST = 5


def _number(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None


def with_passive_ratio(spec: SweepSpec, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows, each with `effort_ratio_to_passive`: its leader RMS force over the mean of the
    passive trials (mode passive, finished) that share its task and simulator settings (every
    parameter outside the controller's); None where there is none."""
    task_names = [n for n in spec.names if not resolve(n)[0].startswith("control.")]
    mode_name = next((n for n in spec.names if resolve(n)[0] == "control.carry.mode"), None)
    baseline: dict[tuple, list[float]] = defaultdict(list)

    def key(r: dict[str, Any]) -> tuple:
        return tuple(str(r.get(n)) for n in task_names)

    if mode_name is not None:
        for r in rows:
            f = _number(r.get("leader_rms_N"))
            if r.get(mode_name) == "passive" and r["status"] != "error" and f is not None:
                baseline[key(r)].append(f)
    out = []
    for r in rows:
        f, base = _number(r.get("leader_rms_N")), baseline.get(key(r))
        ratio = f / float(np.mean(base)) if f is not None and base and np.mean(base) > 0 else None
        out.append({**r, "effort_ratio_to_passive": ratio})
    return out


def task_names(spec: SweepSpec) -> list[str]:
    """The parameters whose values make a trial's task: those the SPEC lists (not draws from a
    range) outside the controller."""
    return [n for n, d in spec.params if isinstance(d, Grid) and not resolve(n)[0].startswith("control.")]


@dataclass(frozen=True)
class Task:
    """The trials of one task: the same values of `task_names`."""

    settings: tuple[tuple[str, Any], ...]  # (name, value) of each of `task_names`
    rows: list[dict[str, Any]]

    @property
    def label(self) -> str:
        return ", ".join(f"{n}={v}" for n, v in self.settings) or "all trials"


def by_task(spec: SweepSpec, rows: list[dict[str, Any]]) -> list[Task]:
    """The rows by task, the tasks in the order of their first trial (one task when the SPEC lists
    none)."""
    names = task_names(spec)
    groups: dict[str, list[dict[str, Any]]] = {}
    settings: dict[str, tuple[tuple[str, Any], ...]] = {}
    for r in rows:
        task = tuple((n, r.get(n)) for n in names)
        key = json.dumps(task, default=str)
        settings.setdefault(key, task)
        groups.setdefault(key, []).append(r)
    return [Task(settings[k], g) for k, g in groups.items()]


def front(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The trials that finished standing on the Pareto front of effort (`leader_rms_N`) against
    tracking (`reach_rms_dev_m`), both lower better, in order of tracking."""
    standing = [r for r in rows if r["status"] == "ok" and _number(r.get("reach_rms_dev_m")) is not None
                and _number(r.get("leader_rms_N")) is not None]
    if not standing:
        return []
    points = np.array([[r["reach_rms_dev_m"], r["leader_rms_N"]] for r in standing])
    return [standing[i] for i in pareto(points)]


def best(spec: SweepSpec, rows: list[dict[str, Any]], n: int = N_BEST) -> list[tuple[Task, list[dict[str, Any]]]]:
    """Each task with its `n` best finished trials (status ok) by the objective, each row with its
    `rank` in its task (1: the best); tasks without one are left out."""
    out = []
    for task in by_task(spec, rows):
        scored = [r for r in task.rows if r["status"] == "ok" and _number(r.get(spec.objective)) is not None]
        top = sorted(scored, key=lambda r: r[spec.objective], reverse=spec.maximize)[:n]
        if top:
            out.append((task, [{**r, "rank": i + 1} for i, r in enumerate(top)]))
    return out


def best_table(spec: SweepSpec, rows: list[dict[str, Any]]) -> str:
    """A task's best trials as a printed table: rank, trial, the settings that vary within the task
    (the baseline's among them), the objective and the main metrics."""
    tasks = set(task_names(spec))
    cols = ["rank", "trial", *[n for n, _ in spec.baseline], *[n for n, _ in spec.params if n not in tasks],
            spec.objective, "leader_peak_N",
            "reach_rms_dev_m", "delay_start_s", "cvp_fit_r"]
    cols = list(dict.fromkeys(cols))
    lines = [[c for c in cols]]
    lines += [[fmt(r.get(c)) if not isinstance(r.get(c), str) else r[c] for c in cols] for r in rows]
    widths = [max(len(line[i]) for line in lines) for i in range(len(cols))]
    return "\n".join("  ".join(v.ljust(w) for v, w in zip(line, widths, strict=True)).rstrip() for line in lines)


def write_table(rows: list[dict[str, Any]], path: Path) -> None:
    """The rows as a Parquet table (list values, such as a vec setting, as lists)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: dict[str, None] = {}
    for r in rows:
        columns.update(dict.fromkeys(r))
    data = {c: [r.get(c) for r in rows] for c in columns}
    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.table(data), tmp)
    tmp.replace(path)


def read_table(path: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def write_best(spec: SweepSpec, top: list[tuple[Task, list[dict[str, Any]]]], path: Path) -> None:
    """best.csv: each task's best trials, task by task, ranked within it."""
    import csv

    rows = [r for _, task_rows in top for r in task_rows]
    cols = list(dict.fromkeys([*task_names(spec), "rank", "trial", *spec.names, spec.objective,
                               *(rows[0] if rows else {})]))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def pareto(points: np.ndarray) -> np.ndarray:
    """Indices of the points that no other point beats on both coordinates (lower is better),
    sorted along the first."""
    order = np.lexsort((points[:, 1], points[:, 0]))
    front, best_y = [], math.inf
    for i in order:
        if points[i, 1] < best_y:
            front.append(i)
            best_y = points[i, 1]
    return np.array(front, dtype=int)


def _facet_columns(spec: SweepSpec, n_tasks: int) -> int:
    """Panels per row: the last task parameter's values when there are a few (a row per value of
    the others), else up to 4."""
    names = task_names(spec)
    last = dict(spec.params)[names[-1]] if names else None
    n_last = len(last.values) if isinstance(last, Grid) else 0
    return max(1, min(n_tasks, n_last if 2 <= n_last <= 5 else 4))


def plots(spec: SweepSpec, rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """tradeoff.png and params.png; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    done = [r for r in rows if r["status"] != "error"]
    tasks = by_task(spec, done)
    within = set(task_names(spec))
    mode_name = next((n for n in spec.names if resolve(n)[0] == "control.carry.mode"), None)
    colour_by = mode_name if spec.baseline or any(n == mode_name for n, _ in spec.params) else next(
        (n for n, d in spec.params if n not in within and any(isinstance(v, str) for v in getattr(d, "values", ()))),
        None)
    groups = sorted({str(r.get(colour_by)) for r in done}) if colour_by else [""]
    colours = {g: plt.get_cmap("tab10")(i % 10) for i, g in enumerate(groups)}

    cols = _facet_columns(spec, len(tasks))
    nrows = max(1, math.ceil(len(tasks) / cols))
    size = (8, 5.5) if len(tasks) <= 1 else (4.4 * cols, 3.4 * nrows + 1.0)
    fig, axes = plt.subplots(nrows, cols, figsize=size, squeeze=False)
    handles: dict[str, Any] = {}
    for ax, task in zip(axes.flat, tasks, strict=False):
        for g in groups:
            for fell in (False, True):
                sel = [r for r in task.rows if (not colour_by or str(r.get(colour_by)) == g)
                       and bool(r["fell"]) == fell and _number(r.get("reach_rms_dev_m")) is not None
                       and _number(r.get("leader_rms_N")) is not None]
                if not sel:
                    continue
                label = (f"{colour_by}={g}" if colour_by else "trials") + (" (fell)" if fell else "")
                handles.setdefault(label, ax.scatter([r["reach_rms_dev_m"] for r in sel],
                                                     [r["leader_rms_N"] for r in sel], color=colours[g],
                                                     marker="x" if fell else "o", s=28, alpha=0.8))
        on = front(task.rows)
        if on:
            (line,) = ax.plot([r["reach_rms_dev_m"] for r in on], [r["leader_rms_N"] for r in on], color="k",
                              linewidth=1.0, linestyle="--", marker="s", markersize=9, markerfacecolor="none")
            handles.setdefault("the task's Pareto front (standing)" if len(tasks) > 1 else "Pareto front (standing)",
                               line)
        if len(tasks) > 1:
            ax.set_title(f"{task.label} ({len(task.rows)})", fontsize=9)
        ax.locator_params(nbins=5)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    fig.supxlabel("body trailing the hands: reach deviation RMS [m]", fontsize=10)
    fig.supylabel("leader's effort: force along x in motion, RMS [N]", fontsize=10)
    per_task = f", one panel per task ({len(tasks)})" if len(tasks) > 1 else ""
    fig.suptitle(f"{spec.name}: effort vs tracking ({len(done)} trials{per_task})")
    top = 1.0 - 0.75 / size[1]  # [in] of the title and the legend under it, as a fraction of the height
    if handles:
        fig.legend(list(handles.values()), list(handles), fontsize=8, loc="upper center",
                   bbox_to_anchor=(0.5, 1.0 - 0.4 / size[1]), ncol=min(4, len(handles)), frameon=False)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, top))
    paths.append(out / "tradeoff.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    names = [n for n, _ in spec.params]
    if names:
        cols = min(3, len(names))
        nrows = math.ceil(len(names) / cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(4.5 * cols, 3.6 * nrows), squeeze=False)
        rng = np.random.default_rng(0)  # the jitter of categorical values, the same every time
        for ax, name in zip(axes.flat, names, strict=False):
            own = [r for r in done if r.get(name) is not None]  # a baseline trial has no controller setting
            values = [r.get(name) for r in own]
            numeric = all(_number(v) is not None for v in values)
            cats = sorted({str(v) for v in values})
            for r, v in zip(own, values, strict=True):
                score = _number(r.get(spec.objective))
                if score is None:
                    continue
                at = _number(v) if numeric else cats.index(str(v)) + rng.uniform(-0.15, 0.15)
                ax.scatter(at, score, color="tab:red" if r["fell"] else "tab:blue", marker="x" if r["fell"] else "o",
                           s=20, alpha=0.7)
            base = [b for r in done if r.get(name) is None and (b := _number(r.get(spec.objective))) is not None]
            if base:
                ax.axhline(float(np.median(base)), color="0.4", linestyle="--", linewidth=1.0,
                           label=f"baseline trials, median ({len(base)})")
                ax.legend(fontsize=7, loc="best")
            if not numeric:
                ax.set_xticks(range(len(cats)), cats, rotation=20, fontsize=8)
            ax.set(xlabel=name, ylabel=spec.objective)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(names):]:
            ax.axis("off")
        fig.suptitle(f"{spec.name}: {spec.objective} against each parameter (red x: fell)")
        fig.tight_layout()
        paths.append(out / "params.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    return paths


def write_all(spec: SweepSpec, rows: list[dict[str, Any]],
              out: Path) -> tuple[list[tuple[Task, list[dict[str, Any]]]], list[Path]]:
    """The table, best.csv and the plots; returns (each task's best rows, the files written)."""
    rows = with_passive_ratio(spec, rows)
    top = best(spec, rows)
    write_table(rows, out / RESULTS)
    write_best(spec, top, out / BEST)
    return top, [out / RESULTS, out / BEST, *plots(spec, rows, out)]
