"""Statistical claims of issue 2, on fixed, recorded seeds (in-process engine,
the paper's setup: 100 robots, 8 x 8 m, black 34 %).

1. Whole-swarm DMVD reaches the correct decision (white) in a clear majority
   of runs: at least 10 of 12. Under the null hypothesis "a coin flip"
   (p = 0.5) P(X >= 10 | n = 12) = 79/4096 = 0.019, so passing rejects it at
   p < 0.02.
2. Both subset strategies reach a decision on the same seeds (the first
   eight) with fewer decision-making robots than the whole swarm (which
   always uses all 100): fewer on average over each run, in every run, and
   clearly fewer (< 80 % of the swarm) on average over the seeds. They are
   also right in at least 7 of 8 runs (P(X >= 7 | n = 8, p = 0.5) = 0.035).

Cost (measured on the 2-core dev machine, idle): a swarm run ~1 s, a
leader-based run ~5 s (it decides after 260-500 simulated s), a distributed
run ~2.5 s; the module takes ~1.2 min idle, ~2 min when the machine is busy.
The seeds (1..12) were fixed before looking at outcomes.
"""
from __future__ import annotations

import math
from statistics import mean

import pytest

from core.config import build
from orchestrator.running.inprocess import InProcessEngine

ROBOTS = 100
BLACK = 0.34
CORRECT = 1                      # black 34 %: white is the majority colour
SEEDS = tuple(range(1, 13))      # whole-swarm runs
SUBSET_SEEDS = SEEDS[:8]         # the same seeds for the subset strategies
MAX_TIME = {"swarm": 400.0, "leader": 1000.0, "distributed": 500.0}


def run(strategy: str, seed: int) -> dict:
    cfg = build({"strategy": strategy, "robots": ROBOTS, "black": BLACK, "seed": seed,
                 "max_time": MAX_TIME[strategy]})
    return InProcessEngine(cfg).run()


def binomial_tail(k: int, n: int, p: float = 0.5) -> float:
    """P(X >= k) for X ~ Binomial(n, p)."""
    return sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(k, n + 1))


@pytest.fixture(scope="module")
def swarm_runs():
    return {seed: run("swarm", seed) for seed in SEEDS}


def test_binomial_thresholds_are_significant():
    assert binomial_tail(10, 12) == pytest.approx(79 / 4096)
    assert binomial_tail(10, 12) < 0.02
    assert binomial_tail(7, 8) == pytest.approx(9 / 256) and binomial_tail(7, 8) < 0.05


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


@pytest.mark.parametrize("strategy", ["leader", "distributed"])
def test_subset_strategy_decides_with_fewer_robots(strategy, swarm_runs):
    runs = {seed: run(strategy, seed) for seed in SUBSET_SEEDS}
    report = {seed: (r["decision"], r["decision_time_s"], r["dm_robots_steady"],
                     round(mean(r["dm_robots_per_s"]), 1), r["final_s"])
              for seed, r in runs.items()}
    per_run = {}
    for seed, r in runs.items():
        assert r["decision"] is not None, (seed, report)
        swarm_dm = mean(swarm_runs[seed]["dm_robots_per_s"])
        assert swarm_dm == ROBOTS
        per_run[seed] = mean(r["dm_robots_per_s"])
        assert per_run[seed] < swarm_dm, (seed, report)
        assert r["dm_robots_steady"] <= ROBOTS
    assert mean(per_run.values()) < 0.8 * ROBOTS, report
    # accuracy comparable to the whole swarm
    assert sum(1 for r in runs.values() if r["correct"] is True) >= 7, report
    if strategy == "leader":
        # the leader's final decision came with s grown beyond the first step
        assert all(r["final_s"] >= 2 for r in runs.values()), report
        assert mean(r["dm_robots_steady"] for r in runs.values()) < ROBOTS, report
