"""Running a sweep: each run in a worker process, in repetition order,
appended to the store as it finishes; a progress bar; Ctrl-C, SIGTERM and
even SIGKILL lose no finished run (a rerun resumes)."""
from __future__ import annotations

import math
import os
import signal
import sys
import time
from typing import Optional

# default_jobs: the local pool's size, also the CLI's --jobs default
from subcdm.orchestrator.experiments.executors import ExecutorError, LocalPool, default_jobs
from subcdm.orchestrator.experiments.sweep_spec import SweepSpec, expand, validate
from subcdm.orchestrator.experiments.sweep_stale import check_store
from subcdm.orchestrator.experiments.sweep_store import (JsonlWriter, StoreError, check_writable,
                                                  lock_store, read_rows, write_csv)


# --------------------------------------------------------------------- progress

def fmt_duration(s: float) -> str:
    if s is None or s != s or s == math.inf:
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class Progress:
    """A progress bar with ETA on stderr (one line per run when not a terminal)."""

    def __init__(self, total: int, already: int, stream=None, quiet: bool = False, width: int = 28):
        self.total, self.already = total, already
        self.done = 0
        self.failed = 0
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.width = width
        self.start = time.perf_counter()
        self.tty = getattr(self.stream, "isatty", lambda: False)()

    def eta(self) -> float:
        remaining = self.total - self.already - self.done - self.failed
        if self.done + self.failed == 0:
            return math.nan
        return remaining * (time.perf_counter() - self.start) / (self.done + self.failed)

    def line(self, last: str = "") -> str:
        finished = self.already + self.done
        frac = finished / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        elapsed = time.perf_counter() - self.start
        fail = f"  failed {self.failed}" if self.failed else ""
        return (f"sweep [{'#' * fill}{'.' * (self.width - fill)}] {finished}/{self.total} "
                f"{100 * frac:5.1f}%  elapsed {fmt_duration(elapsed)}  ETA {fmt_duration(self.eta())}"
                f"{fail}{'  ' + last if last else ''}")

    def show(self, last: str = ""):
        if self.quiet:
            return
        if self.tty:
            self.stream.write("\r\033[K" + self.line(last))
        else:
            self.stream.write(self.line(last) + "\n")
        self.stream.flush()

    def update(self, row: dict):
        if row.get("status") == "complete":
            self.done += 1
        else:
            self.failed += 1
        self.show(describe(row))

    def close(self):
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def describe(row: dict) -> str:
    axes = row.get("axes") or {}
    bits = [f"{k}={v}" for k, v in axes.items()]
    bits.append(f"rep {row.get('rep')}")
    status = row.get("status")
    tail = f"{row.get('wall_time_s')} s" if status == "complete" else status
    return f"last: {' '.join(bits)} ({tail})"


# ------------------------------------------------------------------------ runner

def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_sweep(spec: SweepSpec, out: str, csv_path: Optional[str] = None,
              jobs: Optional[int] = None, quiet: bool = False, stream=None,
              cluster: Optional[str] = None) -> dict:
    """Run every pending run of the sweep; returns counts (``interrupted`` is
    True after Ctrl-C or SIGTERM: the finished runs are saved, the CSV written).
    ``cluster``: a Dask scheduler address or ``local[:N]`` instead of the local
    process pool (the two executors: orchestrator/experiments/executors.py); ``cluster_error``
    then says why the cluster stopped running it, if it did (the scheduler lost);
    ``store_error``, why the store stopped taking rows (a full disk).
    The store is locked for the sweep: a second sweep on it is a StoreError
    naming the holder, and so is a store or CSV path that cannot be written."""
    from subcdm.core.config import ConfigError
    for j, what in ((jobs, "--jobs"), (spec.jobs, "sweep.jobs")):
        if j is not None and (isinstance(j, bool) or not isinstance(j, int) or j < 1):
            raise ConfigError(f"{what} must be a whole number >= 1, got {j!r}")
    if out.endswith(".gz"):
        raise StoreError(f"--out {out}: a compressed store is an archive, read only "
                         f"(gunzip it to resume it)")
    check_writable(out)
    # the CSV beside the store (the default) summarises the whole store, which
    # several sweeps may have grown (it held the last sweep's rows alone, so a
    # store of 1320 runs had a summary of 160); --csv PATH: this sweep's rows
    whole_store = not csv_path
    csv_path = csv_path or os.path.splitext(out)[0] + ".csv"
    check_writable(csv_path, "--csv")
    lock = lock_store(out)
    try:
        return _run_locked(spec, out, csv_path, jobs, quiet, stream or sys.stderr, cluster,
                           whole_store)
    finally:
        lock.release()


def _run_locked(spec, out, csv_path, jobs, quiet, stream, cluster, whole_store=False) -> dict:
    tasks = expand(spec)
    strategies = validate(tasks, this_host=cluster is None)
    existing = read_rows(out, repair=True)
    check_store(tasks, existing, out)       # no finished row made by other defaults is reused
    done_keys = {r.get("key") for r in existing if r.get("status") == "complete"}
    wanted = {t["key"] for t in tasks}
    pending = [t for t in tasks if t["key"] not in done_keys]
    already = len(tasks) - len(pending)
    if cluster is not None and pending:
        # connect (or start the local cluster) before anything is written: no
        # scheduler, no worker or no emulator worker is a ClusterError here
        from subcdm.orchestrator.experiments.sweep_cluster import ClusterRunner  # Dask when used
        runner = ClusterRunner(cluster, spec.engine, stream, quiet,
                               strategies=strategies).__enter__()
    else:
        jobs = jobs or spec.jobs or default_jobs()
        if spec.engine == "emulator":
            jobs = 1
        runner = LocalPool(min(jobs, len(pending) or 1))
    try:
        jobs = runner.jobs()
        where = f"on {runner.describe()}"
    except BaseException:
        runner.close()
        raise
    if not quiet:
        stream.write(f"sweep: {len(tasks)} runs ({len(spec.settings)} settings, axes: "
                     f"{', '.join(spec.axes) or 'none'}; {spec.n_reps} reps), "
                     f"{already} already in {out}, {len(pending)} to run {where} "
                     f"({spec.engine})\n")
        stream.flush()
    progress = Progress(len(tasks), already, stream, quiet)
    writer = JsonlWriter(out)
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    failed = []
    interrupted = False
    cluster_error = None
    store_error = None
    start = time.perf_counter()

    def handle(row):
        if row.get("status") == "complete":
            writer.append(row)
        elif row.get("status") == "interrupted":
            raise KeyboardInterrupt
        else:
            failed.append(row)
            stream.write(f"\nsweep: run {row['key']} ({describe(row)}) failed: "
                         f"{row.get('error')}\n")
        progress.update(row)

    try:
        progress.show()
        runner.run(pending, handle)
    except KeyboardInterrupt:
        interrupted = True
    except ExecutorError as exc:        # the cluster stopped running it (a ClusterError)
        cluster_error = str(exc)
    except StoreError as exc:           # the store takes no more rows (a full disk)
        store_error = str(exc)
    finally:
        runner.close()
        writer.close()
        progress.close()
        signal.signal(signal.SIGTERM, old_term)
    rows = [r for r in read_rows(out) if r.get("status") == "complete"]
    mine = [r for r in rows if r.get("key") in wanted]
    try:
        write_csv(rows if whole_store else mine, csv_path)
    except StoreError as exc:
        store_error = f"{store_error}; {exc}" if store_error else str(exc)
    summary = {"runs": len(tasks), "done": len({r['key'] for r in mine}),
               "ran": progress.done, "failed": len(failed), "failed_rows": failed,
               "skipped": already,
               "wall_time_s": round(time.perf_counter() - start, 2), "jsonl": out,
               "csv": csv_path, "jobs": jobs, "interrupted": interrupted,
               "cluster": cluster, "cluster_error": cluster_error, "store_error": store_error}
    if not quiet:
        stream.write(f"sweep: {summary['ran']} run, {summary['skipped']} skipped (done before), "
                     f"{summary['failed']} failed; {summary['done']}/{summary['runs']} in {out}; "
                     f"{summary['wall_time_s']} s wall; summary {csv_path}\n")
        if interrupted:
            stream.write("sweep: interrupted; rerun the same command to resume\n")
    if cluster_error:                   # said even when quiet: the sweep did not finish
        stream.write(f"sweep: {cluster_error}\n")
    if store_error:
        stream.write(f"sweep: {store_error}\n")
    stream.flush()
    return summary
