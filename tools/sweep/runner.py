"""Running a sweep's trials: inline, on a process pool (one worker per core by default) or on a
Ray cluster, each finished trial appended to the sweep's ledger before the next is taken.

The ledger, DIR/trials.jsonl, holds one JSON row per finished trial, written, flushed and
fsynced as it comes: a sweep interrupted (Ctrl-C) or killed loses at most the trials then
running, and the same command resumes it, running only the trials whose key (id, seed and
settings, `Trial.key`) is not in the ledger. The trial function is `tools.sweep.trial.row`
wherever it runs.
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
from collections.abc import Iterable, Iterator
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
# HumanoidRobot, and placo keeps about 2.5 MiB of each after it is gone; a fresh worker costs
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


def run_inline(trials: list[Trial]) -> Iterator[dict[str, Any]]:
    for t in trials:
        yield row(t)


# One thread per worker for the numeric libraries, as Ray gives its workers: the workers fill the
# cores already (a setting of the environment wins).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def run_pool(trials: list[Trial], workers: int) -> Iterator[dict[str, Any]]:
    """The trials on `workers` processes, started with "spawn" (MuJoCo's and placo's state is
    not forked) with `WORKER_ENV`, each trial's row as it finishes."""
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_ignore_sigint,
                                                     maxtasksperchild=RECYCLE_TRIALS)
    try:
        yield from pool.imap_unordered(row, trials, chunksize=1)
        pool.close()
        pool.join()
    finally:
        pool.terminate()
        for k, old in saved.items():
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
        ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)


def run_ray(trials: list[Trial]) -> Iterator[dict[str, Any]]:
    """The trials as Ray tasks of one CPU each on the cluster `ray_init` joined (its nodes need
    cocarry installed); leaves the cluster at the end."""
    import ray

    pending: list[Any] = []
    try:
        remote = ray.remote(num_cpus=1, max_calls=RECYCLE_TRIALS)(row)
        pending = [remote.remote(t) for t in trials]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:  # interrupted: the trials still queued or running
            ray.cancel(ref, force=True)
        ray.shutdown()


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


def run_sweep(spec: SweepSpec, out: Path, workers: int = 0, limit: int | None = None,
              ray_address: str | None = None, progress: bool = True, pool: bool | None = None) -> Outcome:
    """Run the SPEC's trials not yet in DIR's ledger (at most `limit` of them): with `ray_address`
    on Ray, else on `workers` processes (0: one per core; 1: in this process unless `pool`).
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
    skipped = len(trials) - len(pending)
    if limit is not None:
        pending = pending[:limit]
    workers = workers or default_workers()
    workers = min(workers, max(1, len(pending)))
    counts: Counter[str] = Counter(ledger.rows[k]["status"] for k in keys if k in ledger.rows)
    runs: Iterable[dict[str, Any]]
    startup = 0.0
    if not pending:
        runs = ()
    elif ray_address is not None:
        t0 = time.perf_counter()
        ray_init(ray_address, workers)
        startup = time.perf_counter() - t0
        runs = run_ray(pending)
    elif workers == 1 and not pool:
        runs = run_inline(pending)
    else:
        runs = run_pool(pending, workers)
    ran, sim_s, interrupted = 0, 0.0, False
    t0 = time.perf_counter()
    with _progress(skipped + len(pending), skipped, spec.name, progress) as bar:
        bar.set_postfix(counts)
        try:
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
            close = getattr(runs, "close", None)
            if close is not None:
                close()
    wall = time.perf_counter() - t0
    rows = [ledger.rows[k] for k in keys if k in ledger.rows]
    return Outcome(rows, len(trials), ran, skipped, wall, startup, sim_s, interrupted)
