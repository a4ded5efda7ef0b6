"""Running a sweep's trials: inline, on a process pool (one worker per core by default) or on a
Ray cluster, each finished trial appended to the sweep's ledger before the next is taken.

The ledger, DIR/trials.jsonl, holds one JSON row per finished trial, written, flushed and
fsynced as it comes: a sweep interrupted (Ctrl-C) or killed loses at most the trials then
running, and the same command resumes it, running only the trials whose key (id, seed and
settings, `Trial.key`) is not in the ledger; an optuna search tells its study the trials it
finished again and asks for the rest (`tools.sweep.study`). The trial function is
`tools.sweep.trial.row` wherever it runs.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Generator
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tools.sweep.spec import SweepSpec, Trial
from tools.sweep.trial import row

LEDGER = "trials.jsonl"
SPEC_COPY = "spec.yaml"  # the SPEC as the sweep in DIR last ran it (what --replay reads)
# Ray's smallest object store is 75 MiB; a trial's settings and row are a few KiB.
RAY_OBJECT_STORE_BYTES = 100 * 1024 * 1024
log = logging.getLogger("cocarry.sweep")
# A worker is replaced after this many trials: each trial's controller builds a placo
# HumanoidRobot, and placo keeps about 2 MiB of each after it is gone; a fresh worker costs
# its imports (1-2 s) once per this many trials.
RECYCLE_TRIALS = 8


class Ledger:
    """DIR/trials.jsonl: the rows of the finished trials, by key."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: dict[str, dict[str, Any]] = {}
        if path.exists():
            data = path.read_bytes()
            end = data.rfind(b"\n") + 1
            if end < len(data):  # a row cut short by a kill: dropped, and the next row starts a line
                with open(path, "r+b") as f:
                    f.truncate(end)
            for line in data[:end].splitlines():
                try:
                    r = json.loads(line)
                except ValueError:
                    continue
                if isinstance(r, dict) and isinstance(r.get("key"), str):
                    self.rows[r["key"]] = r

    def append(self, r: dict[str, Any]) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(r) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.rows[r["key"]] = r


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the sweep, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def default_workers() -> int:
    """One worker per core this process may run on."""
    return len(os.sched_getaffinity(0))


Rows = Generator[dict[str, Any], None, None]  # trials' rows as they finish


class Inline:
    """The trials in this process, one after the other."""

    def map(self, trials: list[Trial]) -> Rows:
        for t in trials:
            yield row(t)

    def close(self) -> None:
        pass


# One thread per worker for the numeric libraries, as Ray gives its workers: the workers fill the
# cores already (a setting of the environment wins).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class Pool:
    """`workers` processes, started with "spawn" (MuJoCo's and placo's state is not forked) with
    `WORKER_ENV`, each replaced after `RECYCLE_TRIALS` trials; `map` gives each trial's row as
    it finishes, and may be called again (an optuna search's next batch) until `close`."""

    def __init__(self, workers: int) -> None:
        self._saved = {k: os.environ.get(k) for k in WORKER_ENV}
        for k, v in WORKER_ENV.items():
            os.environ.setdefault(k, v)
        self._pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_ignore_sigint,
                                                               maxtasksperchild=RECYCLE_TRIALS)

    def map(self, trials: list[Trial]) -> Rows:
        yield from self._pool.imap_unordered(row, trials, chunksize=1)

    def close(self) -> None:
        """Stop the workers (those still running a trial, when interrupted)."""
        self._pool.terminate()
        self._pool.join()
        for k, old in self._saved.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old


def ray_init(address: str, workers: int) -> None:
    """Join the Ray cluster at `address`, or with "local" start one in this process (`workers`
    CPUs, a small object store, no dashboard, nothing sent anywhere)."""
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address == "local":
        ray.init(num_cpus=workers, object_store_memory=RAY_OBJECT_STORE_BYTES, include_dashboard=False,
                 log_to_driver=False, logging_level=logging.ERROR)
    else:
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)
        except ConnectionError as exc:  # a clear line, as for any other bad argument
            raise ValueError(
                f"--ray {address}: {str(exc).splitlines()[-1]}; a cluster with token authentication "
                "(Ray's default for clusters started on this machine) needs RAY_AUTH_MODE=token and its "
                "token (RAY_AUTH_TOKEN, RAY_AUTH_TOKEN_PATH or ~/.ray/auth_token) in the environment, as "
                "every Ray client does") from None


class Ray:
    """The trials as Ray tasks of one CPU each on the cluster `ray_init` joined (its nodes need
    cocarry installed); `close` leaves the cluster."""

    def __init__(self) -> None:
        import ray

        self._ray = ray
        self._remote = ray.remote(num_cpus=1, max_calls=RECYCLE_TRIALS)(row)

    def map(self, trials: list[Trial]) -> Rows:
        pending = [self._remote.remote(t) for t in trials]
        try:
            while pending:
                done, pending = self._ray.wait(pending, num_returns=1)
                yield self._ray.get(done[0])
        finally:
            for ref in pending:  # interrupted: the trials still queued or running
                self._ray.cancel(ref, force=True)

    def close(self) -> None:
        self._ray.shutdown()


Executor = Inline | Pool | Ray


@dataclass(frozen=True)
class Outcome:
    """What a sweep did: every finished row in trial order, and this run's share of them."""

    rows: list[dict[str, Any]]
    total: int  # trials in the SPEC
    ran: int  # trials run this time
    skipped: int  # trials already in the ledger
    wall_s: float  # of this run's trials, from their submission to the last one's end
    startup_s: float  # joining or starting the Ray cluster before that (0 without Ray)
    sim_s: float  # simulated seconds of this run's trials
    interrupted: bool


def _progress(total: int, initial: int, name: str, show: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="trial", file=sys.stderr, disable=not show,
                dynamic_ncols=True, smoothing=0.1)


def _asked(spec: SweepSpec, ledger: Ledger) -> list[tuple[Trial, dict[str, Any]]]:
    """An optuna search's finished trials in the ledger (not its baseline's), by id, at most
    `trials` of them."""
    found = [(t, r) for r in ledger.rows.values() if (t := spec.asked_trial(r)) is not None]
    return sorted(found, key=lambda found: found[0].id)[:spec.n_trials]


def _optuna_runs(spec: SweepSpec, ledger: Ledger, executor: Executor, pending: list[Trial],
                 asked: list[tuple[Trial, dict[str, Any]]], to_ask: int, batch: int) -> Rows:
    """An optuna search's rows: the baseline's pending trials first (the trials' objective may be
    measured against them), then `to_ask` trials asked of the study `batch` at a time, each batch
    told when it is done (`tools.sweep.study`)."""
    from tools.sweep.study import Study

    baseline = spec.trials()
    done = [ledger.rows[k] for t in baseline if (k := t.key()) in ledger.rows]
    with closing(executor.map(pending)) as rows:
        for r in rows:
            done.append(r)
            yield r
    study = Study(spec, done)
    for trial, r in asked:
        study.tell_finished(trial, r)
    next_id = max([len(baseline) - 1, *(t.id for t, _ in asked)]) + 1
    while to_ask > 0:
        trials = study.ask(list(range(next_id, next_id + min(batch, to_ask))))
        next_id, to_ask = next_id + len(trials), to_ask - len(trials)
        got: dict[int, dict[str, Any]] = {}
        with closing(executor.map(trials)) as rows:
            for r in rows:
                got[r["trial"]] = r
                yield r
        for t in trials:
            study.tell(t, got[t.id])


def run_sweep(spec: SweepSpec, out: Path, workers: int = 0, limit: int | None = None,
              ray_address: str | None = None, progress: bool = True, pool: bool | None = None) -> Outcome:
    """Run the SPEC's trials not yet in DIR's ledger (at most `limit` of them): with `ray_address`
    on Ray, else on `workers` processes (0: one per core; 1: in this process unless `pool`); an
    optuna search asks its study for a batch of `workers` trials at a time.
    Ctrl-C stops it (the finished rows stay in the ledger; `interrupted` says so)."""
    out.mkdir(parents=True, exist_ok=True)
    copy = out / SPEC_COPY
    if copy.is_file() and copy.read_text() != spec.source:
        log.info("the SPEC differs from the one %s last ran: trials whose settings changed run again", out)
    copy.write_text(spec.source)
    ledger = Ledger(out / LEDGER)
    trials = spec.trials()
    keys = [t.key() for t in trials]
    pending = [t for t, k in zip(trials, keys, strict=True) if k not in ledger.rows]
    asked = _asked(spec, ledger)
    to_ask = spec.n_trials - len(asked) if spec.search == "optuna" else 0
    skipped = len(trials) - len(pending) + len(asked)
    if limit is not None:
        pending = pending[:limit]
        to_ask = min(to_ask, limit - len(pending))
    workers = workers or default_workers()
    workers = min(workers, max(1, len(pending) + to_ask))
    counts: Counter[str] = Counter(ledger.rows[k]["status"] for k in keys if k in ledger.rows)
    counts.update(r["status"] for _, r in asked)
    startup = 0.0
    if (pending or to_ask) and ray_address is not None:
        t0 = time.perf_counter()
        ray_init(ray_address, workers)
        startup = time.perf_counter() - t0
    ran, sim_s, interrupted = 0, 0.0, False
    executor: Executor | None = None
    runs: Rows | None = None
    t0 = time.perf_counter()
    with _progress(skipped + len(pending) + to_ask, skipped, spec.name, progress) as bar:
        bar.set_postfix(counts)
        try:
            if pending or to_ask:
                executor = Ray() if ray_address is not None else (
                    Inline() if workers == 1 and not pool else Pool(workers))
                runs = (_optuna_runs(spec, ledger, executor, pending, asked, to_ask, workers)
                        if spec.search == "optuna" else executor.map(pending))
                for r in runs:
                    ledger.append(r)
                    ran += 1
                    sim_s += r["sim_s"] or 0.0
                    counts[r["status"]] += 1
                    bar.update()
                    bar.set_postfix(counts)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if runs is not None:
                runs.close()
            if executor is not None:
                executor.close()
    wall = time.perf_counter() - t0
    if interrupted:
        # Ctrl-C may land in `Ledger.append` after the row is on disk and before it is in
        # memory: the file, which a resumed sweep reads, is the truth (the table had one row
        # fewer than the ledger, seen in CI)
        ledger = Ledger(out / LEDGER)
    rows = [ledger.rows[k] for k in keys if k in ledger.rows] + [r for _, r in _asked(spec, ledger)]
    return Outcome(rows, spec.n_total, ran, skipped, wall, startup, sim_s, interrupted)
