"""Committed sweep rows rerun with today's engine give their stored trace
hashes (issue 27: a speed-up must not change a single trace). The check
itself is benchmarks/check_sweep_traces.py; the slow case reruns 60 rows."""
from __future__ import annotations

import copy
import importlib.util
import io
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _checker():
    spec = importlib.util.spec_from_file_location(
        "check_sweep_traces", os.path.join(ROOT, "benchmarks", "check_sweep_traces.py"))
    mod = importlib.util.module_from_spec(spec)
    # registered by its name, so that --jobs' worker processes can unpickle its
    # functions (as when the command runs as a script)
    sys.modules["check_sweep_traces"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
def test_cheapest_committed_rows_rerun_to_their_hashes_and_a_cut_run_does_not():
    """The 2 cheapest groups' rows (real runs, 100 robots) match; the control:
    the first of them cut to half its simulated time (a real rerun, whose
    trace is the first half of the stored one) is reported as differing, by name."""
    check = _checker()
    chosen = check.sample(check.committed_stores(), 2)
    assert len(chosen) == 2 and len({(s, r["key"]) for s, r in chosen}) == 2
    out = io.StringIO()
    assert check.check(chosen, out=out) == [], out.getvalue()
    assert out.getvalue().count("equal") == 2
    store, row = chosen[0]
    changed = copy.deepcopy(row)
    changed["config"]["max_time"] = round(row["sim_time_s"] / 2, 1)
    out = io.StringIO()
    bad = check.check([(store, changed)], out=out)
    assert [(s, r["key"]) for s, r, _ in bad] == [(store, row["key"])]
    assert "DIFFER" in out.getvalue()


def test_the_sample_spreads_over_the_stores_groups():
    """60 rows: no group gives two before each has given one; every strategy
    and at least 10 stores are in it (a sample of one store would pass with
    one broken strategy)."""
    check = _checker()
    chosen = check.sample(check.committed_stores(), 60)
    groups = [(s, r["strategy"], str(r.get("scenario"))) for s, r in chosen]
    assert len(chosen) == 60 and len(set(groups)) == 60
    assert {r["strategy"] for _, r in chosen} == {"swarm", "leader", "distributed"}
    assert len({s for s, _ in chosen}) >= 10


@pytest.mark.slow
def test_committed_sweep_rows_rerun_to_their_trace_hashes():
    """24 rows, the cheapest of their (store, strategy, scenario) groups, in
    the suite; the issue's sample of >= 50 is the command
    ``benchmarks/check_sweep_traces.py --rows 60 --jobs 2`` (about 10 min of
    CPU), run for a change of the hot path (docs/speed.md)."""
    check = _checker()
    assert check.main(["--rows", "24", "--jobs", "2"]) == 0
