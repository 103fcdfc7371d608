"""Benchmark of the in-process engine (a script, not a test).

    python benchmarks/bench_engine.py                      # 25/100/400/1000 robots, 3 strategies
    python benchmarks/bench_engine.py --robots 100 --seconds 500 --reps 5
    python benchmarks/bench_engine.py --robots 100 --profile          # where the time goes
    python benchmarks/bench_engine.py --robots 100 --profile --cprofile 25
    python benchmarks/bench_engine.py --baseline /tmp/old    # before/after, same load
                        # (/tmp/old: ``git archive <commit> | tar -x -C /tmp/old``)
    python benchmarks/bench_engine.py --instructions --robots 100 --seconds 10 --baseline /tmp/old
                        # instructions per tick under callgrind: deterministic, load-proof

For each robot count and strategy it runs ``--seconds`` simulated seconds
``--reps`` times and prints the median real-time factor (simulated s / wall s),
robot-ticks per second, milliseconds per tick and peak RSS, plus the spread
(min..max real-time factor), because the machine is shared and noisy.

- Every repetition runs in a fresh child process (the same script with
  ``--child``, importing the engine from this source tree, or from the
  ``--baseline`` tree), so peak RSS belongs to that one configuration and no
  run warms another's caches. The child's engine is single-threaded; BLAS/OpenMP pools
  are limited to one thread and ``--pin CPU`` pins the child to one core.
- The arena grows with the swarm so the density stays the paper's (100 robots
  in 8 x 8 m): size = 8 * sqrt(N / 100), rounded to whole 20 cm tiles so the
  floor covers the arena exactly. ``--fixed-arena`` keeps 8 m.
- The run never stops early: the benchmark steps the engine for exactly the
  requested ticks and ignores the decision (``decision.hold_s`` is also set
  huge, so the detectors do their usual per-tick work without firing), under
  the same garbage-collector setting as ``InProcessEngine.run``.
- Only stepping is timed; building the world and controllers is reported
  separately as set-up time.
- ``--profile`` times the engine's phases by wrapping the World's and the
  engine's collaborators (sense, route, physics, trace, monitor); the rest of
  the tick is the controllers and the engine's own loop. The World's one
  neighbour search per tick (shared by the proximity sensors and the range
  gate) is counted in sense. Phases are CPU time (``time.process_time``), so
  other load on the machine inflates them less. ``--cprofile N`` additionally
  prints the N functions with the most own time, from one extra run per cell.
- ``--instructions`` counts instructions (valgrind's callgrind) instead of
  timing: each cell runs twice under callgrind, for ``--warm`` and for
  ``--warm`` + ``--seconds`` simulated seconds, and the difference divided by
  the ticks is the instructions per tick of stepping (start-up, imports and
  set-up cancel out). The count does not depend on other load on the machine
  and is the same in every repetition, so one suffices; it ignores cache
  misses and the like, so it is the figure for before/after ratios, not a
  speed. Callgrind runs ~50x slower than the real thing: keep --seconds small.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

STRATEGIES = ("swarm", "leader", "distributed")
PHASES = ("sense", "route", "controllers+loop", "physics", "trace", "monitor")


def arena_size(robots: int, fixed: bool, tile: float = 0.2) -> float:
    if fixed:
        return 8.0
    size = 8.0 * math.sqrt(robots / 100.0)
    return round(max(1, round(size / tile)) * tile, 6)


def machine() -> dict:
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numpy
    import pymunk
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        affinity = None
    return {"cpu": cpu, "cores": os.cpu_count(), "usable_cores": affinity,
            "python": platform.python_version(), "numpy": numpy.__version__,
            "pymunk": pymunk.version, "platform": platform.platform(),
            "loadavg": os.getloadavg()}


# --------------------------------------------------------------------- child


def _timed(fn, bucket: dict, name: str):
    """Wrap ``fn`` so its inclusive CPU time accumulates in ``bucket[name]``
    (CPU rather than wall time: robust to other processes on a shared machine)."""
    clock = time.process_time

    def wrapper(*args, **kwargs):
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            bucket[name] += clock() - t0
    return wrapper


def prefix_of(tree: str) -> str:
    """How ``tree`` names its modules: "subcdm." since ce7797e (one installed
    package, core/ is subcdm.core), "" before (bare core, orchestrator)."""
    with open(os.path.join(tree, "pyproject.toml")) as fh:
        return "subcdm." if "package-dir" in fh.read() else ""


def _map_subpackages(tree: str) -> None:
    """subcdm.<folder> from ``tree``'s <folder>/ (pyproject's package-dir),
    ahead of this venv's editable install, which maps them to its own tree."""
    from importlib.machinery import PathFinder

    class TreeFinder:
        @staticmethod
        def find_spec(fullname, path=None, target=None):
            top, _, sub = fullname.partition(".")
            if (top == "subcdm" and sub and "." not in sub
                    and os.path.isfile(os.path.join(tree, sub, "__init__.py"))
                    and not os.path.exists(os.path.join(tree, "subcdm", sub))):
                return PathFinder.find_spec(fullname, [tree])
            return None

    sys.meta_path.insert(0, TreeFinder)


def engine_modules(prefix: str, tree: str):
    """(config module, engine module) of ``tree``. An old tree's bare names
    must not resolve to this venv's editable subcdm: each module's file is
    checked to lie in ``tree``, so a baseline never silently measures the
    current code."""
    import importlib
    if prefix:
        _map_subpackages(tree)
    if not prefix:
        # the venv's entry points name this tree's built-ins (subcdm.agent...):
        # an old tree falls back to its own (strategies.BUILTIN_REFS)
        importlib.import_module("core.strategies")._entry_points = {}
    mods = (importlib.import_module(prefix + "core.config"),
            importlib.import_module(prefix + "orchestrator.running.inprocess"))
    for mod in mods:
        if not os.path.abspath(mod.__file__).startswith(os.path.abspath(tree) + os.sep):
            raise SystemExit(f"{mod.__name__} came from {mod.__file__}, not from {tree}")
    return mods


def instrument(engine, bucket: dict, eng_mod) -> None:
    """Time the engine's phases without changing what it computes."""
    for name in PHASES:
        bucket[name] = 0.0
    w = engine.world
    w.sense = _timed(w.sense, bucket, "sense")
    if hasattr(w, "sense_arrays"):      # the compiled tick's readings (its radio: "controllers")
        w.sense_arrays = _timed(w.sense_arrays, bucket, "sense")
    w.step = _timed(w.step, bucket, "physics")
    engine.trace.record = _timed(engine.trace.record, bucket, "trace")
    engine.monitor.observe = _timed(engine.monitor.observe, bucket, "monitor")
    # the range gate's routing runs in deliver (an older tree: a module-level
    # function the engine looks up at each call)
    if hasattr(engine, "gate"):
        engine.gate.deliver = _timed(engine.gate.deliver, bucket, "route")
    for name in ("route_with_pairs", "route"):
        if hasattr(eng_mod, name):
            setattr(eng_mod, name, _timed(getattr(eng_mod, name), bucket, "route"))


def run_child(spec: dict) -> dict:
    if spec.get("pin") is not None:
        os.sched_setaffinity(0, {spec["pin"]})
    config_module, engine_module = engine_modules(spec.get("prefix", "subcdm."), os.getcwd())
    load, InProcessEngine = config_module.load, engine_module.InProcessEngine

    robots, seconds = spec["robots"], spec["seconds"]
    cfg = load(None, {
        "strategy": spec["strategy"], "robots": robots, "seed": spec["seed"],
        "black": spec["black"], "max_time": float(seconds),
        "arena": {"size": spec["arena"]},
        "decision": {"hold_s": 1e9},
    })
    t0 = time.perf_counter()
    engine = InProcessEngine(cfg)
    setup = time.perf_counter() - t0
    ticks = cfg.max_ticks
    bucket = {}
    if spec.get("profile"):
        instrument(engine, bucket, engine_module)
    profiler = None
    if spec.get("cprofile"):
        import cProfile
        profiler = cProfile.Profile()
    step = engine.step
    # InProcessEngine.run() steps under quiet_gc(); so does the benchmark (a
    # baseline tree without it steps under the default collector)
    quiet_gc = getattr(engine_module, "quiet_gc", contextlib.nullcontext)
    threshold = getattr(engine_module, "gc_threshold", None)
    with (quiet_gc(threshold(spec["robots"])) if threshold else quiet_gc()):
        if profiler:
            profiler.enable()
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(ticks):
            step()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if profiler:
            profiler.disable()
    engine.trace.close()
    out = {"wall_s": wall, "cpu_s": cpu, "setup_s": setup, "ticks": ticks,
           "sim_s": ticks / cfg.tick_rate,
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
           "trace_sha256": engine.trace.hexdigest()}
    if bucket:
        other = sum(v for k, v in bucket.items() if k != "controllers+loop")
        bucket["controllers+loop"] = max(0.0, cpu - other)
        out["phases"] = bucket
    if profiler:
        import io
        import pstats
        buf = io.StringIO()
        pstats.Stats(profiler, stream=buf).sort_stats("tottime").print_stats(spec["cprofile"])
        out["cprofile"] = buf.getvalue()
    return out


# -------------------------------------------------------------------- parent


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_one(spec: dict, tree: str = ROOT) -> dict:
    """One measurement in a fresh process, importing the engine from ``tree``
    (a source tree with agent/, world/, orchestrator/; default: this one)."""
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    env["PYTHONPATH"] = os.pathsep.join([tree] + [p for p in [env.get("PYTHONPATH")] if p])
    spec = dict(spec, prefix=prefix_of(tree))
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", json.dumps(spec)],
                          capture_output=True, text=True, env=env, cwd=tree)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"benchmark child failed for {spec}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def count_instructions(spec: dict, tree: str = ROOT):
    """(instructions (callgrind's Ir), the child's result) of one child
    process of ``spec``."""
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    env["PYTHONPATH"] = os.pathsep.join([tree] + [p for p in [env.get("PYTHONPATH")] if p])
    env["PYTHONHASHSEED"] = "0"    # dict and set layouts vary the counts a little otherwise
    spec = dict(spec, prefix=prefix_of(tree))
    proc = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                           sys.executable, os.path.abspath(__file__), "--child", json.dumps(spec)],
                          capture_output=True, text=True, env=env, cwd=tree)
    found = [line for line in proc.stderr.splitlines() if "Collected :" in line]
    if proc.returncode != 0 or not found:
        sys.stderr.write(proc.stderr[-4000:])
        raise SystemExit(f"callgrind run failed for {spec}")
    return int(found[-1].split(":")[-1].strip()), json.loads(proc.stdout.strip().splitlines()[-1])


def instructions_per_tick(spec: dict, warm: float, tree: str = ROOT) -> dict:
    """Instructions per tick of ``spec``'s stepping between simulated seconds
    ``warm`` and ``warm + spec['seconds']`` (two callgrind runs, subtracted)."""
    short, r0 = count_instructions(dict(spec, seconds=warm), tree)
    full, r1 = count_instructions(dict(spec, seconds=warm + spec["seconds"]), tree)
    ticks = r1["ticks"] - r0["ticks"]
    return {"instructions_per_tick": (full - short) / ticks, "ticks": ticks,
            "short_ir": short, "full_ir": full, "trace_sha256": r1["trace_sha256"]}


def run_instructions(args, trees) -> list:
    print(f"instructions per tick (callgrind Ir) between simulated s {args.warm:g} and "
          f"{args.warm + args.seconds:g}, seed {args.seed}, black {args.black}")
    header = f"{'robots':>6} {'strategy':<11} {'code':<6} {'M instr/tick':>12} {'k instr/robot-tick':>18}"
    print(header)
    print("-" * len(header))
    rows = []
    # the counts do not depend on load, so cells may run side by side
    from concurrent.futures import ThreadPoolExecutor
    pool = ThreadPoolExecutor(max(1, getattr(args, "instr_jobs", 1)))
    pending = {}
    for n in args.robots:
        for strategy in args.strategies:
            spec = {"robots": n, "strategy": strategy, "seconds": args.seconds,
                    "seed": args.seed, "black": args.black, "arena": arena_size(n, args.fixed_arena)}
            for label, tree in trees:
                pending[(n, strategy, label)] = pool.submit(instructions_per_tick, spec, args.warm, tree)
    for n in args.robots:
        for strategy in args.strategies:
            cell = {}
            for label, tree in trees:
                r = pending[(n, strategy, label)].result()
                r.update(robots=n, strategy=strategy, code=label or "current", tree=tree)
                rows.append(r)
                cell[label] = r["instructions_per_tick"]
                print(f"{n:>6} {strategy:<11} {label:<6} {r['instructions_per_tick'] / 1e6:>12.3f} "
                      f"{r['instructions_per_tick'] / n / 1e3:>18.1f}", flush=True)
            if args.baseline:
                same = len({r["trace_sha256"] for r in rows[-2:]}) == 1
                print(f"{'':>6} {'':<11} instructions after / before: "
                      f"{cell['after'] / cell['before']:.3f}; traces "
                      f"{'equal' if same else 'DIFFER'}")
    return rows


def int_list(text: str) -> list:
    return [int(x) for x in text.split(",") if x.strip()]


def str_list(text: str) -> list:
    items = [x.strip() for x in text.split(",") if x.strip()]
    for x in items:
        if x not in STRATEGIES:
            raise argparse.ArgumentTypeError(f"unknown strategy {x!r}; expected {STRATEGIES}")
    return items


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int_list, default=[25, 100, 400, 1000],
                   help="comma-separated robot counts (default 25,100,400,1000)")
    p.add_argument("--strategies", type=str_list, default=list(STRATEGIES),
                   help="comma-separated subset of swarm,leader,distributed")
    p.add_argument("--seconds", type=float, default=100.0, help="simulated seconds per run")
    p.add_argument("--reps", type=int, default=3, help="repetitions per cell (median reported)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--black", type=float, default=0.44)
    p.add_argument("--fixed-arena", action="store_true",
                   help="keep the 8 x 8 m arena instead of scaling it with the swarm")
    p.add_argument("--pin", type=int, default=None, metavar="CPU",
                   help="pin each run to this CPU (os.sched_setaffinity)")
    p.add_argument("--profile", action="store_true",
                   help="per-phase breakdown (sense, route, controllers, physics, trace, monitor)")
    p.add_argument("--cprofile", type=int, default=0, metavar="N",
                   help="with one cProfile'd extra run per cell, print the top N functions")
    p.add_argument("--baseline", metavar="DIR",
                   help="also measure the engine of another source tree (e.g. an older commit: "
                        "git archive <commit> | tar -x -C DIR), alternating repetitions with "
                        "this one, and print the speed-up")
    p.add_argument("--instructions", action="store_true",
                   help="count instructions per tick under valgrind's callgrind instead of timing "
                        "(deterministic; see the module's docstring)")
    p.add_argument("--warm", type=float, default=2.0,
                   help="with --instructions: simulated seconds run before the counted window")
    p.add_argument("--json", metavar="PATH", help="also write all measurements as JSON")
    p.add_argument("--doc", metavar="PATH",
                   help="with --baseline: also count instructions (--warm, --instr-seconds) for "
                        "the same cells and replace the table between PATH's bench_engine "
                        "markers with this run's (docs/speed.md)")
    p.add_argument("--instr-jobs", type=int, default=1,
                   help="callgrind runs side by side (instruction counts do not depend on load)")
    p.add_argument("--instr-seconds", type=float, default=1.0,
                   help="with --doc: simulated seconds counted under callgrind per cell")
    p.add_argument("--child", help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    if args.child:
        print(json.dumps(run_child(json.loads(args.child))))
        return 0

    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores ({info['usable_cores']} usable), "
          f"python {info['python']}, numpy {info['numpy']}, pymunk {info['pymunk']}")
    print(f"         {info['platform']}, load average {info['loadavg'][0]:.2f} at start")
    print(f"run: {args.seconds:g} simulated s per run, {args.reps} reps (median), seed {args.seed}, "
          f"black {args.black}, arena {'8 m fixed' if args.fixed_arena else 'scaled to density'}"
          f"{', pinned to CPU %d' % args.pin if args.pin is not None else ''}")
    trees = [("", ROOT)]
    if args.baseline:
        trees = [("before", os.path.abspath(args.baseline)), ("after", ROOT)]
        print(f"before = {trees[0][1]}, after = {ROOT}; their repetitions alternate, so both "
              f"see the same load")
    if args.instructions:
        rows = run_instructions(args, trees)
        print(f"load average {os.getloadavg()[0]:.2f} at end (does not affect the counts)")
        if args.json:
            with open(args.json, "w") as fh:
                json.dump({"machine": info, "args": {k: v for k, v in vars(args).items()
                                                     if k != "child"}, "rows": rows}, fh, indent=1)
        return 0
    print("RTF = simulated s / wall s (median, min..max over reps); RTF-cpu = simulated s / CPU s\n"
          "of the run's process (less sensitive to other load); robot-ticks/s and ms/tick from wall.")
    header = (f"{'robots':>6} {'arena m':>7} {'strategy':<11} {'code':<6} {'RTF x':>7} "
              f"{'(min..max)':>15} {'RTF-cpu x':>9} {'robot-ticks/s':>13} {'ms/tick':>8} "
              f"{'setup s':>7} {'peak RSS MB':>11}")
    print(header)
    print("-" * len(header))
    rows = []
    for n in args.robots:
        size = arena_size(n, args.fixed_arena)
        for strategy in args.strategies:
            spec = {"robots": n, "strategy": strategy, "seconds": args.seconds,
                    "seed": args.seed, "black": args.black, "arena": size, "pin": args.pin,
                    "profile": args.profile}
            reps = {label: [] for label, _ in trees}
            for _ in range(args.reps):
                for label, tree in trees:
                    reps[label].append(run_one(spec, tree))
            cell = {}
            for label, tree in trees:
                row = summarise(reps[label], n, size, strategy, label, tree)
                rows.append(row)
                cell[label] = row
                print_row(row, args.profile)
            if args.baseline:
                gain = cell["after"]["rtf_median"] / cell["before"]["rtf_median"]
                gain_cpu = cell["after"]["rtf_cpu_median"] / cell["before"]["rtf_cpu_median"]
                same = cell["after"]["trace_sha256"] == cell["before"]["trace_sha256"]
                print(f"{'':>6} {'':>7} {'':<11} speed-up x{gain:.2f} (median RTF after / before),"
                      f" x{gain_cpu:.2f} in CPU time; traces {'equal' if same else 'DIFFER'}")
            if args.cprofile:
                prof = run_one(dict(spec, profile=False, cprofile=args.cprofile))
                print(prof["cprofile"])
    load_end = os.getloadavg()
    print(f"load average {load_end[0]:.2f} at end")
    counts = []
    if args.doc:
        if not args.baseline:
            raise SystemExit("--doc needs --baseline (the table compares two trees)")
        counts = run_instructions(argparse.Namespace(**dict(vars(args), seconds=args.instr_seconds)),
                                  trees)
        write_doc(args, argv, info, load_end, rows, counts)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": info, "args": {k: v for k, v in vars(args).items()
                                                 if k != "child"}, "rows": rows,
                       "instructions": counts}, fh, indent=1)
    return 0


DOC_BEGIN = "<!-- bench_engine: begin (written by benchmarks/bench_engine.py --doc) -->"
DOC_END = "<!-- bench_engine: end -->"


def doc_table(args, argv, info, load_end, rows, counts) -> str:
    """The in-process engine's table of one --doc run, as Markdown."""
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    cmd = "python benchmarks/bench_engine.py " + " ".join(
        a if a != os.path.abspath(args.baseline) else "DIR" for a in (argv or sys.argv[1:]))
    lines = [
        f"Measured {when} on {info['cpu']}, {info['cores']} cores, python {info['python']}, "
        f"numpy {info['numpy']}, pymunk {info['pymunk']}; load average "
        f"{info['loadavg'][0]:.1f} at start, {load_end[0]:.1f} at the end of the timed part "
        f"(a shared machine). Before = `{os.path.basename(os.path.abspath(args.baseline))}`, "
        f"after = this tree; their repetitions alternate, so both see the same load. "
        f"RTF: simulated s / wall s, median of {args.reps} ({args.seconds:g} simulated s each); "
        f"CPU: simulated s / CPU s of the run's process; instructions: callgrind, simulated s "
        f"{args.warm:g}-{args.warm + args.instr_seconds:g}, the same in every repetition.",
        "",
        f"Command: `{cmd}`",
        "",
        "| robots | strategy | RTF before | RTF after | after/before (wall) | after/before (CPU) "
        "| M instr/tick before | M instr/tick after | instr after/before | traces |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    by = {(r["robots"], r["strategy"], r["code"]): r for r in rows}
    ins = {(r["robots"], r["strategy"], r["code"]): r for r in counts}
    for n in args.robots:
        for strategy in args.strategies:
            b, a = by[(n, strategy, "before")], by[(n, strategy, "after")]
            ib, ia = ins.get((n, strategy, "before")), ins.get((n, strategy, "after"))
            same = (b["trace_sha256"] == a["trace_sha256"]
                    and (ib is None or ib["trace_sha256"] == ia["trace_sha256"]))
            instr = ("| - | - | - " if ib is None else
                     f"| {ib['instructions_per_tick'] / 1e6:.2f} | {ia['instructions_per_tick'] / 1e6:.2f} "
                     f"| x{ia['instructions_per_tick'] / ib['instructions_per_tick']:.3f} ")
            lines.append(
                f"| {n} | {strategy} | {b['rtf_median']:.1f}x ({b['rtf_min']:.1f}-{b['rtf_max']:.1f}) "
                f"| {a['rtf_median']:.1f}x ({a['rtf_min']:.1f}-{a['rtf_max']:.1f}) "
                f"| x{a['rtf_median'] / b['rtf_median']:.2f} "
                f"| x{a['rtf_cpu_median'] / b['rtf_cpu_median']:.2f} {instr}"
                f"| {'equal' if same else 'DIFFER'} |")
    return "\n".join(lines)


def write_doc(args, argv, info, load_end, rows, counts) -> None:
    with open(args.doc) as fh:
        text = fh.read()
    if DOC_BEGIN not in text or DOC_END not in text:
        raise SystemExit(f"{args.doc}: no bench_engine markers ({DOC_BEGIN} ... {DOC_END})")
    head, rest = text.split(DOC_BEGIN, 1)
    _, tail = rest.split(DOC_END, 1)
    with open(args.doc, "w") as fh:
        fh.write(head + DOC_BEGIN + "\n" + doc_table(args, argv, info, load_end, rows, counts)
                 + "\n" + DOC_END + tail)
    print(f"wrote the table to {args.doc}")


def summarise(reps: list, n: int, size: float, strategy: str, label: str, tree: str) -> dict:
    rtf = [r["sim_s"] / r["wall_s"] for r in reps]
    wall = statistics.median(r["wall_s"] for r in reps)
    ticks = reps[0]["ticks"]
    row = {"robots": n, "arena_m": size, "strategy": strategy, "code": label or "current",
           "tree": tree, "ticks": ticks,
           "rtf_median": statistics.median(rtf), "rtf_min": min(rtf), "rtf_max": max(rtf),
           "rtf_cpu_median": statistics.median(r["sim_s"] / r["cpu_s"] for r in reps),
           "robot_ticks_per_s": n * ticks / wall, "ms_per_tick": 1000.0 * wall / ticks,
           "setup_s": statistics.median(r["setup_s"] for r in reps),
           "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in reps),
           "trace_sha256": reps[0]["trace_sha256"], "reps": reps}
    if len({r["trace_sha256"] for r in reps}) != 1:
        print(f"WARNING: repetitions of {n}/{strategy} ({row['code']}) gave different traces")
    if "phases" in reps[0]:
        row["phases_ms_per_tick"] = {
            k: 1000 * statistics.median(r["phases"][k] for r in reps) / ticks for k in PHASES}
    return row


def print_row(row: dict, profile: bool) -> None:
    spread = f"({row['rtf_min']:.1f}..{row['rtf_max']:.1f})"
    label = "" if row["code"] == "current" else row["code"]
    print(f"{row['robots']:>6} {row['arena_m']:>7.1f} {row['strategy']:<11} {label:<6} "
          f"{row['rtf_median']:>7.1f} {spread:>15} {row['rtf_cpu_median']:>9.1f} "
          f"{row['robot_ticks_per_s']:>13,.0f} {row['ms_per_tick']:>8.3f} "
          f"{row['setup_s']:>7.2f} {row['peak_rss_mb']:>11.1f}", flush=True)
    if profile and "phases_ms_per_tick" in row:
        phases = row["phases_ms_per_tick"]
        total = sum(phases.values())
        parts = "  ".join(f"{k} {v:.3f} ({100 * v / total:.0f}%)" for k, v in phases.items())
        print(f"{'':>6}   CPU ms/tick: {parts}", flush=True)
        rest = total - phases.get("controllers+loop", 0.0)
        if rest > 0:
            # Amdahl: what any faster controller (compiled, batched) can give at
            # most while the world, the gate and the observer stay as they are
            print(f"{'':>6}   at most x{total / rest:.2f} with controllers that cost nothing "
                  f"(the rest: {rest:.3f} ms/tick)", flush=True)

if __name__ == "__main__":
    sys.exit(main())
