"""Independent runs as tasks: in this process, on a local Dask cluster, or on a Dask scheduler.

``map_tasks(fn, arg_tuples, pool)`` returns ``[fn(*a) for a in arg_tuples]`` in order, whatever
the order the runs finish in; a run's seed is part of its arguments (its scenario), never of
the scheduling, so every path gives the same results (``tests/test_task_pool.py``).

* ``TaskPool(workers=1)``: serial, in this process; ``dask`` is not imported.
* ``TaskPool(workers=N)`` (default N: ``$EXOHIL_WORKERS``, else the machine's cores): a ``dask.distributed.LocalCluster``
  of N single-threaded worker processes on 127.0.0.1, started for the call and closed after it
  (embedded: nothing to start; no dashboard).
* ``TaskPool(scheduler="tcp://HOST:8786")``: the workers of an existing Dask scheduler
  (``docs/cli.md``, "Sweeps on several machines"); every worker needs ``exohil`` installed at
  the same version.

``progress(done, total)`` is called as runs finish.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass

from exohil.tools.rig.errors import UserError

MAX_WORKERS = 256
WORKERS_ENV = "EXOHIL_WORKERS"


@dataclass(frozen=True)
class TaskPool:
    workers: int | None = None          # None: the machine's cores
    scheduler: str | None = None        # address of an existing Dask scheduler

    def __post_init__(self):
        if self.workers is not None and not 1 <= self.workers <= MAX_WORKERS:
            raise UserError(f"--workers: expected an integer in [1, {MAX_WORKERS}], got {self.workers}")
        if self.scheduler is not None and "://" not in self.scheduler:
            raise UserError(f"--scheduler: expected a Dask scheduler address such as tcp://HOST:8786, "
                            f"got {self.scheduler!r}")

    @property
    def serial(self) -> bool:
        return self.scheduler is None and self.n_workers == 1

    @property
    def n_workers(self) -> int:
        return self.workers or default_workers()

    def describe(self) -> str:
        if self.scheduler:
            return f"Dask scheduler {self.scheduler}"
        return "1 worker (serial)" if self.serial else f"{self.n_workers} workers (local Dask cluster)"


def default_workers() -> int:
    """``$EXOHIL_WORKERS`` (e.g. 1 on a CI runner that must stay serial), else the machine's cores."""
    text = os.environ.get(WORKERS_ENV, "").strip()
    if not text:
        return os.cpu_count() or 1
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= MAX_WORKERS:
        raise UserError(f"{WORKERS_ENV}: expected an integer in [1, {MAX_WORKERS}], got {text!r}")
    return n


def add_pool_options(parser) -> None:
    """``--workers N`` and ``--scheduler ADDRESS``, the same on every subcommand that runs tasks."""
    parser.add_argument("--workers", type=int, metavar="N",
                        help="worker processes of a local Dask cluster (default: $EXOHIL_WORKERS, else the "
                             "machine's cores; 1: serial in this process, without Dask)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on the workers of an existing Dask scheduler, e.g. tcp://HOST:8786 "
                             "(docs/cli.md, 'Sweeps on several machines')")


def pool_from_args(args) -> TaskPool:
    return TaskPool(workers=getattr(args, "workers", None), scheduler=getattr(args, "scheduler", None))


def map_tasks(fn, arg_tuples, pool: TaskPool | None = None, progress=None, offset: int = 0,
              total: int | None = None) -> list:
    """``[fn(*a) for a in arg_tuples]`` on ``pool`` (default: a local cluster of every core);
    ``progress(done, total)`` after each run (``offset``: runs done before this batch)."""
    pool = pool or TaskPool()
    args = [tuple(a) for a in arg_tuples]
    total = total or offset + len(args)
    if pool.serial or len(args) <= 1 and pool.scheduler is None:
        results = []
        for i, a in enumerate(args, offset + 1):
            results.append(fn(*a))
            if progress:
                progress(i, total)
        return results
    return _map_dask(fn, args, pool, progress, offset, total)


def _map_dask(fn, args, pool: TaskPool, progress, offset: int, total: int) -> list:
    from distributed import Client, LocalCluster, as_completed
    cluster = None
    try:
        if pool.scheduler:
            try:
                client = Client(pool.scheduler, timeout=10)
            except OSError as e:
                raise UserError(f"--scheduler {pool.scheduler}: cannot connect ({e})") from None
        else:
            cluster = LocalCluster(n_workers=min(pool.n_workers, len(args)), threads_per_worker=1,
                                   processes=True, host="127.0.0.1", silence_logs=logging.ERROR,
                                   # no dashboard; its bare HTTP server on any free loopback port
                                   scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            client = Client(cluster)
        with client:
            futures = [client.submit(fn, *a, pure=False) for a in args]
            for done, _ in enumerate(as_completed(futures), offset + 1):
                if progress:
                    progress(done, total)
            return client.gather(futures)
    finally:
        if cluster is not None:
            cluster.close()
