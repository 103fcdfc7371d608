"""``subcdm sweep``: the flags, turned into a SweepSpec (orchestrator/experiments/sweep_spec.py)."""
from __future__ import annotations

import argparse
import os
import sys

from subcdm.core.config import ConfigError
from subcdm.orchestrator.experiments.sweep_cluster import ClusterError, resolve_target
from subcdm.orchestrator.experiments.sweep_runner import default_jobs, run_sweep
from subcdm.orchestrator.experiments.sweep_spec import ENGINES, SweepSpec, expand, load_spec, validate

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
    cluster = resolve_target(args.cluster)
    if cluster is not None and args.jobs is not None:
        raise ConfigError("--jobs sizes the local process pool; on a cluster the workers' "
                          "threads do (--cluster local:N for N local worker processes)")
    try:
        summary = run_sweep(spec, args.out, args.csv, args.jobs, args.quiet, cluster=cluster)
    except ClusterError as exc:          # before any run started: nothing written
        print(f"subcdm: cluster error: {exc}", file=sys.stderr)
        return 2
    print(summary["csv"])
    if summary["store_error"]:           # said by the sweep on stderr
        return 2
    if summary["interrupted"]:
        return 130
    return 1 if summary["failed"] or summary["cluster_error"] else 0


def register(sub):
    p = sub.add_parser(
        "sweep", help="many runs over axes (every list-valued setting), parallel, resumable",
        description="Many in-process (or --engine emulator) runs over axes: every list-valued "
                    "setting is an axis. Values: a comma list (leader,distributed), a range "
                    "start:stop[:step] (stop inclusive) or one value. Each finished run is "
                    "appended to a JSONL store at once; rerunning resumes.",
        epilog="examples:\n  subcdm sweep sweeps/paper-ratio.toml --reps 20 --out results/ratio.jsonl\n"
               "  subcdm sweep --strategy leader,distributed --scenario baseline,noise-20 "
               "--black 0.44 --reps 5\n  subcdm sweep sweeps/disturbances.toml --cluster local:2",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", nargs="?", help="sweep TOML: a config file whose values may be lists")
    p.add_argument("--strategy", help="e.g. leader,distributed,swarm")
    p.add_argument("--black", help="black fractions, e.g. 0.34:0.48:0.02 or 0.34,0.40")
    p.add_argument("--robots", help="e.g. 100 or 20,50,100")
    p.add_argument("--max-time", dest="max_time", help="simulated seconds per run")
    p.add_argument("--profile", help="paper,reference-code")
    p.add_argument("--scenario", help="built-in scenario names or TOML files, comma separated")
    p.add_argument("--fixed-s", dest="fixed_s",
                   help="fixed s (sets each strategy's fixed_s: leader.fixed_s, distributed.fixed_s, a plugin's own; 0 adaptive), e.g. 1:10")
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
    p.add_argument("--engine", choices=ENGINES,
                   help="in-process (default, parallel) or emulator (sequential; on a cluster "
                        "one run at a time per worker with the resource emulator=1)")
    p.add_argument("--jobs", "-j", type=int, help=f"worker processes (default: cores, here {default_jobs()})")
    p.add_argument("--cluster", metavar="ADDR|local[:N]",
                   help="run on a Dask cluster (pip install 'subcdm[cluster]'): a scheduler address "
                        "(tcp://HOST:8786), or local[:N] for N worker processes here; default "
                        "$SUBCDM_CLUSTER, unset or empty: the local process pool (--cluster '' "
                        "chooses the pool whatever the variable says)")
    p.add_argument("--out", default=os.path.join("results", "sweep.jsonl"),
                   help="results JSONL, appended run by run (default results/sweep.jsonl)")
    p.add_argument("--csv", help="summary CSV of this sweep's runs (default: the JSONL's path "
                                 "with .csv, a summary of every run in the store)")
    p.add_argument("--dry-run", action="store_true", help="list the runs and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
