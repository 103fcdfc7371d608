"""One run of a sweep, wherever it runs (a local worker process or a Dask
worker: orchestrator/experiments/executors.py): the task's config, the
engine, the coverage observer, and the row for the store; a run that fails
is a failed row, not an exception."""
from __future__ import annotations

import time
import traceback

from subcdm.orchestrator.experiments.sweep_spec import config_for, fixed_s_of


def _head(task: dict) -> dict:
    head = {k: task[k] for k in ("key", "rep", "root_seed")}
    head["scenario"] = task["point"].get("scenario")
    head["axes"] = task["axes"]
    head["point"] = task["point"]
    return head


def failed_row(task: dict, error: str, tb: str = "") -> dict:
    """The row of a run that failed (reported, not recorded: a rerun retries it)."""
    row = _head(task)
    row.update({"status": "failed", "error": error, "traceback": tb, "seed": task["seed"]})
    return row


def run_task(task: dict) -> dict:
    """One run (in a worker): the result dict with the sweep's fields, or a
    row with status "failed" and the error."""
    head = _head(task)
    try:
        cfg = config_for(task)
        if task["engine"] == "emulator":
            # on the host that runs it (a cluster worker may not be the host that
            # validated the sweep); it also raises this process's open-file limit
            # to what the embedded router needs
            from subcdm.orchestrator.running.processes import check_room_for_robots
            check_room_for_robots(cfg.robots)
        observers = []
        acc = None
        if task.get("coverage"):
            from subcdm.orchestrator.observing.coverage import CoverageAccumulator
            acc = CoverageAccumulator(cfg, cells=task["coverage"]["cells"],
                                      window_s=task["coverage"]["window_s"])
            observers.append(acc)
        cpu0 = time.process_time()
        if task["engine"] == "emulator":
            from subcdm.orchestrator.running.emulator import Emulator
            result = Emulator(cfg, observers=observers).run()
        else:
            from subcdm.orchestrator.running.inprocess import InProcessEngine
            result = InProcessEngine(cfg, observers=observers).run()
        row = dict(head)
        row.update(result)
        row["cpu_time_s"] = round(time.process_time() - cpu0, 3)   # this process only
        if acc is not None:
            row["coverage"] = acc.result()
            row["moran_i"] = row["coverage"]["moran_i"]
        row["fixed_s"] = fixed_s_of(row)
        return row
    except KeyboardInterrupt:
        raise
    except Exception as exc:   # a failed run is reported, not recorded: a rerun retries it
        return failed_row(task, f"{type(exc).__name__}: {exc}", traceback.format_exc())
