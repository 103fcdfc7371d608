"""``subcdm run``: the emulator, one OS process per robot over Zenoh."""
from __future__ import annotations

import argparse

import os
import sys
import time

from core import protocol as P
from core.config import ConfigError, build
from orchestrator.cli.run_flags import (add_run_flags, config_from_args, make_out_dir,
                                        progress_line, recording_options, save_result)
from orchestrator.observing import rerun_log as recorder

INSECURE_WARNING = (
    "subcdm run: --insecure: the run's router accepts anyone who can reach it and lets "
    "every process publish on every key (no authentication, no access control)")


def check_flags(args):
    """The flags' own errors (exit 2), before anything starts."""
    if args.run_id:
        try:
            P.root(args.run_id)
        except ValueError as exc:
            raise ConfigError(f"--run-id: {exc}") from None
    if (args.external_agents or args.external_world) and not args.connect:
        raise ConfigError("--external-agents/--external-world need --connect "
                          "tcp/HOST:7447, a router the other processes can reach (the embedded "
                          "one listens on a random loopback port)")
    if args.insecure and args.connect:
        raise ConfigError("--insecure is for the embedded router; an external router's "
                          "access control is its own config (deploy/zenoh/router.json5)")


def robot_counts(cfg, monitor, em) -> str:
    """The progress line's robots: up (answering), down (the world's count of
    the last second: scheduled faults and lost robots) and lost (the gate's
    records), not the liveliness tokens (a frozen robot keeps its token)."""
    down = monitor.down_per_s[-1] if monitor.down_per_s else 0
    text = f"robots up={cfg.robots - down} down={down}"
    lost = len({x["id"] for x in em.lost})
    return text + (f" lost={lost}" if lost else "")


def emulator_config(args):
    """The run's Config with the emulator's own flags applied."""
    cfg = config_from_args(args)
    over = {}
    if args.clock:
        over["clock"] = args.clock
    if args.speed is not None:
        over["speed"] = args.speed
    if args.start_timeout is not None:
        over["start_timeout_s"] = args.start_timeout
    if args.router:
        over["router"] = args.router
    return build({"emulator": over}, "command line", base=cfg) if over else cfg


def cmd_run(args) -> int:
    from orchestrator.deployment.external import make_emulator
    from orchestrator.observing.results import run_name
    check_flags(args)
    cfg = emulator_config(args)
    if not args.external_agents:
        from orchestrator.running.processes import check_room_for_robots
        check_room_for_robots(cfg.robots, embedded_router=not args.connect)
    name = args.name or run_name(cfg)
    make_out_dir(args.out)
    trace = os.path.join(args.out, f"{name}.trace.jsonl") if args.trace else None
    if args.insecure:
        print(INSECURE_WARNING, file=sys.stderr)

    started = time.perf_counter()

    def progress(tick, monitor):      # em: the emulator below
        wall = time.perf_counter() - started
        dm = monitor.dm_per_s[-1] if monitor.dm_per_s else 0
        share = monitor.white_dm_per_s[-1] if monitor.white_dm_per_s else None
        dm_share = "-" if share is None else f"{100 * share:.0f}%"
        progress_line(cfg, tick, dm,
                      monitor.white_all_per_s[-1] if monitor.white_all_per_s else None,
                      tick / cfg.tick_rate / max(wall, 1e-9),
                      f"  white(DM)={dm_share}  {robot_counts(cfg, monitor, em)}")

    recording = recorder.open_recording(recording_options(args, name), cfg, "emulator")
    em = make_emulator(cfg, connect=args.connect, run_id=args.run_id,
                       external_agents=args.external_agents, external_world=args.external_world,
                       secure=not args.insecure, progress=None if args.quiet else progress,
                       log_dir=args.log_dir, trace_path=trace,
                       observers=recorder.observers_of(recording))
    from orchestrator.running.emulator import RunIdInUse
    try:
        result = em.run()
    except RunIdInUse as exc:            # refused before anything of the run started
        recorder.end_recording(recording, {"status": "refused", "error": str(exc)})
        print(f"subcdm run: {exc}", file=sys.stderr)
        return 2
    save_result(result, name, args.out, recording)
    if result["status"] == "failed":
        print(f"subcdm run: {result.get('error')}", file=sys.stderr)
        return 1
    return 130 if result["status"] == "interrupted" else 0


def register(sub):
    p = sub.add_parser(
        "run", help="run the emulator: one OS process per robot over Zenoh",
        description="The emulator: a world process (pymunk, tiles), a range gate (1 m radio) "
                    "and one OS process per robot, talking only over Zenoh (embedded, "
                    "authenticated router unless --connect). Lock-step by default (same trace "
                    "as `simulate`), or --clock realtime. Writes results/<run>.json and .rrd.",
        epilog="examples:\n  subcdm run --strategy distributed --black 0.44\n"
               "  subcdm run --strategy leader --scenario faulty-robots --seed 7 --spawn\n"
               "  subcdm run --clock realtime --speed 2 --robots 50",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_flags(p)
    p.add_argument("--clock", choices=("lockstep", "realtime"))
    p.add_argument("--speed", type=float, help="realtime clock: multiple of 10 ticks/s")
    p.add_argument("--connect", help="external Zenoh router, e.g. tcp/HOST:7447 "
                                     "(default: an embedded router on a free loopback port)")
    p.add_argument("--router", choices=("orchestrator", "gate"),
                   help="where the embedded router lives (emulator.router)")
    p.add_argument("--insecure", action="store_true",
                   help="no authentication or access control on the embedded router "
                        "(default: per-run credentials and the run's ACL)")
    p.add_argument("--log-dir", help="write each child process's output here")
    p.add_argument("--run-id", help="fixed run id (the processes started elsewhere need it; "
                                    "default: a new one)")
    p.add_argument("--external-agents", action="store_true",
                   help="start no robot processes: wait for them to join (python -m agent "
                        "or agent.launcher on any host, same router and run id)")
    p.add_argument("--external-world", action="store_true",
                   help="start no world or range-gate process: wait for them to join")
    p.add_argument("--start-timeout", type=float,
                   help="seconds to wait for every process to join (emulator.start_timeout_s)")
    p.set_defaults(func=cmd_run)
