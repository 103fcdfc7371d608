"""Every verdict of fidelity.md can fail (issue 17): for each claim, rows on
which it holds and rows on which it is false (a negative control), and the
verdict must tell them apart. Synthetic rows, seeded; the statistics are the
report's own (orchestrator/reports/stats.py)."""
import numpy as np
import pytest

from orchestrator.reports import robustness
from orchestrator.reports.fidelity import claim_accuracy, claim_fixed_s, fidelity_markdown
from orchestrator.reports.rows import load_rows
from orchestrator.reports.stats import Paired, newcombe

SEEDS = range(20)


def row(strategy, black, seed, *, scenario="baseline", dm=50.0, time_s=300.0, correct=True,
        fixed_s=0, noise=0.0, comm=None, faults=None, down=0.0, counts=None, series=None):
    r = {"key": f"{strategy}-{black}-{seed}-{scenario}-{fixed_s}-{noise}", "status": "complete",
         "strategy": strategy, "black": black, "seed": seed, "rep": seed, "robots": 100,
         "profile": "paper", "scenario": scenario,
         "point": {"strategy": strategy, "black": black, "scenario": scenario,
                   **({"fixed_s": fixed_s} if fixed_s else {})},
         "decision": None if time_s is None else 1, "correct": correct if time_s else None,
         "decision_time_s": time_s, "dm_robots_steady": float(dm), "sim_time_s": 1500.0,
         "dm_robots_per_s": series if series is not None else [dm] * 200,
         "robot_time_down_fraction": down, "leader_changes": 0,
         "config": {"max_time": 1500.0, "noise": {"ground": noise},
                    "comm": comm or {"drop": 0.0, "period": 1},
                    "faults": faults or {"malfunction_up_mean_s": 0.0, "crash_robots": 0,
                                         "leader_down_at_s": -1.0, "malfunction_prob": 0.0},
                    "controller": {"leader": {"fixed_s": fixed_s if strategy == "leader" else 0},
                                   "distributed": {"p_step": 0.1, "fixed_s":
                                                   fixed_s if strategy == "distributed" else 0}}}}
    if counts is not None:
        r["coverage"] = {"cells": len(counts), "cell_m": 8.0 / len(counts), "window_s": 500.0,
                         "samples": 500, "counts": counts.tolist()}
    return r


# ------------------------------------------------------------- the statistics

def test_newcombe_interval_and_paired_effects():
    d, lo, hi = newcombe(14, 20, 20, 20)
    assert d == pytest.approx(-0.3) and lo == pytest.approx(-0.519, abs=0.005)
    assert hi == pytest.approx(-0.0765, abs=0.005)         # wholly below 0
    d, lo, hi = newcombe(19, 20, 20, 20)
    assert lo < 0 < hi
    rng = np.random.default_rng(1)
    base = rng.normal(50, 8, 20)
    up = Paired(base + 5 + rng.normal(0, 2, 20), base)
    assert up.up and not up.down and up.lo > 0 and 0.05 < up.rel < 0.15
    flat = Paired(base + rng.normal(0, 2, 20), base)
    assert not flat.up and not flat.down and flat.lo < 0 < flat.hi
    # the same numbers give the same result (seeded)
    assert Paired(base + 1, base).p_up == Paired(base + 1, base).p_up


# ------------------------------------------------------------- baseline claims

def accuracy_rows(subset_correct, swarm_correct=20, blacks=(0.34, 0.40, 0.48)):
    rows = []
    for black in blacks:
        for seed in SEEDS:
            for s in ("leader", "distributed"):
                k = subset_correct.get(black, 20) if isinstance(subset_correct, dict) else subset_correct
                rows.append(row(s, black, seed, correct=seed < k))
            rows.append(row("swarm", black, seed, correct=seed < swarm_correct))
    return rows


def test_accuracy_non_inferiority_can_fail():
    assert claim_accuracy(accuracy_rows(20))[0].startswith("holds")
    eight = tuple(round(0.34 + 0.02 * i, 2) for i in range(8))   # the paper's 160 runs
    assert claim_accuracy(accuracy_rows(19, 20, blacks=eight))[0].startswith("holds")
    # 57/60 against 60/60: a loss of more than 10 points cannot be excluded
    assert claim_accuracy(accuracy_rows(19, 20))[0].startswith("not shown")
    # the negative control of issue 17: 14/20 against 20/20 at one point, whose
    # Wilson intervals overlap ([48, 86] and [84, 100])
    verdict = claim_accuracy(accuracy_rows({0.40: 14}))[0]
    assert verdict.startswith("does not hold") and "at 0.40 (14/20 against 20/20)" in verdict
    # 16/20 everywhere: no point significantly below, but pooled the loss of
    # 20 points is more than the margin
    verdict = claim_accuracy(accuracy_rows(16))[0]
    assert not verdict.startswith("holds"), verdict


def fixed_rows(strategy, curve, s_values, spread=3.0, seed=5):
    rng = np.random.default_rng(seed)
    rows = []
    for s in s_values:
        for k in SEEDS:
            v = curve(s) + rng.normal(0, spread)
            rows.append(row(strategy, 0.44, k, dm=v, fixed_s=s, series=[0] * 100 + [v] * 300))
    return rows


def saturating(s):
    return 90 * (1 - np.exp(-s / 3.2))


def test_plateau_check_fails_on_a_linear_curve():
    verdict = claim_fixed_s(fixed_rows("leader", lambda s: 10 * s, range(1, 11)), "leader")[0]
    assert verdict.startswith("does not hold: grows, but no plateau"), verdict
    verdict = claim_fixed_s(fixed_rows("leader", lambda s: 8 * s, range(1, 15)), "leader")[0]
    assert verdict.startswith("does not hold: grows, but no plateau"), verdict
    # a curve that levels off, swept far enough to see it
    verdict = claim_fixed_s(fixed_rows("leader", lambda s: min(10 * s, 90), range(1, 15)),
                            "leader")[0]
    assert verdict.startswith("holds: grows with s, then plateaus from s = 9"), verdict
    # no growth at all
    verdict = claim_fixed_s(fixed_rows("leader", lambda s: 40, range(1, 15)), "leader")[0]
    assert verdict.startswith("does not hold: no growth"), verdict


def test_linear_check_fails_on_a_saturating_curve():
    ok = claim_fixed_s(fixed_rows("distributed", lambda s: 10 * s, range(1, 11)), "distributed")[0]
    assert ok.startswith("holds"), ok
    # the negative control of issue 17: a leader-like curve (r^2 > 0.9, mean
    # slope near 10) is not linear
    bent = fixed_rows("distributed", lambda s: 12 * s if s <= 5 else 60 + 6 * (s - 5), range(1, 11))
    verdict = claim_fixed_s(bent, "distributed")[0]
    assert verdict.startswith("does not hold") and "it bends" in verdict, verdict
    wrong = claim_fixed_s(fixed_rows("distributed", lambda s: 5 * s, range(1, 11)), "distributed")[0]
    assert verdict.startswith("does not hold") and "slope" in wrong


# ------------------------------------------------------------- robustness

def noise_rows(dm_per_noise=40.0, time_per_noise=500.0, wrong_from=1.0, blacks=(0.40, 0.44),
               wrong_seeds=None):
    rng = np.random.default_rng(7)
    rows = []
    for black in blacks:
        for seed in SEEDS:
            for s in ("leader", "distributed", "swarm"):
                base = 40 + rng.normal(0, 5)
                for lv, sc in ((0.0, "baseline"), (0.1, "noise-10"), (0.2, "noise-20"),
                               (0.3, "noise-30"), (0.4, "noise-40")):
                    rows.append(row(s, black, seed, scenario=sc, noise=lv,
                                    dm=base + dm_per_noise * lv + rng.normal(0, 4),
                                    time_s=300 + time_per_noise * lv + rng.normal(0, 40),
                                    correct=not (lv >= wrong_from and (
                                        seed % 2 if wrong_seeds is None
                                        else seed in wrong_seeds))))
    return rows


def test_r1_noise_verdict_can_fail():
    assert robustness.claim_noise(noise_rows())[0].startswith("holds")
    flat = robustness.claim_noise(noise_rows(dm_per_noise=-30))[0]
    assert flat.startswith("does not hold") and "DM robots vs noise" in flat
    fast = robustness.claim_noise(noise_rows(time_per_noise=-400))[0]
    assert fast.startswith("does not hold") and "decision time vs noise" in fast
    # half the runs wrong already at 10 % noise: accuracy does not hold
    wrong = robustness.claim_noise(noise_rows(wrong_from=0.1))[0]
    assert wrong.startswith("does not hold") and "accuracy" in wrong
    # wrong only at 30-40 % (beyond moderate): still holds
    assert robustness.claim_noise(noise_rows(wrong_from=0.3))[0].startswith("holds")
    # one seed of 20 wrong from 10 % noise on (-5 points): not significantly
    # below at any fraction, but non-inferiority is not shown either
    few = robustness.claim_noise(noise_rows(wrong_from=0.1, wrong_seeds=SEEDS[:1]))[0]
    assert few.startswith("not shown") and "pooled over the black fractions" in few, few


def comm_rows(leader_change=-15.0, dist_change=12.0, slower=150.0, leader_wrong=8):
    rng = np.random.default_rng(8)
    rows = []
    for black in (0.40, 0.44):
        for seed in SEEDS:
            for s in ("leader", "distributed", "swarm"):
                base = 45 + rng.normal(0, 6)
                t = 400 + rng.normal(0, 50)
                rows.append(row(s, black, seed, dm=base, time_s=t))
                change = {"leader": leader_change, "distributed": dist_change}.get(s, 0.0)
                for sc in ("comm-period-10", "comm-reduced"):
                    rows.append(row(s, black, seed, scenario=sc, comm={"drop": 0.5, "period": 5},
                                    dm=base + change + rng.normal(0, 4),
                                    time_s=t + slower + rng.normal(0, 40),
                                    correct=not (s == "leader" and seed < leader_wrong)))
    return rows


def test_r2_reduced_communication_verdict_can_fail():
    assert robustness.claim_comm(comm_rows())[0].startswith("holds")
    shrink = robustness.claim_comm(comm_rows(dist_change=-10))[0]
    assert shrink.startswith("does not hold") and "distributed" in shrink
    faster = robustness.claim_comm(comm_rows(slower=-100))[0]
    assert faster.startswith("does not hold") and "decision time" in faster
    # the leader's accuracy does not drop: its quality part fails
    quality = robustness.claim_comm(comm_rows(leader_wrong=0))[0]
    assert quality.startswith("does not hold") and "correct" in quality


def fault_rows(leader_rel=-0.4, dist_rel=-0.1, down=0.1):
    rng = np.random.default_rng(9)
    rows = []
    for black in (0.40, 0.44):
        for seed in SEEDS:
            for s, rel in (("leader", leader_rel), ("distributed", dist_rel), ("swarm", -down)):
                base = 50 + rng.normal(0, 6)
                rows.append(row(s, black, seed, dm=base))
                rows.append(row(s, black, seed, scenario="faulty-robots", down=down,
                                faults={"malfunction_up_mean_s": 90.0},
                                dm=base * (1 + rel) + rng.normal(0, 2)))
    return rows


def test_r3_faulty_robots_verdict_can_fail():
    assert robustness.claim_faults(fault_rows())[0].startswith("holds")
    # both lose the same: the leader-based is not the more sensitive one
    same = robustness.claim_faults(fault_rows(leader_rel=-0.1))[0]
    assert not same.startswith("holds") and "leader-based relative change" in same
    # the distributed count drops by three times the fault rate
    deep = robustness.claim_faults(fault_rows(leader_rel=-0.5, dist_rel=-0.3))[0]
    assert deep.startswith("does not hold") and "distributed DM robots" in deep


def clustered(rng, n=40):
    c = rng.poisson(0.2, size=(n, n)).astype(float)
    x, y = rng.integers(5, n - 15, 2)
    c[x:x + 10, y:y + 10] += rng.poisson(6, size=(10, 10))
    return c


def test_r4_spatial_verdict_can_fail():
    rng = np.random.default_rng(10)
    even = lambda: rng.poisson(2.0, size=(40, 40)).astype(float)  # noqa: E731
    rows = []
    for seed in SEEDS:
        rows.append(row("leader", 0.44, seed, counts=clustered(rng)))
        rows.append(row("distributed", 0.44, seed, counts=even()))
        rows.append(row("swarm", 0.44, seed, counts=even()))
    verdict, measured, detail = robustness.claim_spatial(rows)
    assert verdict.startswith("holds") and "indicative only: 20 runs" in verdict
    assert "8x8" in measured and len(detail) == 2 + 4          # 40, 20, 10 and 8 cells a side
    assert "(coverage until the run ended (not fixed))" in measured
    swapped = [dict(r, strategy={"leader": "distributed", "distributed": "leader"}.get(
        r["strategy"], r["strategy"])) for r in rows]
    assert robustness.claim_spatial(swapped)[0].startswith("does not hold")
    # runs with a fixed coverage window (decision.min_time_s >= the window) are
    # the protocol: where there are any, only they count
    for r in swapped:
        r["config"] = dict(r["config"], decision={"min_time_s": 500.0})
    verdict, measured, _ = robustness.claim_spatial(rows + swapped)
    assert verdict.startswith("does not hold") and "(fixed coverage window)" in measured


def test_the_summary_sentence_is_generated(tmp_path):
    rows = noise_rows() + fault_rows()
    md = fidelity_markdown([], rows, ["x"])
    summary = next(line for line in md.splitlines() if line.startswith("**Summary"))
    assert "`paper` profile: 2 of 2 measured claims hold" in summary
    assert "not measured: Accuracy" in summary
    bad = noise_rows(dm_per_noise=-30) + fault_rows(dist_rel=-0.35)
    summary = next(line for line in fidelity_markdown([], bad, ["x"]).splitlines()
                   if line.startswith("**Summary"))
    assert "0 of 2 measured claims hold; does not hold: R1 Perception noise, R3 Faulty robots" \
        in summary


def test_one_run_stored_by_two_sweeps_counts_once(tmp_path):
    """The ratio sweep's baseline at 0.44 and the disturbance sweep's are the
    same runs (same trace): pooled, each counts once, the one with coverage kept."""
    import json
    a = dict(row("leader", 0.44, 1), key="a", trace_sha256="t1",
             coverage={"counts": [[0]]})
    b = dict(row("leader", 0.44, 1), key="b", trace_sha256="t1")
    c = dict(row("leader", 0.44, 2), key="c", trace_sha256="t2")
    for name, rs in (("one.jsonl", [a, c]), ("two.jsonl", [b])):
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in rs))
    rows = load_rows([str(tmp_path / "one.jsonl"), str(tmp_path / "two.jsonl")])
    assert sorted(r["key"] for r in rows) == ["a", "c"]


def test_runs_kept_going_to_a_minimum_time_are_no_baseline():
    """The Moran's I runs (decision.min_time_s = 500) share seeds with every
    other sweep, but run on past their decision: they must not stand in for
    the baseline of R1-R3 or of the accuracy claim."""
    rows = fault_rows()
    held = [dict(r, key=r["key"] + "-m", dm_robots_steady=999.0, correct=False,
                 config=dict(r["config"], decision={"min_time_s": 500.0}))
            for r in rows if r["scenario"] == "baseline"]
    assert robustness.claim_faults(rows + held)[0] == robustness.claim_faults(rows)[0]
    acc = accuracy_rows(20)
    held = [dict(r, key=r["key"] + "-m", correct=False,
                 config=dict(r["config"], decision={"min_time_s": 500.0})) for r in acc]
    from orchestrator.reports.rows import ratio_rows
    assert claim_accuracy(ratio_rows(acc + held))[0].startswith("holds")
