"""``subcdm simulate``: the in-process engine (same controllers, world and range
gate in one process)."""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from subcdm.core.processes import set_on_signal
from subcdm.orchestrator.cli.run_flags import (Outputs, add_run_flags, config_from_args,
                                        progress_line, recording_options, save_result)
from subcdm.orchestrator.observing import rerun_log as recorder


def cmd_simulate(args) -> int:
    from subcdm.orchestrator.running.inprocess import InProcessEngine
    cfg = config_from_args(args)
    outputs = Outputs(args, cfg, "simulate")   # the name claimed, the result's room reserved
    name, trace = outputs.name, outputs.trace
    outputs.announce()                         # nothing can refuse it now

    started = time.perf_counter()

    def progress(tick, monitor):
        wall = time.perf_counter() - started
        progress_line(cfg, tick, monitor.dm_per_s[-1] if monitor.dm_per_s else 0,
                      monitor.white_all_per_s[-1] if monitor.white_all_per_s else None,
                      tick / cfg.tick_rate / max(wall, 1e-9))

    # SIGINT/SIGTERM from here on end the run at the next tick (interrupted);
    # one that comes while the result is written lets the writing finish, as
    # in `subcdm run` (SIGTERM killed the process, a second Ctrl-C lost the result)
    stop = threading.Event()
    old = {sig: signal.signal(sig, set_on_signal(stop))
           for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            recording = recorder.open_recording(recording_options(args, name), cfg,
                                                "in-process")
            engine = InProcessEngine(cfg, trace_path=trace,
                                     progress=None if args.quiet else progress,
                                     observers=recorder.observers_of(recording), stop=stop)
            result = engine.run()
        except BaseException:
            outputs.abandon()
            raise
        disk_problem = save_result(result, outputs, recording, "simulate", serve=False)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    recorder.serve_recording(recording)      # --serve-web: up until Ctrl-C, as before
    if result["status"] == "failed":     # a strategy's error at run time, named
        print(f"subcdm simulate: {result.get('error')}", file=sys.stderr)
        return 1
    if disk_problem:
        return 2                     # a full disk: said on stderr, the result kept if it could be
    return 130 if result["status"] == "interrupted" or stop.is_set() else 0


def register(sub):
    p = sub.add_parser(
        "simulate", help="run the experiment in one process (fast sweeps)",
        description="The in-process engine: the same controllers, world and range gate as "
                    "`run`, in one process (about 100x real time at 100 robots). Writes "
                    "results/<run>.json and .rrd.",
        epilog="examples:\n  subcdm simulate --strategy leader --black 0.44 --seed 7\n"
               "  subcdm simulate --strategy distributed --scenario comm-reduced --trace",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_flags(p)
    p.set_defaults(func=cmd_simulate)
