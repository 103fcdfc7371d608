"""``subcdm run``: the emulator, one OS process per robot over Zenoh."""
from __future__ import annotations

import argparse

import os
import signal
import sys
import threading
import time

from subcdm.core.processes import set_on_signal
from subcdm.core import protocol as P
from subcdm.core.config import ConfigError
from subcdm.orchestrator.cli.run_flags import (Outputs, add_run_flags, config_from_args,
                                        progress_line, recording_options, save_result)
from subcdm.orchestrator.observing import rerun_log as recorder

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
    if args.connect:
        check_endpoint(args.connect)
    if args.log_dir:
        check_log_dir(args.log_dir)
    if args.insecure and args.connect:
        raise ConfigError("--insecure is for the embedded router; an external router's "
                          "access control is its own config (deploy/zenoh/router.json5)")


def check_endpoint(connect: str) -> None:
    """``--connect`` as Zenoh reads it (a malformed one was a ZError traceback)."""
    import json
    import zenoh
    try:
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([connect]))
    except Exception:         # zenoh.ZError: the endpoint's form
        raise ConfigError(f"--connect {connect!r}: not a Zenoh endpoint "
                          f"(<protocol>/<address>, e.g. tcp/HOST:7447)") from None


def check_log_dir(path: str) -> None:
    """``--log-dir``: a directory (made if missing) that takes files."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigError(f"--log-dir {path}: is a file, not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--log-dir {path}: cannot create it ({exc.strerror})") from None
    if not os.access(path, os.W_OK):
        raise ConfigError(f"--log-dir {path}: cannot write in it")


def robot_counts(cfg, monitor, em) -> str:
    """The progress line's robots: up (answering), down (the world's count of
    the last second: scheduled faults and lost robots) and lost (the gate's
    records), not the liveliness tokens (a frozen robot keeps its token)."""
    down = monitor.down_per_s[-1] if monitor.down_per_s else 0
    text = f"robots up={cfg.robots - down} down={down}"
    lost = len({x["id"] for x in em.lost})
    return text + (f" lost={lost}" if lost else "")


def emulator_config(args):
    """The run's Config with the emulator's own flags among the flags."""
    over = {}
    if args.clock:
        over["clock"] = args.clock
    if args.speed is not None:
        over["speed"] = args.speed
    if args.start_timeout is not None:
        over["start_timeout_s"] = args.start_timeout
    if args.router:
        over["router"] = args.router
    return config_from_args(args, {"emulator": over} if over else None)


def cmd_run(args) -> int:
    from subcdm.orchestrator.running.external import make_emulator
    from subcdm.orchestrator.running.emulator import RunIdInUse
    check_flags(args)
    cfg = emulator_config(args)
    if not args.external_agents:
        from subcdm.orchestrator.running.processes import check_room_for_robots
        check_room_for_robots(cfg.robots, embedded_router=not args.connect)
    outputs = Outputs(args, cfg, "run")      # the name claimed, the result's room reserved
    name, trace = outputs.name, outputs.trace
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

    # SIGINT/SIGTERM from here on stop the run (interrupted) in every phase;
    # one that comes while the result is written lets the writing finish
    # (its status is what the run was) and the exit code says 130
    stop = threading.Event()
    old = {sig: signal.signal(sig, set_on_signal(stop))
           for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            recording = recorder.open_recording(recording_options(args, name), cfg, "emulator")
            em = make_emulator(cfg, connect=args.connect, run_id=args.run_id,
                               external_agents=args.external_agents,
                               external_world=args.external_world,
                               secure=not args.insecure,
                               progress=None if args.quiet else progress,
                               log_dir=args.log_dir, trace_path=trace,
                               observers=recorder.observers_of(recording), stop=stop)
            em.on_accepted = outputs.announce   # the rename note, once it cannot be refused
            try:
                result = em.run()
            except (ConfigError, RunIdInUse):
                # the router unreachable, or the run id live on it: nothing ran,
                # so nothing of it stays (an empty trace would also take the name)
                discard_recording(recording)
                discard_file(trace)
                raise
        except BaseException:
            outputs.abandon()
            raise
        outputs.announce()       # if it was stopped before it was accepted
        disk_problem = save_result(result, outputs, recording, "run", serve=False)
    except RunIdInUse as exc:            # refused before anything of the run started
        print(f"subcdm run: {exc}", file=sys.stderr)
        return 2
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    recorder.serve_recording(recording)
    if result["status"] == "failed":
        print(f"subcdm run: {result.get('error')}", file=sys.stderr)
        return 1
    if disk_problem:
        return 2                     # a full disk: said on stderr, the result kept if it could be
    return 130 if result["status"] == "interrupted" or stop.is_set() else 0


def discard_recording(recording):
    """Close a recording of a run that never started and remove its file."""
    if recording is None:
        return
    recording.close()
    if recording.rrd_path and os.path.exists(recording.rrd_path):
        os.remove(recording.rrd_path)


def discard_file(path):
    if path:
        try:
            os.remove(path)
        except FileNotFoundError:
            pass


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
                   help="start no robot processes: wait for them to join (python -m subcdm.agent "
                        "or subcdm.agent.launcher on any host, same router and run id)")
    p.add_argument("--external-world", action="store_true",
                   help="start no world or range-gate process: wait for them to join")
    p.add_argument("--start-timeout", type=float,
                   help="seconds to wait for every process to join (emulator.start_timeout_s)")
    p.set_defaults(func=cmd_run)
