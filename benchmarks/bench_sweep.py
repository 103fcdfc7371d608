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

--cluster ADDR|local:N: the same runs twice in one invocation, on the local
process pool and on a Dask cluster with as many cores (the workers' threads),
each into a fresh store, and prints runs/s for both, the machine (cores, load
average) and the cluster's overhead per run (scheduling, transfer of the row):
all CPU time the cluster spent (this client, the scheduler, the workers)
beyond the runs' own cpu_time_s, as a % of a run's CPU time; the same for the
pool; and the wall-time difference, which the machine's load makes noisy:

    python benchmarks/bench_sweep.py --cluster local:2 --strategy leader,distributed \
        --black 0.44,0.48 --reps 2          # 8 runs each, 100 robots, the paper's run length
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
    p.add_argument("--cluster", metavar="ADDR|local:N",
                   help="compare the local pool with this Dask cluster (same runs, same cores)")
    args = p.parse_args(argv)
    if args.cluster:
        return compare_with_cluster(args)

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


# ------------------------------------------------------- pool against cluster

def _cpu_self() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _process_cpu():
    """(pid, CPU seconds) of the process it runs in (sent to workers and scheduler)."""
    import os as _os
    import resource as _resource
    r = _resource.getrusage(_resource.RUSAGE_SELF)
    return _os.getpid(), r.ru_utime + r.ru_stime


def _warm():
    # what a run imports, imported before timing (the pool forks from here)
    import orchestrator.experiments.sweep_cluster  # noqa: F401
    import orchestrator.running.inprocess  # noqa: F401
    return True


def _rows_stats(out, before_keys=()):
    rows = [r for r in read_rows(out) if r.get("status") == "complete"
            and r.get("key") not in before_keys]
    cpu = [r["cpu_time_s"] for r in rows]
    size = [len(json.dumps(r, separators=(",", ":"))) for r in rows]
    return rows, sum(cpu), (sum(size) / len(size) if size else 0)


def _cluster_cpu(client, me: int):
    """{pid: CPU seconds} of the scheduler and the workers (this process: not included)."""
    procs = dict(client.run(_process_cpu).values())
    pid, cpu = client.run_on_scheduler(_process_cpu)
    procs[pid] = cpu
    procs.pop(me, None)
    return procs


def _delta(before: dict, after: dict) -> float:
    return sum(after[p] - before[p] for p in after if p in before)


def compare_with_cluster(args) -> int:
    import logging

    import distributed

    from orchestrator.experiments.sweep_cluster import parse_target

    settings = {"strategy": args.strategy, "black": args.black, "robots": args.robots}
    if args.max_time:
        settings["max_time"] = args.max_time
    spec = load_spec(None, settings, {"reps": args.reps, "seed0": args.seed0,
                                      "coverage": args.coverage or None})
    kind, arg = parse_target(args.cluster)
    if kind == "local":
        threads = arg or default_jobs()
    else:                        # as many pool processes as the cluster has threads
        with distributed.Client(arg, set_as_default=False) as c:
            c.wait_for_workers(1, timeout=120)
            threads = sum(w["nthreads"] for w in c.scheduler_info(n_workers=-1)["workers"].values())
    tmp = tempfile.mkdtemp(prefix="bench_sweep_cluster_")
    _warm()
    res = {"sweep": settings, "reps": args.reps, "seed0": args.seed0, "cores": default_jobs(),
           "cluster": args.cluster, "git": git_state()}

    # 1. the local pool, before any cluster exists here (its CPU is all the pool's)
    out = os.path.join(tmp, "pool.jsonl")
    load0 = os.getloadavg()
    cpu0, t0 = cpu_seconds(), time.perf_counter()
    s = run_sweep(spec, out, jobs=threads, quiet=True)
    wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
    rows_pool, run_cpu, _ = _rows_stats(out)
    res["pool"] = {"jobs": s["jobs"], "runs": s["ran"], "wall_s": round(wall, 2),
                   "runs_per_s": round(s["ran"] / wall, 4), "cpu_s": round(cpu, 2),
                   "run_cpu_s": round(run_cpu, 2), "loadavg_start": load0,
                   "loadavg_end": os.getloadavg()}

    # 2. the cluster: CPU of this process (the client; with local:N also the
    # scheduler and the nannies), of the scheduler if elsewhere, of the workers
    local = None
    if kind == "local":
        local = distributed.LocalCluster(n_workers=threads, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=logging.ERROR)
        address = local.scheduler_address
    else:
        address = arg
    me = os.getpid()
    client = distributed.Client(address, set_as_default=False)
    try:
        client.wait_for_workers(1, timeout=120)
        workers = client.scheduler_info(n_workers=-1)["workers"]
        res.update({"cluster_workers": len(workers), "cluster_hosts":
                    len({w["host"] for w in workers.values()}),
                    "cluster_threads": sum(w["nthreads"] for w in workers.values())})
        client.run(_warm)
        # the cluster's cost of merely existing (heartbeats, the nannies' memory
        # watch): CPU per second while idle, over IDLE_S
        idle_s = 10.0
        c0, p0, t0 = _cpu_self(), _cluster_cpu(client, me), time.perf_counter()
        time.sleep(idle_s)
        idle_rate = (_cpu_self() - c0 + _delta(p0, _cluster_cpu(client, me))) / (time.perf_counter() - t0)
        out = os.path.join(tmp, "cluster.jsonl")
        load0 = os.getloadavg()
        p0 = _cluster_cpu(client, me)
        cpu0, t0 = _cpu_self(), time.perf_counter()
        s = run_sweep(spec, out, quiet=True, cluster=address)
        wall, client_cpu = time.perf_counter() - t0, _cpu_self() - cpu0
        others = _cluster_cpu(client, me)
        worker_pids = {w for w, _ in client.run(_process_cpu).values()}
        sched_cpu = _delta(p0, {p: c for p, c in others.items() if p not in worker_pids})
        worker_cpu = _delta(p0, {p: c for p, c in others.items() if p in worker_pids})
        rows_cl, run_cpu_cl, size_cl = _rows_stats(out)
        res["cluster_run"] = {"runs": s["ran"], "failed": s["failed"], "wall_s": round(wall, 2),
                              "runs_per_s": round(s["ran"] / wall, 4),
                              "client_cpu_s": round(client_cpu, 2),
                              "scheduler_cpu_s": round(sched_cpu, 2),
                              "workers_cpu_s": round(worker_cpu, 2),
                              "run_cpu_s": round(run_cpu_cl, 2), "loadavg_start": load0,
                              "loadavg_end": os.getloadavg(), "row_bytes_mean": round(size_cl),
                              "idle_cpu_per_s": round(idle_rate, 4)}
        if s["cluster_error"] or s["ran"] != res["pool"]["runs"]:
            print(json.dumps(res, indent=1))
            print(f"the cluster did not run every run: {s['cluster_error'] or s}")
            return 1
    finally:
        client.close()
        if local is not None:
            local.close()

    n = res["pool"]["runs"]
    same = ({r["key"]: r["trace_sha256"] for r in rows_pool}
            == {r["key"]: r["trace_sha256"] for r in rows_cl})
    run_mean = run_cpu_cl / n
    central = client_cpu + sched_cpu                    # serial: grows with the cluster's rate
    on_workers = worker_cpu - run_cpu_cl                # per run, on each worker
    over_cl = (central + on_workers) / n
    idle_part = idle_rate * wall / n                    # grows with wall time, not with runs
    over_pool = (res["pool"]["cpu_s"] - res["pool"]["run_cpu_s"]) / n
    wall_extra = (res["cluster_run"]["wall_s"] - res["pool"]["wall_s"]) * threads / n
    pct = lambda x: round(100 * x / run_mean, 2)  # noqa: E731
    res.update({"traces_equal": same, "run_cpu_mean_s": round(run_mean, 3),
                "overhead_cpu_per_run_s": round(over_cl, 4),
                "overhead_pct_of_run_cpu": pct(over_cl),
                "of_which_idle_cpu_per_run_s": round(idle_part, 4),
                "per_task_cpu_per_run_s": round(over_cl - idle_part, 4),
                "per_task_pct_of_run_cpu": pct(over_cl - idle_part),
                "central_cpu_per_run_s": round(central / n, 4),
                "worker_overhead_cpu_per_run_s": round(on_workers / n, 4),
                "pool_overhead_cpu_per_run_s": round(over_pool, 4),
                "pool_overhead_pct_of_run_cpu": pct(over_pool),
                "wall_overhead_per_run_core_s": round(wall_extra, 3),
                "wall_overhead_pct_of_run_cpu": round(100 * wall_extra / run_mean, 1)})
    print(json.dumps(res, indent=1))
    la, lb = res["pool"]["loadavg_start"], res["cluster_run"]["loadavg_start"]
    print(f"\nmachine: {default_jobs()} cores; load average (1/5/15 min) {la[0]:.2f} {la[1]:.2f} "
          f"{la[2]:.2f} at the pool's start, {lb[0]:.2f} {lb[1]:.2f} {lb[2]:.2f} at the cluster's; "
          f"{n} runs ({args.robots} robots, {run_mean:.2f} CPU s per run), trace hashes "
          f"{'equal' if same else 'DIFFERENT'}")
    print(f"local pool, {res['pool']['jobs']} processes:  {res['pool']['runs_per_s']:.4f} runs/s "
          f"({res['pool']['wall_s']} s wall)")
    print(f"cluster {args.cluster} ({res['cluster_workers']} workers, {res['cluster_threads']} "
          f"threads, {res['cluster_hosts']} host(s)): {res['cluster_run']['runs_per_s']:.4f} "
          f"runs/s ({res['cluster_run']['wall_s']} s wall)")
    print(f"cluster overhead per run: {1000 * over_cl:.0f} ms CPU = {pct(over_cl):.2f} % of a "
          f"run's CPU time (target < 5 %): client + scheduler {1000 * central / n:.0f} ms, on the "
          f"workers {1000 * on_workers / n:.0f} ms; of it {1000 * idle_part:.0f} ms the cluster's "
          f"idle cost ({1000 * idle_rate:.1f} ms CPU per s, heartbeats and the nannies' watch), "
          f"{1000 * (over_cl - idle_part):.0f} ms ({pct(over_cl - idle_part):.2f} %) per task; "
          f"row {res['cluster_run']['row_bytes_mean']} bytes. The pool's own: "
          f"{1000 * over_pool:.0f} ms ({pct(over_pool):.2f} %).")
    print(f"wall-time difference: {wall_extra:+.2f} core-s per run "
          f"({res['wall_overhead_pct_of_run_cpu']:+.1f} %; load-dependent)")
    if central > 0:
        print(f"with hosts: the workers' part stays per run and per host; the client + scheduler "
              f"part is serial, {1000 * central / n:.0f} ms per run here, so one core of theirs "
              f"keeps up with ~{run_mean / (central / n):.0f} busy worker cores")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
