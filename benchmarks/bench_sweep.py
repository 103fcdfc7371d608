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
pool; and the wall-time difference, which the machine's load makes noisy.
Then --tiny-runs N runs of 6 robots for 1 s on the cluster give the cost of one
task alone (the rest of the overhead is the cluster's cost per second of being
up, which a longer run pays more of):

    python benchmarks/bench_sweep.py --cluster local:2 --strategy leader,distributed \
        --black 0.34,0.44 --reps 2          # 8 runs each, 100 robots, the paper's run length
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

from subcdm.orchestrator.experiments.sweep_runner import default_jobs, run_sweep  # noqa: E402
from subcdm.orchestrator.experiments.sweep_spec import load_spec  # noqa: E402
from subcdm.orchestrator.experiments.sweep_store import read_rows  # noqa: E402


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
    p.add_argument("--rounds", type=int, default=1,
                   help="with --cluster: pool, cluster, pool, cluster, ... (the load drifts)")
    p.add_argument("--tiny-runs", dest="tiny_runs", type=int, default=100,
                   help="with --cluster: this many tiny runs after, for the cost of one task (0: none)")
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
    import subcdm.orchestrator.experiments.sweep_cluster  # noqa: F401
    import subcdm.orchestrator.running.inprocess  # noqa: F401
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


def _timed_cluster_sweep(client, spec, out, address) -> dict:
    """A sweep on the cluster with the CPU of every part: this process (the
    client; with local:N also the scheduler and the nannies), the scheduler if
    elsewhere, the workers."""
    me = os.getpid()
    p0 = _cluster_cpu(client, me)
    load0 = os.getloadavg()
    cpu0, t0 = _cpu_self(), time.perf_counter()
    s = run_sweep(spec, out, quiet=True, cluster=address)
    wall, client_cpu = time.perf_counter() - t0, _cpu_self() - cpu0
    p1 = _cluster_cpu(client, me)
    worker_pids = {w for w, _ in client.run(_process_cpu).values()}
    rows, run_cpu, size = _rows_stats(out)
    return {"summary": s, "rows": rows, "runs": s["ran"], "failed": s["failed"],
            "wall_s": round(wall, 2), "runs_per_s": round(s["ran"] / wall, 4),
            "client_cpu_s": round(client_cpu, 3),
            "scheduler_cpu_s": round(_delta(p0, {p: c for p, c in p1.items()
                                                 if p not in worker_pids}), 3),
            "workers_cpu_s": round(_delta(p0, {p: c for p, c in p1.items() if p in worker_pids}), 3),
            "run_cpu_s": round(run_cpu, 3), "loadavg_start": load0,
            "loadavg_end": os.getloadavg(), "row_bytes_mean": round(size)}


def compare_with_cluster(args) -> int:
    import logging

    import distributed

    from subcdm.orchestrator.experiments.sweep_cluster import parse_target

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

    pools, clusters, hashes = [], [], []
    for k in range(args.rounds):
        # 1. the local pool, while no cluster exists here (its CPU is all the pool's)
        out = os.path.join(tmp, f"pool-{k}.jsonl")
        load0 = os.getloadavg()
        cpu0, t0 = cpu_seconds(), time.perf_counter()
        s = run_sweep(spec, out, jobs=threads, quiet=True)
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
        rows, run_cpu, _ = _rows_stats(out)
        hashes.append({r["key"]: r["trace_sha256"] for r in rows})
        pools.append({"jobs": s["jobs"], "runs": s["ran"], "wall_s": round(wall, 2),
                      "cpu_s": round(cpu, 3), "run_cpu_s": round(run_cpu, 3),
                      "loadavg_start": load0, "loadavg_end": os.getloadavg()})
        # 2. the cluster (started for the round: none runs during the pool's turn)
        local = None
        if kind == "local":
            local = distributed.LocalCluster(n_workers=threads, threads_per_worker=1,
                                             processes=True, dashboard_address=None,
                                             silence_logs=logging.ERROR)
            address = local.scheduler_address
        else:
            address = arg
        client = distributed.Client(address, set_as_default=False)
        try:
            client.wait_for_workers(1, timeout=120)
            workers = client.scheduler_info(n_workers=-1)["workers"]
            res.update({"cluster_workers": len(workers), "cluster_hosts":
                        len({w["host"] for w in workers.values()}),
                        "cluster_threads": sum(w["nthreads"] for w in workers.values())})
            client.run(_warm)
            c = _timed_cluster_sweep(client, spec, os.path.join(tmp, f"cluster-{k}.jsonl"), address)
            hashes.append({r["key"]: r["trace_sha256"] for r in c.pop("rows")})
            s = c.pop("summary")
            clusters.append(c)
            if s["cluster_error"] or s["ran"] != pools[-1]["runs"]:
                print(json.dumps({"pool": pools, "cluster": clusters}, indent=1))
                print(f"the cluster did not run every run: {s['cluster_error'] or s}")
                return 1
            # the cost of one task alone: many tiny runs (6 robots, 1 s), whose own
            # CPU is a few ms, through the same path (submit, run, row back, fsync)
            if args.tiny_runs and k == args.rounds - 1:
                tiny = load_spec(None, {"strategy": "swarm", "robots": "6", "max_time": "1"},
                                 {"reps": args.tiny_runs, "seed0": args.seed0})
                t = _timed_cluster_sweep(client, tiny, os.path.join(tmp, "tiny.jsonl"), address)
                t.pop("rows"), t.pop("summary")
                res["tiny_runs"] = t
        finally:
            client.close()
            if local is not None:
                local.close()

    def total(rounds):
        out = {f: round(sum(r[f] for r in rounds), 3) for f in rounds[0]
               if isinstance(rounds[0][f], (int, float))}
        out["runs_per_s"] = round(out["runs"] / out["wall_s"], 4)
        if "row_bytes_mean" in out:                  # a mean, not a sum
            out["row_bytes_mean"] = round(out["row_bytes_mean"] / len(rounds))
        out["loadavg_start"] = [r["loadavg_start"] for r in rounds]
        out["rounds"] = rounds
        return out
    res["pool"], res["cluster_run"] = total(pools), total(clusters)
    res["pool"]["jobs"] = threads
    same = all(h == hashes[0] for h in hashes)
    n = res["pool"]["runs"]
    c = res["cluster_run"]
    run_mean = c["run_cpu_s"] / n
    central = (c["client_cpu_s"] + c["scheduler_cpu_s"]) / n      # serial, in one place
    on_workers = (c["workers_cpu_s"] - c["run_cpu_s"]) / n         # spread over the workers
    over_cl = central + on_workers
    over_pool = (res["pool"]["cpu_s"] - res["pool"]["run_cpu_s"]) / n
    wall_extra = (c["wall_s"] - res["pool"]["wall_s"]) * threads / n
    pct = lambda x: round(100 * x / run_mean, 2)  # noqa: E731
    res.update({"traces_equal": same, "run_cpu_mean_s": round(run_mean, 3),
                "overhead_cpu_per_run_s": round(over_cl, 4), "overhead_pct_of_run_cpu": pct(over_cl),
                "central_cpu_per_run_s": round(central, 4),
                "worker_overhead_cpu_per_run_s": round(on_workers, 4),
                "pool_overhead_cpu_per_run_s": round(over_pool, 4),
                "pool_overhead_pct_of_run_cpu": pct(over_pool),
                "wall_overhead_per_run_core_s": round(wall_extra, 3),
                "wall_overhead_pct_of_run_cpu": round(100 * wall_extra / run_mean, 1)})
    if "tiny_runs" in res:
        t = res["tiny_runs"]
        res["per_task_central_cpu_s"] = round((t["client_cpu_s"] + t["scheduler_cpu_s"]) / t["runs"], 5)
        res["per_task_worker_cpu_s"] = round((t["workers_cpu_s"] - t["run_cpu_s"]) / t["runs"], 5)
    print(json.dumps(res, indent=1))
    loads = " / ".join(f"{a[0]:.2f} (pool), {b[0]:.2f} (cluster)"
                       for a, b in zip(res["pool"]["loadavg_start"], c["loadavg_start"]))
    print(f"\nmachine: {default_jobs()} cores; 1-min load average at each start, round by "
          f"round: {loads}; {args.rounds} round(s) of {n // args.rounds} runs each ({args.robots} "
          f"robots, {run_mean:.2f} CPU s per run), trace hashes "
          f"{'equal' if same else 'DIFFERENT'} (pool and cluster, every round)")
    print(f"local pool, {res['pool']['jobs']} processes:  {res['pool']['runs_per_s']:.4f} runs/s "
          f"({res['pool']['wall_s']} s wall)")
    print(f"cluster {args.cluster} ({res['cluster_workers']} workers, {res['cluster_threads']} "
          f"threads, {res['cluster_hosts']} host(s)): {c['runs_per_s']:.4f} runs/s "
          f"({c['wall_s']} s wall)")
    print(f"cluster overhead per run: {1000 * over_cl:.0f} ms CPU = {pct(over_cl):.2f} % of a "
          f"run's CPU time (target < 5 %): client + scheduler {1000 * central:.0f} ms (with "
          f"local:N the nannies too), on the workers {1000 * on_workers:.0f} ms; row "
          f"{c['row_bytes_mean']} bytes. The pool's own: {1000 * over_pool:.0f} ms "
          f"({pct(over_pool):.2f} %).")
    print(f"wall-time difference: {wall_extra:+.2f} core-s per run "
          f"({res['wall_overhead_pct_of_run_cpu']:+.1f} %; load-dependent)")
    if "tiny_runs" in res:
        t, per = res["tiny_runs"], res["per_task_central_cpu_s"]
        print(f"one task alone ({t['runs']} tiny runs, {t['runs_per_s']:.1f} runs/s): client + "
              f"scheduler {1000 * per:.1f} ms CPU, workers {1000 * res['per_task_worker_cpu_s']:.1f} "
              f"ms. With hosts the workers' part stays per run on each host; the rest of the "
              f"overhead above is the cluster's cost per second of being up (heartbeats, the "
              f"nannies' memory watch), which a longer run pays more of; the per-task part is "
              f"serial in the client and the scheduler: one core of theirs keeps up with "
              f"~{run_mean / per:.0f} busy worker cores at {run_mean:.1f} CPU s per run.")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
