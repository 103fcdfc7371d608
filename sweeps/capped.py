"""The runs of a sweep store that reached their time cap and have no rerun
under a longer one yet, as `subcdm sweep` arguments, one cell per line:

    python sweeps/capped.py docs/sweep/ratio.jsonl.gz [--reruns docs/sweep/long-cap.jsonl]
    --strategy leader --black 0.48 --seeds 381472332,1347748915

sweeps/long-cap.sh reruns each line with its sweep file and a 3000 s cap
(issue 30), so the store's capped runs are found from the rows themselves,
not listed by hand. Only DMVD runs of one profile (``--profile``, the paper's
by default: the verdicts' rows); a run counts as capped as fidelity.md counts
it (`fidelity._capped`).
"""
from __future__ import annotations

import argparse
import os
import sys

from subcdm.orchestrator.reports.fidelity import _capped, _identity
from subcdm.orchestrator.reports.rows import load_rows, method_of, profile_of, scenario_of


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("store", help="a sweep store (.jsonl or .jsonl.gz)")
    ap.add_argument("--reruns", default=None,
                    help="the long-cap store: runs already rerun there are left out")
    ap.add_argument("--profile", default="paper")
    args = ap.parse_args(argv)
    if not os.path.exists(args.store):
        print(f"capped.py: no such store: {args.store}", file=sys.stderr)
        return 2
    rows = [r for r in load_rows(args.store)
            if profile_of(r) == args.profile and method_of(r) == "dmvd"]
    done = set()
    if args.reruns and os.path.exists(args.reruns):
        done = {_identity(r) for r in load_rows(args.reruns)}
    cells = {}
    for r in rows:
        if not _capped(r) or _identity(r) in done:
            continue
        point = r.get("point") or {}
        # a disturbance row names its scenario (the sweep file has that axis);
        # a ratio row names none and its sweep file has no such axis
        scenario = scenario_of(r) if r.get("scenario") is not None else None
        key = (point.get("strategy"), scenario, point.get("black"))
        cells.setdefault(key, []).append(r["seed"])
    for (strategy, scenario, black), seeds in sorted(cells.items(), key=str):
        line = f"--strategy {strategy} --black {black:g}"
        if scenario is not None:
            line += f" --scenario {scenario}"
        print(line + f" --seeds {','.join(str(s) for s in sorted(seeds))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
