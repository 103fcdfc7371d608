"""Statistical claims of issues 2 and 9, on fixed, recorded seeds (in-process
engine, the paper's setup: 100 robots, 8 x 8 m, paper profile).

1. Whole-swarm DMVD at black 34 % reaches the correct decision (white) in a
   clear majority of runs: at least 10 of 12. Under the null hypothesis "a
   coin flip" (p = 0.5) P(X >= 10 | n = 12) = 79/4096 = 0.019, so passing
   rejects it at p < 0.02.
2. Both subset strategies at black 34 % reach a decision on the same seeds
   (the first eight) with fewer decision-making robots than the whole swarm
   (which always uses all 100): fewer on average over each run, in every run,
   and at steady state in every run (a sign test: 8 of 8, p = 1/256); they are
   also right in at least 7 of 8 runs (P(X >= 7 | n = 8, p = 0.5) = 0.035).
3. Issue 9: the distributed strategy's subset grows with the difficulty and
   stays below the whole swarm: at black 34 % its steady-state DM count is
   below 100 in every run (each run decided, so the count of its last 30 s is
   its steady state), and below the count at black 48 % by an exact one-sided
   permutation test of the rank sums over the 8 + 8 seeds (p < 0.01; the
   smallest possible p is 1/12870). The runs at 48 % stop at 600 s: a run that
   has not decided by then still has s_i rising (s_i never falls), so its
   count at 600 s is at most its steady state and the comparison errs on the
   safe side.

Cost (measured on the 2-core dev machine, load average 5-8, i.e. shared):
the module takes ~4 min wall. The seeds (1..12) were fixed before looking at
outcomes.
"""
from __future__ import annotations

import math
from itertools import combinations
from statistics import mean, median

import pytest

from subcdm.core.config import build
from subcdm.orchestrator.running.inprocess import InProcessEngine

ROBOTS = 100
BLACK = 0.34
HARD = 0.48
CORRECT = 1                      # black 34 %: white is the majority colour
SEEDS = tuple(range(1, 13))      # whole-swarm runs
SUBSET_SEEDS = SEEDS[:8]         # the same seeds for the subset strategies
MAX_TIME = {"swarm": 400.0, "leader": 1000.0, "distributed": 1500.0}
HARD_MAX_TIME = 600.0


def run(strategy: str, seed: int, black: float = BLACK, max_time=None) -> dict:
    cfg = build({"strategy": strategy, "robots": ROBOTS, "black": black, "seed": seed,
                 "max_time": max_time or MAX_TIME[strategy]})
    return InProcessEngine(cfg).run()


def binomial_tail(k: int, n: int, p: float = 0.5) -> float:
    """P(X >= k) for X ~ Binomial(n, p)."""
    return sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(k, n + 1))


def ranks(values):
    """Ranks 1..n, ties sharing their mean rank."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    out = [0.0] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        for k in range(i, j + 1):
            out[order[k]] = (i + j) / 2 + 1
        i = j + 1
    return out


def permutation_p_less(x, y) -> float:
    """Exact one-sided p-value that x tends to be smaller than y: the share of
    all splits of the pooled values into len(x) and len(y) whose first part
    has a rank sum at most that of x."""
    pooled = list(x) + list(y)
    r = ranks(pooled)
    observed = sum(r[: len(x)])
    splits = list(combinations(range(len(pooled)), len(x)))
    hits = sum(1 for c in splits if sum(r[i] for i in c) <= observed + 1e-9)
    return hits / len(splits)


@pytest.fixture(scope="module")
def swarm_runs():
    return {seed: run("swarm", seed) for seed in SEEDS}


@pytest.fixture(scope="module")
def subset_runs():
    """strategy -> seed -> result at black 34 %."""
    return {s: {seed: run(s, seed) for seed in SUBSET_SEEDS} for s in ("leader", "distributed")}


@pytest.fixture(scope="module")
def distributed_hard():
    return {seed: run("distributed", seed, HARD, HARD_MAX_TIME) for seed in SUBSET_SEEDS}


def test_binomial_and_permutation_thresholds_are_significant():
    assert binomial_tail(10, 12) == pytest.approx(79 / 4096)
    assert binomial_tail(10, 12) < 0.02
    assert binomial_tail(7, 8) == pytest.approx(9 / 256) and binomial_tail(7, 8) < 0.05
    assert ranks([3, 1, 3, 2]) == [3.5, 1.0, 3.5, 2.0]
    assert permutation_p_less(range(8), range(8, 16)) == pytest.approx(1 / math.comb(16, 8))
    assert permutation_p_less(range(8, 16), range(8)) == 1.0
    assert 0.3 < permutation_p_less([1, 4, 5, 8], [2, 3, 6, 7]) < 0.7


@pytest.mark.slow
def test_whole_swarm_decides_correctly_in_a_clear_majority(swarm_runs):
    outcomes = {seed: (r["decision"], r["decision_time_s"]) for seed, r in swarm_runs.items()}
    correct = sum(1 for r in swarm_runs.values() if r["correct"] is True)
    assert correct >= 10, outcomes
    for r in swarm_runs.values():
        assert r["black"] == BLACK and r["robots"] == ROBOTS
        if r["decision"] is not None:
            assert r["correct"] == (r["decision"] == CORRECT)
            # the paper's rule: >= 80 % for >= 30 s, so never before 30 s
            assert 30.0 <= r["decision_time_s"] <= r["sim_time_s"]
            assert r["dm_robots_steady"] == ROBOTS           # everyone decides


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["leader", "distributed"])
def test_subset_strategy_decides_with_fewer_robots(strategy, swarm_runs, subset_runs):
    runs = subset_runs[strategy]
    report = {seed: (r["decision"], r["decision_time_s"], r["dm_robots_steady"],
                     round(mean(r["dm_robots_per_s"]), 1), r["final_s"])
              for seed, r in runs.items()}
    print(f"\nMEASURED {strategy}, black {BLACK}, seed: (decision, time s, DM steady, "
          f"DM mean, final s): {report}")
    per_run = {}
    for seed, r in runs.items():
        assert r["decision"] is not None, (seed, report)
        swarm_dm = mean(swarm_runs[seed]["dm_robots_per_s"])
        assert swarm_dm == ROBOTS
        per_run[seed] = mean(r["dm_robots_per_s"])
        assert per_run[seed] < swarm_dm, (seed, report)
        # below the whole swarm at steady state too, in every run (p = 1/256)
        assert r["dm_robots_steady"] < swarm_runs[seed]["dm_robots_steady"], (seed, report)
    assert mean(per_run.values()) < 0.8 * ROBOTS, report
    # accuracy comparable to the whole swarm
    assert sum(1 for r in runs.values() if r["correct"] is True) >= 7, report
    if strategy == "leader":
        # decided with s grown beyond the first step
        assert all(r["final_s"] >= 2 for r in runs.values()), report


@pytest.mark.slow
def test_distributed_subset_grows_with_difficulty_and_stays_below_the_swarm(
        subset_runs, distributed_hard):
    easy = subset_runs["distributed"]
    report = {"0.34": {s: (r["decision_time_s"], r["dm_robots_steady"], r["final_s"])
                       for s, r in easy.items()},
              "0.48": {s: (r["decision_time_s"], r["dm_robots_steady"], r["final_s"])
                       for s, r in distributed_hard.items()}}
    x = [easy[s]["dm_robots_steady"] for s in SUBSET_SEEDS]
    y = [distributed_hard[s]["dm_robots_steady"] for s in SUBSET_SEEDS]
    print(f"\nMEASURED distributed DM robots steady, seeds {SUBSET_SEEDS}: black {BLACK}: {x}; "
          f"black {HARD} (<= {HARD_MAX_TIME:.0f} s): {y}; p = {permutation_p_less(x, y):.2g}")
    assert all(r["decision"] is not None for r in easy.values()), report   # at steady state
    assert max(x) < ROBOTS, report
    p = permutation_p_less(x, y)
    assert p < 0.01, (p, report)
    assert median(x) < median(y), report
