"""`cocarry sweep SPEC.yaml [--out DIR] [--workers N] [--limit N] [--ray ADDRESS]`: run a SPEC's
trials (`tools.sweep.spec` says what a SPEC holds), each the simulator and the controller in one
process (`tools.sweep.trial`), on every core by default or on a Ray cluster; write the table,
the best trials and the plots (`tools.sweep.results`) into DIR (default sweep-<name>/). The same
command resumes an interrupted sweep: finished trials are not run again.

`cocarry sweep --replay ROW [--out DIR]` runs trial ROW of DIR's sweep again with recording on:
DIR/replay/trial-ROW.mcap, as `cocarry record` writes it, and its report beside it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from cfg import Flag, add_flags, check, from_flags, integer
from services.runtime import setup_logging
from tools.sweep.runner import SPEC_COPY, Outcome, run_sweep
from tools.sweep.spec import SweepSpec, load_spec


@dataclass(frozen=True)
class SweepCfg:
    """`cocarry sweep`'s own numbers."""

    workers: int = integer(0, ge=0, le=4096, unit="-")  # worker processes (0: one per core; 1: in this process)
    limit: int = integer(0, ge=0, le=10_000_000, unit="-")  # run at most this many trials now (0: all)

    def __post_init__(self) -> None:
        check(self)


FLAGS = (
    Flag("--workers", "workers", "worker processes (0: one per core, 1: in this process)", metavar="N"),
    Flag("--limit", "limit", "run at most N of the trials not yet done (0: all)", metavar="N"),
)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", nargs="?", type=Path, default=None, metavar="SPEC.yaml",
                        help="the sweep's SPEC (YAML; see tools/sweep/spec.py and examples/sweep_effort.yaml)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="the sweep's directory (default sweep-<name>/): its ledger, table, plots")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run the trials on the Ray cluster at ADDRESS (`local`: start one in this process)")
    parser.add_argument("--replay", type=int, default=None, metavar="ROW",
                        help="run trial ROW of DIR's sweep again with recording on (DIR/replay/trial-ROW.mcap)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_flags(parser, SweepCfg(), FLAGS)


def _load(args: argparse.Namespace) -> tuple[SweepSpec, Path]:
    """The SPEC and the sweep's directory."""
    if args.spec is not None:
        spec = load_spec(args.spec)
        return spec, args.out or Path(f"sweep-{spec.name}")
    if args.replay is None:
        raise ValueError("give a SPEC.yaml (or --replay ROW --out DIR)")
    if args.out is None:
        raise ValueError("--replay without a SPEC needs --out DIR (the sweep's directory)")
    copy = args.out / SPEC_COPY
    if not copy.is_file():
        raise ValueError(f"--out {args.out}: no {SPEC_COPY} there (not a sweep's directory)")
    return load_spec(copy), args.out


def replay(spec: SweepSpec, out: Path, n: int) -> int:
    """Run trial `n` again with recording on; write its report; say whether it gave its row again."""
    from tools import report as rp
    from tools.sweep.runner import LEDGER, Ledger
    from tools.sweep.trial import metrics_of, row

    ledger = Ledger(out / LEDGER)
    trials = {t.id: t for t in spec.trials()}  # an optuna search's others are those its ledger holds
    trials.update((t.id, t) for r in ledger.rows.values() if (t := spec.asked_trial(r)) is not None)
    if n not in trials:
        raise ValueError(f"--replay {n}: the sweep has trials {', '.join(map(str, _spans(sorted(trials))))}")
    trial = trials[n]
    mcap = out / "replay" / f"trial-{n}.mcap"
    print(f"replaying trial {n} ({', '.join(f'{k}={v}' for k, v in trial.params)}, seed {trial.seed}) "
          f"into {mcap}", file=sys.stderr)
    again = row(trial, record=mcap)
    if again["status"] == "error":
        print(f"trial {n} failed: {again['reason']}", file=sys.stderr)
        return 1
    metrics, files = rp.write_report(rp.load_run(mcap), out / "replay" / f"trial-{n}_report")
    print(rp.table(metrics))
    # the recording's own report against the sweep's row (or, for a trial not yet run, the replay's)
    before = ledger.rows.get(trial.key()) or again
    recorded = metrics_of(metrics)
    changed = [k for k, v in recorded.items() if before.get(k) != v]
    print(f"the recording's report gives trial {n}'s row" if not changed else
          f"the recording's report differs from trial {n}'s row in {', '.join(changed)}")
    print(f"wrote {mcap} and {', '.join(str(f) for f in files)}")
    return 0


def _spans(ids: list[int]) -> list[str]:
    """Sorted ids as runs: [0, 1, 2, 5] -> ["0 to 2", "5"]."""
    runs: list[list[int]] = []
    for i in ids:
        if runs and runs[-1][1] == i - 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return [str(a) if a == b else f"{a} to {b}" for a, b in runs]


def summary(outcome: Outcome) -> str:
    """How many trials finished how, and what this run added."""
    counts = {s: sum(r["status"] == s for r in outcome.rows) for s in ("ok", "fell", "error")}
    text = f"{len(outcome.rows)} trials: {counts['ok']} ok, {counts['fell']} fell, {counts['error']} failed"
    if outcome.ran:
        text += (f"; this run: {outcome.ran} in {outcome.wall_s:.1f} s "
                 f"({outcome.sim_s / outcome.wall_s:.1f} simulated s per wall s)")
        if outcome.startup_s:
            text += f" after {outcome.startup_s:.1f} s joining the Ray cluster"
    if outcome.skipped:
        text += f"; done before: {outcome.skipped}"
    return text


def _interrupt_on_signals() -> None:
    """SIGINT and SIGTERM interrupt the sweep (KeyboardInterrupt in the main thread), which then
    writes what is done, even when started with SIGINT ignored (in the background of a script)."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, interrupt)
        signal.signal(signal.SIGTERM, interrupt)


def run(args: argparse.Namespace) -> int:
    from tools.sweep import results

    setup_logging("sweep")
    cfg = from_flags(SweepCfg(), args, FLAGS)
    if args.ray is not None and not args.ray.strip():
        raise ValueError("--ray: give an address, or `local`")
    spec, out = _load(args)
    if args.replay is not None:
        return replay(spec, out, args.replay)
    _interrupt_on_signals()
    outcome = run_sweep(spec, out, cfg.workers, cfg.limit or None, args.ray, progress=not args.no_progress)
    top, files = results.write_all(spec, outcome.rows, out)
    print(summary(outcome))
    failed = [r for r in outcome.rows if r["status"] == "error"]
    for r in failed[:5]:
        print(f"trial {r['trial']} failed: {r['reason']}")
    for task, task_rows in top:
        print(f"best by {spec.objective} ({'highest' if spec.maximize else 'lowest'}), standing, "
              f"{task.label}:")
        print(results.best_table(spec, task_rows))
    print(f"wrote {', '.join(str(f) for f in files)}")
    if outcome.interrupted:
        print(f"interrupted: {len(outcome.rows)} of {outcome.total} trials done; the same command resumes",
              file=sys.stderr)
        return 130
    return 0
