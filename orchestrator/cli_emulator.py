"""``subcdm run``: the emulator, one OS process per robot over Zenoh."""
from __future__ import annotations

import os
import sys
import time

from orchestrator.cli import config_from_args, make_out_dir, print_summary, progress_line
from core.config import build


def cmd_run(args) -> int:
    from orchestrator.deployment.external import check_flags
    from orchestrator.observing.results import run_name, write_json
    check_flags(args)
    cfg = config_from_args(args)
    em_over = {}
    if args.clock:
        em_over["clock"] = args.clock
    if args.speed is not None:
        em_over["speed"] = args.speed
    if em_over:
        cfg = build({"emulator": em_over}, "command line", base=cfg)
    if getattr(args, "start_timeout", None) is not None:   # checked now, applied by emulator_for
        build({"emulator": {"start_timeout_s": args.start_timeout}}, "command line", base=cfg)
    if not getattr(args, "external_agents", False):
        from orchestrator.running.processes import check_room_for_robots
        check_room_for_robots(cfg.robots, embedded_router=not args.connect)
    name = args.name or run_name(cfg)
    make_out_dir(args.out)
    trace = os.path.join(args.out, f"{name}.trace.jsonl") if args.trace else None

    started = time.perf_counter()

    def progress(tick, monitor, em):
        wall = time.perf_counter() - started
        dm = monitor.dm_per_s[-1] if monitor.dm_per_s else 0
        share = monitor.white_dm_per_s[-1] if monitor.white_dm_per_s else None
        dm_share = "-" if share is None else f"{100 * share:.0f}%"
        progress_line(cfg, tick, dm,
                      monitor.white_all_per_s[-1] if monitor.white_all_per_s else None,
                      tick / cfg.tick_rate / max(wall, 1e-9),
                      f"  white(DM)={dm_share}  robots alive={len(em.alive['agent'])}")

    from orchestrator.observing import rerun_log as recorder
    recording = recorder.start_recording(args, cfg, name, "emulator")
    from orchestrator.deployment.external import emulator_for   # --run-id, --external-agents/-world
    em = emulator_for(args, cfg, connect=args.connect, progress=None if args.quiet else progress,
                      log_dir=args.log_dir, trace_path=trace,
                      observers=recorder.observers_of(recording))
    result = em.run()
    result["run"] = name
    recorder.end_recording(recording, result)
    path = write_json(os.path.join(args.out, f"{name}.json"), result)
    print_summary(result, path)
    recorder.serve_recording(recording)
    if result["status"] == "failed":
        print(f"subcdm run: {result.get('error')}", file=sys.stderr)
        return 1
    return 130 if result["status"] == "interrupted" else 0


def register(sub, add_run_flags):
    p = sub.add_parser("run", help="run the emulator: one OS process per robot over Zenoh")
    add_run_flags(p)
    p.add_argument("--clock", choices=("lockstep", "realtime"))
    p.add_argument("--speed", type=float, help="realtime clock: multiple of 10 ticks/s")
    p.add_argument("--connect", help="external Zenoh router, e.g. tcp/HOST:7447 "
                                     "(default: an embedded router on a free loopback port)")
    p.add_argument("--log-dir", help="write each child process's output here")
    from orchestrator.deployment.external import add_flags
    add_flags(p)
    p.set_defaults(func=cmd_run)
