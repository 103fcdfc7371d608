"""A sweep's executors behind one interface (orchestrator/experiments/executors.py):
the local pool here, in this process and in forked workers, with real runs;
the Dask one (sweep_cluster.ClusterRunner) in tests/test_cluster.py, which
runs the same interface on a real scheduler."""
from __future__ import annotations

import os
import time

import pytest

from subcdm.orchestrator.experiments import executors
from subcdm.orchestrator.experiments.executors import Executor, ExecutorError, LocalPool
from subcdm.orchestrator.experiments.sweep_cluster import ClusterError, ClusterRunner
from subcdm.orchestrator.experiments.sweep_spec import expand, load_spec


def tasks(reps=3):
    return expand(load_spec(None, {"strategy": "leader,distributed", "robots": "6",
                                   "max_time": "4"}, {"reps": reps, "seed0": 11}))


def test_both_executors_are_the_interface():
    """Each implements every method of the interface, and the cluster's error
    is the interface's (the runner catches only ExecutorError)."""
    for cls in (LocalPool, ClusterRunner):
        assert issubclass(cls, Executor)
        for method in ("jobs", "describe", "run"):
            assert getattr(cls, method) is not getattr(Executor, method), (cls, method)
    assert issubclass(ClusterError, ExecutorError)


def test_the_local_pool_in_process_and_forked_gives_the_same_rows():
    """Real in-process runs: one process and two forked workers hand over the
    same rows (each run's trace hash), each once."""
    work = tasks()
    by = {}
    for n in (1, 2):
        rows = []
        with LocalPool(n) as pool:
            assert pool.jobs() == n
            assert pool.describe() == ("1 process" if n == 1 else "2 processes")
            pool.run(work, rows.append)
        assert sorted(r["key"] for r in rows) == sorted(t["key"] for t in work)
        assert all(r["status"] == "complete" for r in rows), [r.get("error") for r in rows]
        by[n] = {r["key"]: r["trace_sha256"] for r in rows}
    assert by[1] == by[2]


def test_a_failing_handle_leaves_no_worker_running():
    """Any exit from run() (here the store refusing a row) ends the pool:
    its forked workers are gone at once, not left to finish the sweep."""
    import multiprocessing as mp
    before = {p.pid for p in mp.active_children()}
    got = []

    def handle(row):
        got.append(row)
        raise OSError("the disk is full")
    t0 = time.perf_counter()
    with pytest.raises(OSError, match="the disk is full"):
        LocalPool(2).run(tasks(reps=10), handle)
    left = [p for p in mp.active_children() if p.pid not in before]
    assert not left, f"workers left running: {[p.pid for p in left]}"
    assert len(got) == 1
    assert time.perf_counter() - t0 < 60


def test_default_jobs_is_this_process_cores():
    assert executors.default_jobs() == len(os.sched_getaffinity(0))
