"""Where a sweep's runs run: one interface, two executors.

``Executor``: ``run(pending, handle)`` runs every task (``sweep_task.run_task``)
and hands each row to ``handle`` as it arrives, in no promised order;
``jobs()`` says how many run at once, ``describe()`` where; ``close()`` (or
leaving its ``with``) releases it. Any exit from ``run`` (Ctrl-C, a failed
write in ``handle``) leaves nothing of the sweep running. An ``ExecutorError``
from either says the executor itself stopped (the finished rows are already
handed over).

- ``LocalPool`` (here): this process, or a pool of forked worker processes;
- ``ClusterRunner`` (orchestrator/experiments/sweep_cluster.py): a Dask
  cluster; a ``ClusterError`` is its ``ExecutorError``.

The runner (sweep_runner.py) chooses one and knows neither's insides; the
executors know nothing of the runner.
"""
from __future__ import annotations

import os
import signal
from typing import Callable

from subcdm.orchestrator.experiments.sweep_task import run_task


class ExecutorError(RuntimeError):
    """The executor cannot run (the rest of) the sweep, e.g. its scheduler is lost."""


class Executor:
    """The interface (see the module's doc); a context manager."""

    def jobs(self) -> int:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def run(self, pending: list, handle: Callable[[dict], None]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def _init_worker():
    # Ctrl-C goes to the parent only (it terminates the pool): a worker must not
    # turn it into an "interrupted" result. A worker dies with its parent.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)   # not the parent's handler: terminate() ends us
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


class LocalPool(Executor):
    """``n`` runs at once on this host: 1 in this process, more in forked
    worker processes (``imap_unordered``, one task at a time each)."""

    def __init__(self, n: int):
        self.n = max(1, int(n))

    def jobs(self) -> int:
        return self.n

    def describe(self) -> str:
        return f"{self.n} {'process' if self.n == 1 else 'processes'}"

    def run(self, pending, handle):
        if self.n == 1:
            for task in pending:
                handle(run_task(task))
            return
        import multiprocessing as mp
        pool = mp.get_context("fork").Pool(self.n, initializer=_init_worker)
        try:
            for row in pool.imap_unordered(run_task, pending, chunksize=1):
                handle(row)
            pool.close()
            pool.join()
            pool = None
        finally:
            if pool is not None:        # any exit but the end: no worker left running
                pool.terminate()
                pool.join()
