"""Rerun committed sweep rows and compare their trace hashes (issue 27).

    python benchmarks/check_sweep_traces.py                 # >= 50 rows, every store
    python benchmarks/check_sweep_traces.py --rows 80 --jobs 2
    python benchmarks/check_sweep_traces.py --store docs/sweep/ratio.jsonl.gz --rows 5

Every row of a committed store (docs/sweep/*.jsonl.gz, docs/sweep/*/*.jsonl.gz
except in-progress/) carries its whole config and the SHA-256 of its trace.
A speed-up must leave every one of them unchanged, so this reruns a sample
with the in-process engine of this tree and compares. The sample is
deterministic and spread: the rows are grouped by (store, strategy,
scenario) and each group gives its shortest rows in turn (fewest ticks, then
its key), round-robin over the groups, until ``--rows`` are chosen, so no
group gives a second row before every group has given one; the groups are
taken cheapest first (by their shortest row), so a sample smaller than the
82 groups of today's stores skips the longest ones (the long-cap store's).
Exit status 0 if every hash is equal, 1 if any differs (each one named), 2
on bad input.
"""
from __future__ import annotations

import argparse
import glob
import gzip
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def committed_stores(root: str = ROOT) -> list:
    """The committed, finished stores (in-progress/ is not read by anything)."""
    found = glob.glob(os.path.join(root, "docs", "sweep", "*.jsonl.gz")) + \
        glob.glob(os.path.join(root, "docs", "sweep", "*", "*.jsonl.gz"))
    return sorted(p for p in found if os.sep + "in-progress" + os.sep not in p)


def read_rows(path: str) -> list:
    with gzip.open(path, "rt") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def sample(stores: list, count: int) -> list:
    """(store, row) pairs: ``count`` rows, round-robin over the (store,
    strategy, scenario) groups, shortest rows first within a group."""
    groups = {}
    for path in stores:
        for row in read_rows(path):
            if row.get("engine") != "in-process" or not row.get("trace_sha256"):
                continue
            key = (os.path.relpath(path, ROOT), row.get("strategy"), str(row.get("scenario")))
            groups.setdefault(key, []).append(row)
    order = lambda r: (r.get("ticks", 0), r["key"], r.get("rep", 0))   # noqa: E731
    # the groups by their shortest row: a sample smaller than the groups
    # takes the cheapest groups' rows
    listed = sorted(((name, sorted(rows, key=order)) for (name, _, _), rows in
                     sorted(groups.items())), key=lambda g: order(g[1][0]))
    names = [name for name, _ in listed]
    queues = [q for _, q in listed]
    chosen, depth = [], 0
    while len(chosen) < count and any(depth < len(q) for q in queues):
        for name, q in zip(names, queues):
            if depth < len(q) and len(chosen) < count:
                chosen.append((name, q[depth]))
        depth += 1
    return chosen


def rerun(row: dict) -> str:
    """The trace hash of ``row``'s config run by this tree's in-process engine."""
    from subcdm.core.config import from_dict
    from subcdm.orchestrator.running.inprocess import InProcessEngine
    result = InProcessEngine(from_dict(row["config"])).run()
    return result["trace_sha256"]


def _check(item):
    store, row = item
    t0 = time.process_time()
    got = rerun(row)
    return store, row, got, time.process_time() - t0


def check(chosen: list, jobs: int = 1, out=sys.stdout) -> list:
    """Rerun ``chosen`` (from ``sample``); the mismatches as (store, row, hash)."""
    bad = []
    run = map if jobs <= 1 else ProcessPoolExecutor(jobs).map
    for k, (store, row, got, cpu) in enumerate(run(_check, chosen), 1):
        same = got == row["trace_sha256"]
        if not same:
            bad.append((store, row, got))
        print(f"{k:>3} {'equal ' if same else 'DIFFER'} {store} {row.get('strategy')} "
              f"{row.get('scenario')} key {row['key']} rep {row.get('rep')} "
              f"{row.get('ticks')} ticks, {cpu:.1f} CPU s", file=out, flush=True)
    return bad


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rows", type=int, default=60, help="rows to rerun (default 60)")
    p.add_argument("--store", action="append",
                   help="a store to sample (repeatable; default: every committed store)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    args = p.parse_args(argv)
    stores = args.store or committed_stores()
    for path in stores:
        if not os.path.isfile(path):
            print(f"check_sweep_traces: no such store: {path}", file=sys.stderr)
            return 2
    if args.rows < 1:
        print("check_sweep_traces: --rows must be at least 1", file=sys.stderr)
        return 2
    chosen = sample(stores, args.rows)
    t0 = time.perf_counter()
    bad = check(chosen, args.jobs)
    print(f"{len(chosen) - len(bad)} of {len(chosen)} rows rerun with the same trace hash "
          f"({len({s for s, _ in chosen})} stores, {time.perf_counter() - t0:.0f} s wall)")
    for store, row, got in bad:
        print(f"DIFFER: {store} key {row['key']} rep {row.get('rep')}: stored "
              f"{row['trace_sha256']}, rerun {got}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
