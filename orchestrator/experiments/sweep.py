"""``subcdm sweep``: many runs over axes, in parallel, resumable.

Every list-valued setting is an axis (as in Mesa's batch runner); the runs are
the Cartesian product of the axes times the repetitions. A setting is any
config key (``black``, ``strategy``, ``robots``, ``leader.fixed_s``, ...), plus
``scenario`` (a built-in name or a TOML file) and ``fixed_s`` (sets both
``leader.fixed_s`` and ``distributed.fixed_s``). Values come from a sweep TOML
(the layout of a config file, where any value may be a list, or a range
string "0.34:0.48:0.02", stop inclusive) and/or from flags
(``--black 0.34:0.48:0.02``, ``--strategy leader,distributed,swarm``,
``--set leader.fixed_s=1:10``); a flag replaces the file's value of its key.

Seeds: repetition r of every point runs with seed ``derive_seed(seed0, "sweep/rep/r")``
(mod 2^31), so all points share the same seed per repetition (common random
numbers), and the seed and rep are recorded in each row. ``seeds = [...]``
gives explicit seeds instead.

Each finished run is appended at once to the JSONL file (one line, flushed and
fsync'ed) with its run key: a hash of its settings, seed, engine and coverage
options. A rerun skips the keys already there, so an interrupted sweep loses
no finished run and resumes where it stopped. A summary CSV (one row per run)
is written at the end.

The sweep TOML's own options live in a ``[sweep]`` table::

    strategy = ["leader", "distributed", "swarm"]
    black = "0.34:0.48:0.02"
    robots = 100
    [sweep]
    reps = 20         # repetitions per point
    seed0 = 1         # root seed
    coverage = false  # record DM-robot coverage (orchestrator/observing/coverage.py)
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import signal
import sys
import time
import tomllib
import traceback
from typing import Optional

from core.config import SECTIONS, TOP_LEVEL, Config, ConfigError, build

SPECIAL = ("scenario", "fixed_s")
SWEEP_OPTIONS = {"reps": 1, "seed0": 1, "seeds": None, "coverage": False,
                 "coverage_cells": 40, "coverage_window_s": 500.0, "engine": "in-process",
                 "jobs": None}
ENGINES = ("in-process", "emulator")
CSV_FIELDS = ("key", "rep", "seed", "root_seed", "scenario", "strategy", "black",
              "black_white_ratio", "robots", "fixed_s", "decision", "correct",
              "decision_time_s", "dm_robots_steady", "final_s", "sim_time_s", "wall_time_s",
              "cpu_time_s", "status", "engine", "moran_i", "trace_sha256")
_RANGE = re.compile(r"^\s*(-?[\d.eE+-]+)\s*:\s*(-?[\d.eE+-]+)\s*(?::\s*(-?[\d.eE+-]+)\s*)?$")


# ----------------------------------------------------------------- values and axes

def default_of(key: str):
    """The default value of a dotted config key (its type types the sweep values),
    or None if the key is not a config key (yet)."""
    cfg = Config()
    if "." not in key:
        if key == "tick_rate":
            return cfg.controller.tick_rate
        return getattr(cfg, key, None) if key in TOP_LEVEL else None
    section, name = key.split(".", 1)
    if section not in SECTIONS:
        return None
    obj = cfg
    for attr in SECTIONS[section][0]:
        obj = getattr(obj, attr)
    return getattr(obj, name, None)


def _literal(text: str):
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    return t


def frange(start: float, stop: float, step: float) -> list:
    """start, start+step, ... up to stop inclusive (rounded to 10 digits)."""
    if step == 0 or (stop - start) / step < 0:
        raise ConfigError(f"bad range {start}:{stop}:{step}")
    n = int(math.floor((stop - start) / step + 1e-9))
    return [round(start + i * step, 10) for i in range(n + 1)]


def _coerce(key: str, value):
    """A value typed like the key's default (so 1 and 1.0 give the same run key)."""
    default = default_of("leader.fixed_s" if key == "fixed_s" else key)
    if isinstance(default, bool) or isinstance(value, bool):
        return value
    if isinstance(default, float) and isinstance(value, int):
        return float(value)
    if isinstance(value, float):
        return round(value, 10)
    return value


def parse_values(key: str, value) -> list:
    """The list of values of one setting: a list, a range string
    "start:stop[:step]" (stop inclusive; step 1 if omitted), a comma list
    string (from a flag), or one value. Strings are typed (int, float, bool)
    unless the key holds strings (strategy, profile, scenario, ...)."""
    text_key = key == "scenario" or isinstance(default_of(key), str)
    if isinstance(value, list):
        items = list(value)
    elif isinstance(value, str) and not text_key and _RANGE.match(value):
        a, b, c = _RANGE.match(value).groups()
        parts = [_literal(a), _literal(b), _literal(c) if c else 1]
        if all(isinstance(p, int) for p in parts):
            if parts[2] == 0:
                raise ConfigError(f"{key!r}: bad range {value!r}")
            items = list(range(parts[0], parts[1] + (1 if parts[2] > 0 else -1), parts[2]))
        else:
            items = frange(*map(float, parts))
        if not items:
            raise ConfigError(f"{key!r}: empty range {value!r}")
    elif isinstance(value, str):
        items = [v.strip() for v in value.split(",") if v.strip()]
        if not text_key:
            items = [_literal(v) for v in items]
    else:
        items = [value]
    if not items:
        raise ConfigError(f"{key!r}: no values")
    out = []
    for v in items:
        v = _coerce(key, v)
        if v not in out:
            out.append(v)
    return out


def flatten(data: dict, prefix: str = "") -> dict:
    """TOML layout -> {dotted key: value}."""
    out = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def unflatten(flat: dict) -> dict:
    out = {}
    for k, v in flat.items():
        if "." in k:
            section, name = k.split(".", 1)
            out.setdefault(section, {})[name] = v
        else:
            out[k] = v
    return out


@dataclasses.dataclass
class SweepSpec:
    settings: dict                 # dotted key -> list of values (len > 1: an axis)
    reps: int = 1
    seed0: int = 1
    seeds: Optional[list] = None
    coverage: bool = False
    coverage_cells: int = 40
    coverage_window_s: float = 500.0
    engine: str = "in-process"
    jobs: Optional[int] = None

    @property
    def axes(self) -> list:
        return [k for k, v in self.settings.items() if len(v) > 1]

    def seed_of(self, rep: int) -> int:
        if self.seeds is not None:
            return int(self.seeds[rep])
        return rep_seed(self.seed0, rep)

    @property
    def n_reps(self) -> int:
        return len(self.seeds) if self.seeds is not None else self.reps


def rep_seed(root: int, rep: int) -> int:
    from core.seeding import derive_seed
    return derive_seed(root, f"sweep/rep/{rep}") % (2 ** 31)


def load_spec(path: Optional[str] = None, overrides: Optional[dict] = None,
              options: Optional[dict] = None) -> SweepSpec:
    """The sweep TOML (optional), then flag settings (dotted key -> raw value)
    and flag options (reps, seed0, ...) on top."""
    data = {}
    if path:
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"sweep file not found: {path}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    opts = dict(SWEEP_OPTIONS)
    sweep_table = data.pop("sweep", {}) or {}
    for k, v in sweep_table.items():
        if k not in SWEEP_OPTIONS:
            raise ConfigError(f"unknown key 'sweep.{k}' in {path}; known: {', '.join(SWEEP_OPTIONS)}")
        opts[k] = v
    for k, v in (options or {}).items():
        if v is not None:
            opts[k] = v
    raw = flatten(data)
    raw.update(overrides or {})
    settings = {k: parse_values(k, v) for k, v in raw.items()}
    if opts["engine"] not in ENGINES:
        raise ConfigError(f"engine must be one of {', '.join(ENGINES)}, got {opts['engine']!r}")
    if opts["seeds"] is not None:
        opts["seeds"] = [int(s) for s in parse_values("seed", opts["seeds"])]
    if "seed" in settings:
        raise ConfigError("'seed' is set per run from 'seed0' and the repetition; "
                          "use --seed0/--reps or --seeds (sweep.seeds) instead")
    if int(opts["reps"]) < 1:
        raise ConfigError(f"reps must be >= 1, got {opts['reps']}")
    spec = SweepSpec(settings=settings, reps=int(opts["reps"]), seed0=int(opts["seed0"]),
                     seeds=opts["seeds"], coverage=bool(opts["coverage"]),
                     coverage_cells=int(opts["coverage_cells"]),
                     coverage_window_s=float(opts["coverage_window_s"]),
                     engine=opts["engine"], jobs=opts["jobs"])
    return spec


# ------------------------------------------------------------------------ runs

def canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def run_key(point: dict, seed: int, engine: str, coverage: Optional[dict]) -> str:
    body = {"point": point, "seed": int(seed), "engine": engine}
    if coverage:
        body["coverage"] = coverage
    return hashlib.sha256(canonical(body).encode()).hexdigest()[:16]


def expand(spec: SweepSpec) -> list:
    """Every run of the sweep, repetition-major (all points of rep 0 first, so an
    interrupted sweep has whole repetitions), one dict per run."""
    keys = list(spec.settings)
    combos = [dict(zip(keys, values))
              for values in itertools.product(*(spec.settings[k] for k in keys))]
    axes = spec.axes
    cov = ({"cells": spec.coverage_cells, "window_s": spec.coverage_window_s}
           if spec.coverage else None)
    tasks, seen = [], set()
    for rep in range(spec.n_reps):
        seed = spec.seed_of(rep)
        for point in combos:
            key = run_key(point, seed, spec.engine, cov)
            if key in seen:
                continue
            seen.add(key)
            tasks.append({"key": key, "rep": rep, "seed": seed, "root_seed": spec.seed0
                          if spec.seeds is None else None,
                          "point": point, "axes": {k: point[k] for k in axes},
                          "engine": spec.engine, "coverage": cov})
    return tasks


def config_for(task: dict):
    """Profile, then the scenario, then the point's settings, then the seed
    (the order of `subcdm simulate`: a setting overrides the scenario)."""
    point = dict(task["point"])
    scenario = point.pop("scenario", None)
    fixed_s = point.pop("fixed_s", None)
    if fixed_s is not None:
        point.setdefault("leader.fixed_s", fixed_s)
        point.setdefault("distributed.fixed_s", fixed_s)
    profile = point.pop("profile", None)
    cfg = build({"profile": profile}, "sweep") if profile else Config()
    if scenario:
        from orchestrator.experiments.scenarios import apply_scenario
        cfg = apply_scenario(cfg, scenario)
    data = unflatten(point)
    data["seed"] = int(task["seed"])
    return build(data, "sweep", base=cfg)


def validate(tasks: list):
    """Build the config of every distinct point once: a bad setting or scenario
    fails before any run starts (ConfigError naming the key)."""
    seen = set()
    for t in tasks:
        k = canonical(t["point"])
        if k not in seen:
            seen.add(k)
            cfg = config_for(t)
            if t["engine"] == "emulator":     # one robot process each, on this host
                from orchestrator.running.processes import check_room_for_robots
                check_room_for_robots(cfg.robots)


def fixed_s_of(row: dict) -> int:
    """The run's fixed s (0 = adaptive), from its config or its settings."""
    ctrl = (row.get("config") or {}).get("controller") or {}
    strategy = row.get("strategy")
    if strategy in ("leader", "distributed"):
        v = (ctrl.get(strategy) or {}).get("fixed_s")
        if v is not None:
            return int(v)
    point = row.get("point") or {}
    for k in (f"{strategy}.fixed_s", "fixed_s"):
        if point.get(k) is not None:
            return int(point[k])
    return 0


def run_task(task: dict) -> dict:
    """One run (in a worker): the result dict with the sweep's fields, or a
    row with status "failed" and the error."""
    head = {k: task[k] for k in ("key", "rep", "root_seed")}
    head["scenario"] = task["point"].get("scenario")
    head["axes"] = task["axes"]
    head["point"] = task["point"]
    try:
        cfg = config_for(task)
        observers = []
        acc = None
        if task.get("coverage"):
            from orchestrator.observing.coverage import CoverageAccumulator
            acc = CoverageAccumulator(cfg, cells=task["coverage"]["cells"],
                                      window_s=task["coverage"]["window_s"])
            observers.append(acc)
        cpu0 = time.process_time()
        if task["engine"] == "emulator":
            from orchestrator.running.emulator import Emulator
            result = Emulator(cfg, observers=observers).run()
        else:
            from orchestrator.running.inprocess import InProcessEngine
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
        row = dict(head)
        row.update({"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc(), "seed": task["seed"]})
        return row


# ---------------------------------------------------------------------- storage

def read_rows(path: str, repair: bool = False) -> list:
    """The rows of a results JSONL (or .jsonl.gz). A torn last line (a writer killed mid-line)
    is skipped, and with ``repair`` cut off the file, so appending goes on at a
    line boundary. A bad line inside the file is skipped."""
    if not os.path.exists(path):
        return []
    if path.endswith(".gz"):                 # an archived sweep (read only)
        import gzip
        with gzip.open(path, "rb") as fh:
            data = fh.read()
        repair = False
    else:
        with open(path, "rb") as fh:
            data = fh.read()
    lines = data.split(b"\n")
    rows = []
    for line in lines[:-1]:
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    tail = lines[-1]
    if tail.strip():
        try:
            rows.append(json.loads(tail))
            if repair:                      # whole, only its newline is missing
                with open(path, "ab") as fh:
                    fh.write(b"\n")
        except json.JSONDecodeError:
            if repair:
                with open(path, "r+b") as fh:
                    fh.truncate(len(data) - len(tail))
    return rows


class JsonlWriter:
    def __init__(self, path: str):
        os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
        self.fh = open(path, "a", encoding="utf-8")

    def append(self, row: dict):
        self.fh.write(json.dumps(row, separators=(",", ":")) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self):
        self.fh.close()


def black_white_ratio(black) -> Optional[float]:
    if black is None or black >= 1:
        return None
    return round(black / (1 - black), 4)


def csv_row(row: dict, axis_keys: list) -> dict:
    out = {k: row.get(k) for k in CSV_FIELDS}
    out["black_white_ratio"] = black_white_ratio(row.get("black"))
    out["fixed_s"] = fixed_s_of(row)
    out["scenario"] = row.get("scenario") or "baseline"
    for k in axis_keys:
        out[f"axis:{k}"] = (row.get("axes") or {}).get(k)
    return out


def write_csv(rows: list, path: str) -> str:
    axis_keys = []
    for r in rows:
        for k in (r.get("axes") or {}):
            if k not in axis_keys:
                axis_keys.append(k)
    fields = list(CSV_FIELDS) + [f"axis:{k}" for k in axis_keys]
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow(csv_row(r, axis_keys))
    os.replace(tmp, path)
    return path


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


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def run_sweep(spec: SweepSpec, out: str, csv_path: Optional[str] = None,
              jobs: Optional[int] = None, quiet: bool = False, stream=None) -> dict:
    """Run every pending run of the sweep; returns counts (``interrupted`` is
    True after Ctrl-C or SIGTERM: the finished runs are saved, the CSV written)."""
    stream = stream or sys.stderr
    tasks = expand(spec)
    validate(tasks)
    existing = read_rows(out, repair=True)
    done_keys = {r.get("key") for r in existing if r.get("status") == "complete"}
    wanted = {t["key"] for t in tasks}
    pending = [t for t in tasks if t["key"] not in done_keys]
    jobs = jobs or spec.jobs or default_jobs()
    if spec.engine == "emulator":
        jobs = 1
    jobs = max(1, min(jobs, len(pending) or 1))
    already = len(tasks) - len(pending)
    if not quiet:
        stream.write(f"sweep: {len(tasks)} runs ({len(spec.settings)} settings, axes: "
                     f"{', '.join(spec.axes) or 'none'}; {spec.n_reps} reps), "
                     f"{already} already in {out}, {len(pending)} to run on {jobs} "
                     f"{'process' if jobs == 1 else 'processes'} ({spec.engine})\n")
        stream.flush()
    progress = Progress(len(tasks), already, stream, quiet)
    writer = JsonlWriter(out)
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    failed = []
    interrupted = False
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

    pool = None
    try:
        progress.show()
        if jobs == 1:
            for task in pending:
                handle(run_task(task))
        else:
            import multiprocessing as mp
            pool = mp.get_context("fork").Pool(jobs, initializer=_init_worker)
            for row in pool.imap_unordered(run_task, pending, chunksize=1):
                handle(row)
            pool.close()
            pool.join()
            pool = None
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
        writer.close()
        progress.close()
        signal.signal(signal.SIGTERM, old_term)
    rows = [r for r in read_rows(out) if r.get("status") == "complete"]
    mine = [r for r in rows if r.get("key") in wanted]
    csv_path = csv_path or os.path.splitext(out)[0] + ".csv"
    write_csv(mine, csv_path)
    summary = {"runs": len(tasks), "done": len({r['key'] for r in mine}),
               "ran": progress.done, "failed": len(failed), "skipped": already,
               "wall_time_s": round(time.perf_counter() - start, 2), "jsonl": out,
               "csv": csv_path, "jobs": jobs, "interrupted": interrupted}
    if not quiet:
        stream.write(f"sweep: {summary['ran']} run, {summary['skipped']} skipped (done before), "
                     f"{summary['failed']} failed; {summary['done']}/{summary['runs']} in {out}; "
                     f"{summary['wall_time_s']} s wall; summary {csv_path}\n")
        if interrupted:
            stream.write("sweep: interrupted; rerun the same command to resume\n")
        stream.flush()
    return summary


# --------------------------------------------------------------------------- CLI

FLAG_SETTINGS = (("strategy", "strategy"), ("black", "black"), ("robots", "robots"),
                 ("max_time", "max_time"), ("profile", "profile"), ("scenario", "scenario"),
                 ("fixed_s", "fixed_s"), ("leader_id", "leader_id"))


def spec_from_args(args) -> SweepSpec:
    overrides = {}
    for flag, key in FLAG_SETTINGS:
        v = getattr(args, flag, None)
        if v is not None:
            overrides[key] = v
    for item in args.set or ():
        if "=" not in item:
            raise ConfigError(f"--set expects KEY=VALUES, got {item!r}")
        k, v = item.split("=", 1)
        overrides[k.strip()] = v.strip()
    options = {"reps": args.reps, "seed0": args.seed0, "seeds": args.seeds,
               "coverage": True if args.coverage else None,
               "coverage_cells": args.coverage_cells, "coverage_window_s": args.coverage_window,
               "engine": args.engine}
    return load_spec(args.spec, overrides, options)


def cmd_sweep(args) -> int:
    spec = spec_from_args(args)
    if args.dry_run:
        tasks = expand(spec)
        validate(tasks)
        for t in tasks:
            print(f"{t['key']}  rep {t['rep']:3d}  seed {t['seed']:10d}  "
                  + "  ".join(f"{k}={v}" for k, v in t["point"].items()))
        print(f"{len(tasks)} runs", file=sys.stderr)
        return 0
    summary = run_sweep(spec, args.out, args.csv, args.jobs, args.quiet)
    print(summary["csv"])
    if summary["interrupted"]:
        return 130
    return 1 if summary["failed"] else 0


def register(sub):
    p = sub.add_parser(
        "sweep", help="many runs over axes (every list-valued setting), parallel, resumable",
        description="Every list-valued setting is an axis. Values: a comma list "
                    "(leader,distributed), a range start:stop[:step] (stop inclusive) or one value.")
    p.add_argument("spec", nargs="?", help="sweep TOML: a config file whose values may be lists")
    p.add_argument("--strategy", help="e.g. leader,distributed,swarm")
    p.add_argument("--black", help="black fractions, e.g. 0.34:0.48:0.02 or 0.34,0.40")
    p.add_argument("--robots", help="e.g. 100 or 20,50,100")
    p.add_argument("--max-time", dest="max_time", help="simulated seconds per run")
    p.add_argument("--profile", help="paper,reference-code")
    p.add_argument("--scenario", help="built-in scenario names or TOML files, comma separated")
    p.add_argument("--fixed-s", dest="fixed_s",
                   help="fixed s (sets leader.fixed_s and distributed.fixed_s; 0 adaptive), e.g. 1:10")
    p.add_argument("--leader-id", dest="leader_id")
    p.add_argument("--set", action="append", metavar="KEY=VALUES",
                   help="any config key, e.g. --set comm.drop=0,0.5 (repeatable)")
    p.add_argument("--reps", type=int, help="repetitions per point (default 1, or the file's)")
    p.add_argument("--seed0", type=int, help="root seed: rep r runs with a seed derived from (seed0, r)")
    p.add_argument("--seeds", help="explicit seeds instead of --reps/--seed0, e.g. 1,2,3 or 1:20")
    p.add_argument("--coverage", action="store_true",
                   help="record DM-robot coverage per cell and its Moran's I in each row")
    p.add_argument("--coverage-cells", dest="coverage_cells", type=int, help="grid cells per side (40)")
    p.add_argument("--coverage-window", dest="coverage_window", type=float,
                   help="coverage over the first this many seconds (500)")
    p.add_argument("--engine", choices=ENGINES, help="in-process (default, parallel) or emulator (sequential)")
    p.add_argument("--jobs", "-j", type=int, help=f"worker processes (default: cores, here {default_jobs()})")
    p.add_argument("--out", default=os.path.join("results", "sweep.jsonl"),
                   help="results JSONL, appended run by run (default results/sweep.jsonl)")
    p.add_argument("--csv", help="summary CSV (default: the JSONL's path with .csv)")
    p.add_argument("--dry-run", action="store_true", help="list the runs and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
