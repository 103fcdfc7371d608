"""``subcdm``: the orchestrator's command line."""
from __future__ import annotations

import argparse
import os
import sys
import time

from agent.controllers import STRATEGIES
from core.config import PROFILES, ConfigError, build, check, load

RUN_FLAGS = (  # flag -> config key
    ("strategy", "strategy"), ("black", "black"), ("robots", "robots"), ("seed", "seed"),
    ("max_time", "max_time"), ("profile", "profile"), ("leader_id", "leader_id"),
)


def add_run_flags(p: argparse.ArgumentParser):
    p.add_argument("--config", help="TOML file with any config keys (flags override it)")
    p.add_argument("--strategy", choices=STRATEGIES)
    p.add_argument("--black", type=float, help="black tile fraction, e.g. 0.44")
    p.add_argument("--robots", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--max-time", dest="max_time", type=float, help="simulated seconds")
    p.add_argument("--profile", choices=PROFILES)
    p.add_argument("--scenario", help="built-in scenario name (see `subcdm scenarios`) or a TOML file")
    p.add_argument("--leader-id", dest="leader_id", type=int)
    p.add_argument("--out", default="results", help="directory for <run>.json")
    p.add_argument("--name", help="run name (default: strategy-bBLACK-nROBOTS-sSEED)")
    p.add_argument("--trace", action="store_true", help="also write <run>.trace.jsonl")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    from orchestrator.observing.rerun_log import add_recording_flags
    add_recording_flags(p)   # --spawn, --rerun-connect, --serve-web, --rrd, --no-rrd


def config_from_args(args):
    """Profile, then the config file, then the scenario, then the flags."""
    overrides = {key: getattr(args, flag) for flag, key in RUN_FLAGS
                 if getattr(args, flag, None) is not None}
    # only the last layer is checked as a whole (a file's arena may be too
    # small for the default robots and right for the --robots given with it)
    cfg = load(args.config, {"profile": overrides["profile"]} if "profile" in overrides else None,
               partial=True)
    sources = [args.config] if args.config else []
    if getattr(args, "scenario", None):
        from orchestrator.experiments.scenarios import apply_scenario, path_of
        cfg = apply_scenario(cfg, args.scenario, partial=True)
        sources.append(path_of(args.scenario))
    rest = {k: v for k, v in overrides.items() if k != "profile"}
    if rest or "profile" in overrides:
        cfg = build(rest, "command line", base=cfg, partial=True)
        sources.append("command line")
    return check(cfg, " and ".join(sources) or "the defaults")


def make_out_dir(path: str) -> None:
    """``--out``, created if missing; a clear error (exit 2) if it cannot be."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {path}: cannot create the results directory "
                          f"({exc.strerror})") from None


def progress_line(cfg, tick, dm, white_all, rtf, extra=""):
    t = tick / cfg.tick_rate
    white = "-" if white_all is None else f"{100 * white_all:4.0f}%"
    line = (f"\r t={t:7.1f}s/{cfg.max_time:.0f}s  DM robots={dm:4d}  white(all)={white}"
            f"  x{rtf:6.1f} real time{extra}")
    sys.stderr.write(line)
    sys.stderr.flush()


def print_summary(result, path):
    sys.stderr.write("\n")
    d = result["decision"]
    colour = {0: "black", 1: "white", None: "none"}[d]
    print(f"decision: {colour}  correct: {result['correct']}  "
          f"time: {result['decision_time_s']} s  DM robots (steady): {result['dm_robots_steady']}  "
          f"simulated: {result['sim_time_s']} s in {result['wall_time_s']} s wall  "
          f"[{result['status']}]")
    print(path)


def cmd_simulate(args) -> int:
    from orchestrator.running.inprocess import InProcessEngine
    from orchestrator.observing.results import run_name, write_json
    cfg = config_from_args(args)
    name = args.name or run_name(cfg)
    make_out_dir(args.out)
    trace = os.path.join(args.out, f"{name}.trace.jsonl") if args.trace else None

    started = time.perf_counter()

    def progress(tick, monitor):
        wall = time.perf_counter() - started
        progress_line(cfg, tick, monitor.dm_per_s[-1] if monitor.dm_per_s else 0,
                      monitor.white_all_per_s[-1] if monitor.white_all_per_s else None,
                      tick / cfg.tick_rate / max(wall, 1e-9))

    from orchestrator.observing import rerun_log as recorder
    recording = recorder.start_recording(args, cfg, name, "in-process")
    engine = InProcessEngine(cfg, trace_path=trace, progress=None if args.quiet else progress,
                             observers=recorder.observers_of(recording))
    result = engine.run()
    result["run"] = name
    recorder.end_recording(recording, result)
    path = write_json(os.path.join(args.out, f"{name}.json"), result)
    print_summary(result, path)
    recorder.serve_recording(recording)
    return 130 if result["status"] == "interrupted" else 0


def cmd_scenarios(args) -> int:
    from orchestrator.experiments.scenarios import builtin
    for name, (path, text) in builtin().items():
        print(f"{name:16s} {text}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="subcdm", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run the experiment in one process (fast sweeps)")
    add_run_flags(sim)
    sim.set_defaults(func=cmd_simulate)
    sc = sub.add_parser("scenarios", help="list the built-in robustness scenarios")
    sc.set_defaults(func=cmd_scenarios)
    from orchestrator.experiments import sweep
    from orchestrator.reports import figures as report
    sweep.register(sub)
    report.register(sub)
    try:
        from orchestrator import cli_emulator
        cli_emulator.register(sub, add_run_flags)
    except ImportError as exc:  # pragma: no cover - during development only
        if "cli_emulator" not in str(exc):
            raise
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
    except ConfigError as exc:
        print(f"subcdm: config error: {exc}", file=sys.stderr)
        return 2
    if argv is None and args.command == "run":
        # The program itself (not a caller of main): the result is written and
        # every child reaped, so skip the interpreter's teardown of Zenoh,
        # Rerun and pyarrow, which took 0.5-0.9 s of the 3 s stop budget on a
        # loaded machine (measured at 100 robots).
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
