"""The flags ``subcdm run`` and ``subcdm simulate`` share, and what they become:
a checked Config, the recording options, the results directory."""
from __future__ import annotations

import argparse
import os
import sys
from typing import Optional

from subcdm.core.config import PROFILES, STRATEGIES, ConfigError, layered
from subcdm.orchestrator.observing import rerun_log
from subcdm.orchestrator.observing.rerun_log import RecordingOptions

RUN_FLAGS = (  # flag -> config key
    ("strategy", "strategy"), ("black", "black"), ("robots", "robots"), ("seed", "seed"),
    ("max_time", "max_time"), ("profile", "profile"), ("leader_id", "leader_id"),
)


def add_run_flags(p: argparse.ArgumentParser):
    p.add_argument("--config", help="TOML file with any config keys (flags override it)")
    p.add_argument("--strategy", metavar="STRATEGY",
                   help=f"{', '.join(STRATEGIES)}, an installed plugin's name (entry points "
                        f"subcdm.strategies) or module:Class")
    p.add_argument("--black", type=float, help="black tile fraction, e.g. 0.44")
    p.add_argument("--robots", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--max-time", dest="max_time", type=float, help="simulated seconds")
    p.add_argument("--profile", choices=PROFILES)
    p.add_argument("--scenario", help="built-in scenario name (see `subcdm scenarios`) or a TOML file")
    p.add_argument("--leader-id", dest="leader_id", type=int)
    p.add_argument("--out", default="results", help="directory for <run>.json")
    p.add_argument("--name", help="run name (default: strategy-bBLACK-nROBOTS-sSEED[-SCENARIO]-ENGINE, "
                        "ENGINE in-process or emulator)")
    p.add_argument("--trace", action="store_true", help="also write <run>.trace.jsonl")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    add_recording_flags(p)   # --spawn, --rerun-connect, --serve-web, --rrd, --no-rrd


def config_from_args(args, extra: Optional[dict] = None):
    """The run's checked Config: the profile, the config file, the scenario,
    then the flags (and ``extra``: a command's own flags in the TOML layout,
    e.g. run's [emulator] ones), layered and checked by core/config.layered."""
    flags = {key: getattr(args, flag) for flag, key in RUN_FLAGS
             if getattr(args, flag, None) is not None}
    flags.update(extra or {})
    scenario = getattr(args, "scenario", None)
    if scenario:
        from subcdm.orchestrator.experiments.scenarios import path_of
        scenario = path_of(scenario)
    return layered(args.config, scenario, [(flags, "command line")])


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
    rrd = result.get("recording")
    if rrd:
        # the viewer that ships with rerun-sdk, next to this interpreter
        viewer = os.path.join(os.path.dirname(sys.executable), "rerun")
        rel = os.path.relpath(rrd)
        print(f"open the recording: {viewer if os.path.exists(viewer) else 'rerun'} "
              f"{rrd if rel.startswith('..') else rel}")
    print(path)             # the last line: scripts read the result's path from it


class Outputs:
    """A run's files in ``--out``, settled before the run starts: the name
    claimed (``<name>-2`` if that name is taken, said on stderr), the result's
    room reserved, an explicit ``--rrd`` checked."""

    def __init__(self, args, cfg, command: str):
        from subcdm.orchestrator.observing.results import ResultFile, RunClaim, check_name, reserve_size
        from subcdm.orchestrator.observing.results import run_name
        engine = "emulator" if command == "run" else "in-process"
        name = (check_name(args.name) if args.name
                else run_name(cfg, engine, getattr(args, "scenario", None)))
        check_rerun_connect(args.rerun_connect)
        if args.rrd and not args.no_rrd:
            check_rrd_path(args.rrd)
        make_out_dir(args.out)
        self.out = args.out
        self.rrd_lock = None
        if args.rrd and not args.no_rrd:     # two runs on one --rrd would mix in it
            from subcdm.orchestrator.observing.locks import FileLock, LockHeld
            d, base = os.path.split(os.path.abspath(args.rrd))
            try:
                self.rrd_lock = FileLock(os.path.join(d, f".{base}.lock")).acquire()
            except LockHeld as exc:
                raise ConfigError(f"--rrd {args.rrd}: another run is writing it "
                                  f"({exc.holder})") from None
            except OSError as exc:
                raise ConfigError(f"--rrd {args.rrd}: cannot write there "
                                  f"({exc.strerror})") from None
        try:
            self.claim = RunClaim(args.out, name)
        except BaseException:
            self.release_rrd()
            raise
        self.name = self.claim.name
        self.command = command
        self.announced = False
        self.trace = os.path.join(args.out, f"{self.name}.trace.jsonl") if args.trace else None
        try:
            self.result_file = ResultFile(os.path.join(args.out, f"{self.name}.json"),
                                          reserve_size(cfg))
        except BaseException:
            self.claim.release()
            self.release_rrd()
            raise

    def announce(self) -> None:
        """Say on stderr that the name was taken and this run got ``-2``;
        called once the run starts, so a run refused before it starts says
        only why (one line), and its note is said once."""
        if self.claim.renamed and not self.announced:
            self.announced = True
            print(f"subcdm {self.command}: {self.claim.note()}", file=sys.stderr)

    def release_rrd(self) -> None:
        if self.rrd_lock is not None:
            self.rrd_lock.release()
            self.rrd_lock = None

    def abandon(self) -> None:
        """The run raised: no temporary file and no claim left behind."""
        self.result_file.discard()
        self.claim.release()
        self.release_rrd()


def save_result(result, outputs: "Outputs", recording, command: str = "run",
                serve: bool = True) -> Optional[str]:
    """The end of `run` and `simulate`: the result named, the recording closed
    with it, ``<out>/<name>.json`` written (into the room reserved before the
    run), the summary printed and (with ``serve``) the recording served if
    asked. Returns the one-line problem if the recording or the result is not
    whole where it was asked to go (a full disk), after saying it on stderr
    (the caller exits 2)."""
    result["run"] = outputs.name
    problems = [result.get("trace_error"), rerun_log.end_recording(recording, result)]
    if problems[1]:
        result["recording_error"] = problems[1]
    path, problem = outputs.result_file.write(result)
    problems.append(problem)
    outputs.claim.release()
    outputs.release_rrd()
    print_summary(result, path or "(result not written)")
    problem = "; ".join(p for p in problems if p)
    if problem:
        print(f"subcdm {command}: {problem}", file=sys.stderr)
    if serve:
        rerun_log.serve_recording(recording)
    return problem or None


def check_rrd_path(path: str) -> None:
    """An explicit ``--rrd``: its directory exists and takes files (or the
    run would record nowhere and say it did)."""
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise ConfigError(f"--rrd {path}: is a directory (give the .rrd file's path)")
    if not os.path.isdir(parent):
        raise ConfigError(f"--rrd {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"--rrd {path}: cannot write in {parent}")


def check_rerun_connect(url: Optional[str]) -> None:
    if url and not url.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        raise ConfigError(f"--rerun-connect {url!r}: expected a viewer's URL, "
                          f"rerun+http://HOST:PORT/proxy")


def add_recording_flags(p):
    """The recording flags of ``subcdm run`` and ``subcdm simulate``."""
    g = p.add_argument_group("Rerun recording and live view")
    g.add_argument("--spawn", action="store_true", help="spawn the native Rerun viewer and stream to it")
    g.add_argument("--rerun-connect", dest="rerun_connect", metavar="URL",
                   help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    g.add_argument("--serve-web", dest="serve_web", action="store_true",
                   help="serve the run over gRPC to Rerun's web viewer (kept up after the run "
                        "until Ctrl-C), on loopback only unless --web-bind says otherwise")
    g.add_argument("--web-bind", dest="web_bind", default="127.0.0.1", metavar="ADDR",
                   help="address --serve-web listens on (default 127.0.0.1; 0.0.0.0 = every "
                        "interface: anyone who can reach this host sees the run)")
    g.add_argument("--rrd", metavar="PATH", help="save the recording here "
                   "(default: <out>/<run>.rrd next to the result)")
    g.add_argument("--no-rrd", dest="no_rrd", action="store_true", help="do not save a recording")
    g.add_argument("--rerun-links", dest="rerun_links", action="store_true",
                   help="also draw a link between every two robots within radio range")




def recording_options(args, name: str) -> RecordingOptions:
    """The recording flags as plain values; by default the recording is
    saved as ``<out>/<run>.rrd`` next to the result."""
    rrd = None if args.no_rrd else (args.rrd or os.path.join(args.out, f"{name}.rrd"))
    return RecordingOptions(rrd=rrd, spawn=args.spawn, connect_url=args.rerun_connect,
                            serve_web=args.serve_web, web_bind=args.web_bind,
                            links=args.rerun_links)
