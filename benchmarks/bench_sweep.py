"""Wall time of a sweep with the in-process engine, extrapolated to the issue's
8 black fractions x 3 strategies x 20 repetitions (target <= 30 min) and to the
paper's 100 repetitions.

    python benchmarks/bench_sweep.py                 # 8 x 3 x 2 reps, 100 robots
    python benchmarks/bench_sweep.py --reps 20       # the full benchmark sweep
    python benchmarks/bench_sweep.py --reps 3 --out results/sweep.jsonl --coverage

The sweep is resumable: rerunning with a larger --reps and the same --out runs
only the new repetitions and times those. The estimate scales the measured wall
time per run to 480 (2400) runs; a second estimate divides the runs' CPU time by
the cores, i.e. what the machine would do if nobody else were using it.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from orchestrator.experiments.sweep_runner import default_jobs, run_sweep  # noqa: E402
from orchestrator.experiments.sweep_spec import load_spec  # noqa: E402
from orchestrator.experiments.sweep_store import read_rows  # noqa: E402


def cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def git_state() -> str:
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], cwd=os.path.dirname(HERE),
                              capture_output=True, text=True, timeout=10).stdout.strip()
    except Exception:
        return "?"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--black", default="0.34:0.48:0.02")
    p.add_argument("--strategy", default="leader,distributed,swarm")
    p.add_argument("--robots", default="100")
    p.add_argument("--max-time", dest="max_time", default=None)
    p.add_argument("--seed0", type=int, default=1)
    p.add_argument("--jobs", type=int, default=None)
    p.add_argument("--coverage", action="store_true")
    p.add_argument("--out", help="results JSONL (default: a temporary file)")
    p.add_argument("--json", help="also write the measurement here")
    p.add_argument("--cpu-sample", action="append", default=[],
                   help="more result JSONL files whose cpu_time_s calibrate the CPU seconds per "
                        "simulated second of each strategy (for rows of --out without cpu_time_s)")
    args = p.parse_args(argv)

    out = args.out or os.path.join(tempfile.mkdtemp(prefix="bench_sweep_"), "sweep.jsonl")
    settings = {"strategy": args.strategy, "black": args.black, "robots": args.robots}
    if args.max_time:
        settings["max_time"] = args.max_time
    spec = load_spec(None, settings, {"reps": args.reps, "seed0": args.seed0,
                                      "coverage": args.coverage or None})
    before = {r.get("key") for r in read_rows(out)}
    load0 = os.getloadavg()
    cpu0, t0 = cpu_seconds(), time.perf_counter()
    summary = run_sweep(spec, out, jobs=args.jobs)
    wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
    load1 = os.getloadavg()
    ran = summary["ran"]
    new_rows = [r for r in read_rows(out) if r.get("key") not in before
                and r.get("status") == "complete"]
    row_cpu = [r["cpu_time_s"] for r in new_rows if r.get("cpu_time_s") is not None]
    sim = [r["sim_time_s"] for r in new_rows]
    points = summary["runs"] // spec.n_reps
    full20, full100 = points * 20, points * 100
    cores = default_jobs()
    res = {
        "sweep": {k: v for k, v in settings.items()}, "reps": args.reps, "seed0": args.seed0,
        "coverage": args.coverage, "runs_total": summary["runs"], "runs_timed": ran,
        "jobs": summary["jobs"], "cores": cores, "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1), "wall_per_run_s": round(wall / ran, 2) if ran else None,
        "cpu_per_run_s": round(cpu / ran, 2) if ran else None,
        "run_cpu_mean_s": round(sum(row_cpu) / len(row_cpu), 2) if row_cpu else None,
        "run_sim_time_mean_s": round(sum(sim) / len(sim), 1) if sim else None,
        "loadavg_start": [round(x, 2) for x in load0], "loadavg_end": [round(x, 2) for x in load1],
        "git": git_state(), "jsonl": out, "interrupted": summary["interrupted"],
    }
    # idle-machine estimate from CPU time: every row of the sweep so far, its own
    # cpu_time_s, or (rows from before that field) its simulated time times its
    # strategy's CPU seconds per simulated second
    rows = [r for r in read_rows(out) if r.get("status") == "complete"
            and r.get("robots") == int(args.robots)]
    per_sim = {}
    sample = rows + [r for f in args.cpu_sample for r in read_rows(f)
                     if r.get("status") == "complete" and r.get("robots") == int(args.robots)]
    for strat in {r["strategy"] for r in sample}:
        timed = [r for r in sample if r["strategy"] == strat and r.get("cpu_time_s") is not None]
        if timed:
            per_sim[strat] = sum(r["cpu_time_s"] for r in timed) / sum(r["sim_time_s"] for r in timed)
    fallback = (sum(per_sim.values()) / len(per_sim)) if per_sim else None
    if rows and fallback is not None:
        cpu_rows = [r["cpu_time_s"] if r.get("cpu_time_s") is not None
                    else r["sim_time_s"] * per_sim.get(r["strategy"], fallback) for r in rows]
        cpu_per_run = sum(cpu_rows) / len(cpu_rows)
        res["cpu_per_sim_s"] = {k: round(v, 4) for k, v in sorted(per_sim.items())}
        res["rows_for_cpu_estimate"] = len(rows)
        res["cpu_per_run_estimate_s"] = round(cpu_per_run, 2)
        res["estimate_20_reps_idle_min"] = round(cpu_per_run * full20 / cores / 60, 1)
        res["estimate_100_reps_idle_min"] = round(cpu_per_run * full100 / cores / 60, 1)
    if ran:
        res["estimate_20_reps_min"] = round(wall / ran * full20 / 60, 1)
        res["estimate_100_reps_min"] = round(wall / ran * full100 / 60, 1)
    print(json.dumps(res, indent=1))
    if ran:
        print(f"\n{ran} runs in {wall / 60:.1f} min wall on {summary['jobs']} processes "
              f"(load average {load0[0]:.1f} -> {load1[0]:.1f} on {cores} cores).\n"
              f"{points} points x 20 reps = {full20} runs: ~{res['estimate_20_reps_min']} min at this "
              f"load; {points} x 100 reps = {full100} runs: ~{res['estimate_100_reps_min']} min.")
    if "estimate_20_reps_idle_min" in res:
        print(f"From CPU time ({len(rows)} runs, {res['cpu_per_run_estimate_s']} CPU s per run) on "
              f"an idle machine with {cores} cores: {full20} runs ~{res['estimate_20_reps_idle_min']} "
              f"min (target <= 30 min); {full100} runs ~{res['estimate_100_reps_idle_min']} min.")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
