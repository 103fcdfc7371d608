"""What Rerun recording costs (a script, not a test): the same run with and
without recording, in the in-process engine and in the emulator (lock-step).

    python benchmarks/bench_recording.py                       # both engines, 25 robots
    python benchmarks/bench_recording.py --robots 25 --seconds 300 --reps 5
    python benchmarks/bench_recording.py --skip-emulator
    python benchmarks/bench_recording.py --links                # with the 1 m links drawn
    python benchmarks/bench_recording.py --callgrind --reps 1   # + instruction counts (valgrind)

Every repetition runs in a fresh child process (this script with ``--child``),
plain and recorded alternating, so neither side gets the warmer machine; the
figures are medians over the repetitions, because the machine is shared and
noisy. The recording is the default one, a file ``<run>.rrd`` (in a temporary
directory), with everything the recorder logs.

- in-process: ticks/s of ``engine.run()`` plus closing the recording (its last
  batch and the file's footer), and the process's CPU time over the same span
  (every thread: the recorder's Python and the SDK's own encoding and writing
  threads);
- emulator: ticks/s of the orchestrator's tick loop, from the first tick's
  state to the last, and the orchestrator process's CPU time over it (the
  recorder runs there, beside the Zenoh callbacks); the world, the gate and
  the robot processes share the same two cores.

The run never stops early: ``decision.hold_s`` is set huge, so every run is
exactly ``--seconds`` long. Lock-step speed is the engines' own pace, so the
overhead is ``1 - recorded ticks/s / plain ticks/s``; the target is <= 15 %.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))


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
    import rerun
    return {"host": platform.node(), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version(), "rerun_sdk": rerun.__version__,
            "load_avg": [round(x, 2) for x in os.getloadavg()]}


def config(args):
    from subcdm.core.config import build
    return build({"strategy": args.strategy, "robots": args.robots, "seed": args.seed,
                  "black": 0.44, "max_time": args.seconds,
                  "decision": {"hold_s": 1e9}})


class Clock:
    """Observer (first in the list): wall and CPU time at the first and the
    last tick."""

    def __init__(self):
        self.first = self.last = None

    def __call__(self, tick, poses, telemetry, monitor):
        now = (time.perf_counter(), time.process_time(), tick)
        if self.first is None:
            self.first = now
        self.last = now


def child(args) -> dict:
    cfg = config(args)
    out = {"engine": args.engine, "recorded": args.record, "robots": cfg.robots,
           "strategy": cfg.strategy}
    with tempfile.TemporaryDirectory() as tmp:
        rec = None
        if args.record:
            from subcdm.orchestrator.observing.rerun_sinks import RerunStream
            rec = RerunStream(cfg, args.engine, rrd_path=os.path.join(tmp, "run.rrd"),
                            links=args.links)
        clock = Clock()
        spent = [0.0]

        def timed(*a):   # the recorder's own CPU time (the engine's thread)
            t0 = time.thread_time()
            rec.observer(*a)
            spent[0] += time.thread_time() - t0

        observers = [clock] + ([timed] if rec else [])
        if args.engine == "in-process":
            from subcdm.orchestrator.running.inprocess import InProcessEngine
            engine = InProcessEngine(cfg, observers=observers)
            w0, c0 = time.perf_counter(), time.process_time()
            result = engine.run()
            if rec:
                t0 = time.thread_time()
                rec.close()
                spent[0] += time.thread_time() - t0
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            ticks = result["ticks"]
        else:
            from subcdm.orchestrator.running.emulator import Emulator
            result = Emulator(cfg, observers=observers).run()
            assert result["status"] == "complete", result.get("error")
            (w0, c0, first), (w1, c1, last) = clock.first, clock.last
            if rec:
                t0 = time.thread_time()
                rec.close()
                spent[0] += time.thread_time() - t0
                w1, c1 = time.perf_counter(), time.process_time()   # the last batch too
            wall, cpu, ticks = w1 - w0, c1 - c0, last - first + 1
        out.update(ticks=ticks, wall_s=round(wall, 4), cpu_s=round(cpu, 4),
                   ticks_per_s=round(ticks / wall, 2), trace_sha256=result["trace_sha256"])
        if rec:
            out["recorder_s"] = round(spent[0], 4)
            out["rrd_bytes"] = os.path.getsize(os.path.join(tmp, "run.rrd"))
    return out


def run_child(args, engine, record) -> dict:
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--engine", engine,
           "--robots", str(args.robots if engine == "in-process" else args.emulator_robots),
           "--seconds", str(args.seconds if engine == "in-process" else args.emulator_seconds),
           "--strategy", args.strategy, "--seed", str(args.seed)]
    if record:
        cmd.append("--record")
    if args.links:
        cmd.append("--links")
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"child failed: {' '.join(cmd)}\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def compare(args, engine, reps) -> dict:
    plain, recorded = [], []
    for i in range(reps):
        order = (False, True) if i % 2 == 0 else (True, False)
        for record in order:
            r = run_child(args, engine, record)
            (recorded if record else plain).append(r)
            print(f"  {engine:10s} {'recorded' if record else 'plain   '} "
                  f"{r['ticks']} ticks  {r['ticks_per_s']:8.1f} ticks/s  "
                  f"cpu {r['cpu_s']:.2f} s" +
                  (f"  recorder {r['recorder_s']:.2f} s  rrd {r['rrd_bytes'] / 1e6:.1f} MB"
                   if record else ""), flush=True)
    shas = {r["trace_sha256"] for r in plain + recorded}
    med = statistics.median
    p_tps, r_tps = med(r["ticks_per_s"] for r in plain), med(r["ticks_per_s"] for r in recorded)
    p_cpu, r_cpu = med(r["cpu_s"] for r in plain), med(r["cpu_s"] for r in recorded)
    ticks = plain[0]["ticks"]
    return {
        "engine": engine, "robots": plain[0]["robots"], "strategy": args.strategy,
        "ticks": ticks, "reps": reps,
        "plain_ticks_per_s": p_tps, "recorded_ticks_per_s": r_tps,
        "overhead_speed_pct": round(100 * (1 - r_tps / p_tps), 1),
        "plain_cpu_ms_per_tick": round(1e3 * p_cpu / ticks, 3),
        "recorded_cpu_ms_per_tick": round(1e3 * r_cpu / ticks, 3),
        "overhead_cpu_pct": round(100 * (r_cpu / p_cpu - 1), 1),
        "recorder_python_ms_per_tick": round(1e3 * med(r["recorder_s"] for r in recorded) / ticks, 3),
        "rrd_mb": round(med(r["rrd_bytes"] for r in recorded) / 1e6, 2),
        "spread_ticks_per_s": {"plain": [min(r["ticks_per_s"] for r in plain),
                                         max(r["ticks_per_s"] for r in plain)],
                               "recorded": [min(r["ticks_per_s"] for r in recorded),
                                            max(r["ticks_per_s"] for r in recorded)]},
        "same_trace": len(shas) == 1,
    }


def callgrind(args) -> dict:
    """Instructions (every thread) of the in-process run, counted by
    valgrind's callgrind: unlike seconds, the same on a loaded machine. Each
    side runs twice, ``--seconds`` and 1/7 of it, and the difference is
    taken, so start-up (imports, world, the recording's set-up) cancels."""
    long_s, short_s = args.seconds, args.seconds / 7
    counts = {}
    for record in (False, True):
        for secs in (short_s, long_s):
            cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                   sys.executable, os.path.abspath(__file__), "--child", "--engine", "in-process",
                   "--robots", str(args.robots), "--seconds", str(secs),
                   "--strategy", args.strategy, "--seed", str(args.seed)]
            if record:
                cmd.append("--record")
            if args.links:
                cmd.append("--links")
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=7200)
            line = [x for x in proc.stderr.splitlines() if "Collected" in x]
            if proc.returncode != 0 or not line:
                raise SystemExit(f"callgrind run failed: {proc.stderr[-2000:]}")
            counts[(record, secs)] = int(line[-1].split(":")[-1].strip())
            print(f"  callgrind {'recorded' if record else 'plain   '} {secs:6.1f} s: "
                  f"{counts[(record, secs)] / 1e9:.3f} G instructions", flush=True)
    ticks = int(round((long_s - short_s) * 10))
    plain = counts[(False, long_s)] - counts[(False, short_s)]
    rec = counts[(True, long_s)] - counts[(True, short_s)]
    return {"robots": args.robots, "ticks": ticks,
            "plain_instructions_per_tick": round(plain / ticks),
            "recorded_instructions_per_tick": round(rec / ticks),
            "overhead_instructions_pct": round(100 * (rec / plain - 1), 1)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--robots", type=int, default=25, help="in-process engine")
    p.add_argument("--seconds", type=float, default=300.0, help="in-process: simulated s")
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--emulator-robots", type=int, default=25)
    p.add_argument("--emulator-seconds", type=float, default=60.0)
    p.add_argument("--emulator-reps", type=int, default=3)
    p.add_argument("--skip-emulator", action="store_true")
    p.add_argument("--strategy", default="distributed")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--links", action="store_true", help="record the 1 m links too")
    p.add_argument("--callgrind", action="store_true",
                   help="also count instructions (valgrind, in-process; slow but immune to load)")
    p.add_argument("--json", help="also write the summary here")
    # internal
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--engine", default="in-process", help=argparse.SUPPRESS)
    p.add_argument("--record", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return 0
    info = machine()
    print(f"machine: {info}", flush=True)
    rows = [compare(args, "in-process", args.reps)]
    if not args.skip_emulator:
        rows.append(compare(args, "emulator", args.emulator_reps))
    counted = callgrind(args) if args.callgrind else None
    info["load_avg_after"] = [round(x, 2) for x in os.getloadavg()]
    print()
    print(f"{'engine':10s} {'robots':>6s} {'ticks':>6s} {'plain t/s':>10s} {'rec t/s':>9s} "
          f"{'speed cost':>10s} {'cpu ms/tick':>16s} {'cpu cost':>8s} {'recorder':>9s} {'rrd':>7s}")
    for r in rows:
        print(f"{r['engine']:10s} {r['robots']:6d} {r['ticks']:6d} {r['plain_ticks_per_s']:10.1f} "
              f"{r['recorded_ticks_per_s']:9.1f} {r['overhead_speed_pct']:9.1f}% "
              f"{r['plain_cpu_ms_per_tick']:7.3f}->{r['recorded_cpu_ms_per_tick']:<7.3f} "
              f"{r['overhead_cpu_pct']:7.1f}% {r['recorder_python_ms_per_tick']:6.3f}ms "
              f"{r['rrd_mb']:5.1f}MB" + ("" if r["same_trace"] else "  TRACE DIFFERS"))
    print(f"load average before {info['load_avg']}, after {info['load_avg_after']}")
    print("speed cost = 1 - recorded/plain ticks/s (median of reps); cpu cost = extra CPU of the "
          "(orchestrator) process; recorder = its Python time per tick")
    if counted:
        print(f"instructions (callgrind, in-process, {counted['robots']} robots, "
              f"{counted['ticks']} ticks): {counted['plain_instructions_per_tick'] / 1e6:.3f} M/tick "
              f"plain, {counted['recorded_instructions_per_tick'] / 1e6:.3f} M/tick recorded: "
              f"+{counted['overhead_instructions_pct']} %")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": info, "results": rows, "callgrind": counted}, fh, indent=1)
    return 0 if all(r["same_trace"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
