"""Every verdict of fidelity.md can fail (issues 17 and 30): for each claim,
rows on which it holds and rows on which it is false (a negative control), and
the verdict must tell them apart. The claim functions are the report's own and
return structured verdicts (orchestrator/reports/verdict.py): these tests read
statuses and numbers, never the prose. Synthetic rows, seeded; the statistics
are the report's own (orchestrator/reports/stats.py)."""
import math
import re

import numpy as np
import pytest

from subcdm.orchestrator.reports import robustness
from subcdm.orchestrator.reports.fidelity import (ACCURACY_MARGIN, claim_accuracy, claim_accuracy_falls,
                                           claim_dm_grows, claim_fixed_s, claim_time_grows,
                                           evaluate, fidelity_markdown, with_reruns)
from subcdm.orchestrator.reports.rows import load_rows, ratio_rows
from subcdm.orchestrator.reports.stats import Paired, newcombe
from subcdm.orchestrator.reports.verdict import (FAILS, HOLDS, NAN, NOT_MEASURED, NOT_SHOWN,
                                          MixedRows, split_reruns)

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

def accuracy_rows(subset_correct, swarm_correct=20, blacks=(0.34, 0.40, 0.48), undecided=False):
    """Per black: the first k seeds correct, the rest wrong (or, with
    ``undecided``, without a decision)."""
    rows = []
    for black in blacks:
        for seed in SEEDS:
            for s in ("leader", "distributed"):
                k = subset_correct.get(black, 20) if isinstance(subset_correct, dict) else subset_correct
                ok = seed < k
                rows.append(row(s, black, seed, correct=ok,
                                time_s=None if undecided and not ok else 300.0))
            rows.append(row("swarm", black, seed, correct=seed < swarm_correct))
    return rows


def test_accuracy_non_inferiority_can_fail():
    assert claim_accuracy(accuracy_rows(20)).status == HOLDS
    eight = tuple(round(0.34 + 0.02 * i, 2) for i in range(8))   # the paper's 160 runs
    assert claim_accuracy(accuracy_rows(19, 20, blacks=eight)).status == HOLDS
    # 57/60 against 60/60: a loss of more than 10 points cannot be excluded
    v = claim_accuracy(accuracy_rows(19, 20))
    assert v.status == NOT_SHOWN and v.part("leader/pooled").status == NOT_SHOWN
    assert v.part("leader/pooled").lo < -ACCURACY_MARGIN < v.part("leader/pooled").effect
    # the negative control of issue 17: 14/20 against 20/20 at one point, whose
    # Wilson intervals overlap ([48, 86] and [84, 100])
    v = claim_accuracy(accuracy_rows({0.40: 14}))
    assert v.status == FAILS
    at = v.part("leader/0.40")
    assert at.status == FAILS and at.effect == pytest.approx(-0.3) and at.hi < 0 and at.n == 20
    assert v.part("leader/0.34").status == HOLDS
    # 16/20 everywhere: no point significantly below, but pooled the loss of
    # 20 points is more than the margin
    v = claim_accuracy(accuracy_rows(16))
    assert v.status != HOLDS and v.part("leader/pooled").lo < -ACCURACY_MARGIN


def test_accuracy_counts_wrong_and_undecided_apart():
    wrong = claim_accuracy(accuracy_rows(18))
    assert wrong.numbers["leader"] == {"correct": 54, "wrong": 6, "undecided": 0, "runs": 60}
    late = claim_accuracy(accuracy_rows(18, undecided=True))
    assert late.numbers["leader"] == {"correct": 54, "wrong": 0, "undecided": 6, "runs": 60}
    # the same verdict (an undecided run is not correct), told apart in the figures
    assert late.status == wrong.status
    assert late.part("leader/pooled").effect == wrong.part("leader/pooled").effect


def trend_rows(acc_slope=-0.4, time_slope=800.0, noise=60.0, blacks=(0.34, 0.38, 0.42, 0.46, 0.48),
               strategies=("leader", "distributed", "swarm")):
    """Accuracy falling (or not) and decision time growing (or not) with the
    black fraction: P(correct) = 1 + acc_slope (black - 0.34) / 0.14 ..."""
    rng = np.random.default_rng(12)
    rows = []
    for black in blacks:
        x = (black - 0.34) / 0.14
        for seed in SEEDS:
            for s in strategies:
                p = min(1.0, max(0.0, (1.0 if acc_slope <= 0 else 0.6) + acc_slope * x))
                rows.append(row(s, black, seed, correct=bool(rng.random() < p),
                                time_s=300 + time_slope * x + rng.normal(0, noise)))
    return rows


def test_accuracy_falls_with_difficulty_can_fail():
    v = claim_accuracy_falls(trend_rows())
    assert v.status == HOLDS and v.statuses() == {s: HOLDS for s in ("leader", "distributed",
                                                                        "swarm")}
    assert all(p.effect < 0 and p.p < 0.05 and p.n == 100 for p in v.parts)
    # negative control: accuracy rising with difficulty
    up = claim_accuracy_falls(trend_rows(acc_slope=+0.4))
    assert up.status == FAILS and up.part("leader").effect > 0
    # a ceiling: every run correct at every difficulty (the distributed strategy's
    # 160/160): a fall cannot be seen, said as such, not "holds"
    flat = claim_accuracy_falls(trend_rows(acc_slope=0.0))
    assert flat.status == NOT_SHOWN and flat.part("distributed").status == NOT_SHOWN
    assert math.isnan(flat.part("distributed").effect) and flat.part("distributed").n == 100
    # one strategy at the ceiling, the others falling: per strategy
    mixed = trend_rows() + [dict(r, key=r["key"] + "c", strategy="distributed", correct=True)
                            for r in trend_rows(strategies=("leader",))]
    mixed = [r for r in mixed if not (r["strategy"] == "distributed" and r["key"][-1] != "c")]
    v = claim_accuracy_falls(mixed)
    assert v.statuses() == {"leader": HOLDS, "distributed": NOT_SHOWN, "swarm": HOLDS}
    assert v.status == NOT_SHOWN


def test_convergence_time_grows_with_difficulty_can_fail():
    v = claim_time_grows(trend_rows())
    assert v.status == HOLDS and all(p.effect > 0.5 for p in v.parts)
    down = claim_time_grows(trend_rows(time_slope=-800.0))
    assert down.status == FAILS and all(p.status == FAILS for p in down.parts)
    # no trend at all: never "holds"
    flat = claim_time_grows(trend_rows(time_slope=0.0, noise=60.0))
    assert all(p.status != HOLDS for p in flat.parts), flat.statuses()
    # an undecided run counts at its cap (1500 s): runs that do not decide at
    # the hardest point make the time grow even when the decided ones do not
    rows = trend_rows(time_slope=0.0, noise=1.0)
    for r in rows:
        if r["black"] == 0.48:
            r["decision"], r["decision_time_s"], r["correct"] = None, None, None
    assert claim_time_grows(rows).status == HOLDS


def dm_rows(top=80.0, blacks=(0.34, 0.40, 0.48)):
    rng = np.random.default_rng(3)
    rows = []
    for i, black in enumerate(blacks):
        for seed in SEEDS:
            for s in ("leader", "distributed"):
                v = 30 + (top - 30) * i / (len(blacks) - 1) + rng.normal(0, 3)
                rows.append(row(s, black, seed, dm=min(v, 100.0)))
            rows.append(row("swarm", black, seed, dm=100.0))
    return rows


def test_dm_grows_fails_when_a_count_reaches_the_whole_swarm():
    v = claim_dm_grows(dm_rows())
    assert v.status == HOLDS and v.part("leader/below").effect < 0
    # the negative control issue 30 asked for: the subset reaches 100 robots
    full = claim_dm_grows(dm_rows(top=115.0))
    assert full.status == FAILS
    assert full.part("leader/below").status == FAILS and full.part("leader/grows").status == HOLDS
    # shrinking with difficulty
    assert claim_dm_grows(dm_rows(top=10.0)).part("distributed/grows").status == FAILS


def fixed_rows(strategy, curve, s_values, spread=3.0, seed=5):
    rng = np.random.default_rng(seed)
    rows = []
    for s in s_values:
        for k in SEEDS:
            v = curve(s) + rng.normal(0, spread)
            rows.append(row(strategy, 0.44, k, dm=v, fixed_s=s, series=[0] * 100 + [v] * 300))
    return rows


def test_plateau_check_fails_on_a_linear_curve():
    v = claim_fixed_s(fixed_rows("leader", lambda s: 10 * s, range(1, 11)), "leader")
    assert v.status == FAILS and v.part("plateau").status == FAILS
    assert v.part("grows").status == HOLDS
    v = claim_fixed_s(fixed_rows("leader", lambda s: 8 * s, range(1, 15)), "leader")
    assert v.status == FAILS and v.part("plateau").effect > 0.25
    # a curve that levels off, swept far enough to see it
    v = claim_fixed_s(fixed_rows("leader", lambda s: min(10 * s, 90), range(1, 15)), "leader")
    assert v.status == HOLDS and v.numbers["knee"] == 9
    # no growth at all
    v = claim_fixed_s(fixed_rows("leader", lambda s: 40, range(1, 15)), "leader")
    assert v.status == FAILS and v.part("grows").status == FAILS
    # too few values of s past the knee: not shown
    v = claim_fixed_s(fixed_rows("leader", lambda s: min(10 * s, 90), range(1, 10)), "leader")
    assert v.status != HOLDS


def test_linear_check_fails_on_a_saturating_curve():
    ok = claim_fixed_s(fixed_rows("distributed", lambda s: 10 * s, range(1, 11)), "distributed")
    assert ok.status == HOLDS
    # the negative control of issue 17: a leader-like curve (r^2 > 0.9, mean
    # slope near 10) is not linear
    bent = fixed_rows("distributed", lambda s: 12 * s if s <= 5 else 60 + 6 * (s - 5), range(1, 11))
    v = claim_fixed_s(bent, "distributed")
    assert v.status == FAILS and v.part("halves").status == FAILS
    assert v.part("r2").status == HOLDS and v.part("slope").status == HOLDS
    # half the slope (the control that could not fail: it asserted on the bent curve's verdict)
    wrong = claim_fixed_s(fixed_rows("distributed", lambda s: 5 * s, range(1, 11)), "distributed")
    assert wrong.status == FAILS and wrong.part("slope").status == FAILS
    assert wrong.part("slope").effect == pytest.approx(5.0, abs=0.5)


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
    assert robustness.claim_noise(noise_rows()).status == HOLDS
    flat = robustness.claim_noise(noise_rows(dm_per_noise=-30))
    assert flat.status == FAILS and flat.part("leader/0.40/dm").status == FAILS
    assert flat.part("leader/0.40/time").status == HOLDS
    fast = robustness.claim_noise(noise_rows(time_per_noise=-400))
    assert fast.status == FAILS and fast.part("distributed/0.44/time").status == FAILS
    # half the runs wrong already at 10 % noise: accuracy does not hold
    wrong = robustness.claim_noise(noise_rows(wrong_from=0.1))
    assert wrong.status == FAILS and wrong.part("leader/pooled/accuracy").status == FAILS
    assert wrong.part("leader/0.40/accuracy").hi < 0
    assert wrong.part("leader/0.40/accuracy").status == FAILS      # per fraction, too
    # wrong only at 30-40 % (beyond moderate): still holds
    assert robustness.claim_noise(noise_rows(wrong_from=0.3)).status == HOLDS
    # one seed of 20 wrong from 10 % noise on (-5 points): not significantly
    # below at any fraction, but non-inferiority is not shown either
    few = robustness.claim_noise(noise_rows(wrong_from=0.1, wrong_seeds=SEEDS[:1]))
    assert few.status == NOT_SHOWN and few.part("leader/pooled/accuracy").status == NOT_SHOWN
    assert few.part("leader/0.40/accuracy").status == HOLDS
    assert few.part("leader/pooled/accuracy").effect == pytest.approx(-0.05)


def test_r1_pooled_accuracy_is_the_accuracy_claims_non_inferiority():
    """A small significant loss within the 10-point margin is non-inferior, as in
    the accuracy claim (the audit of issue 30: R1's pooled part failed on any
    significant loss, so the committed 155/160 against 200/200, -3.1 points
    [-7.1, -0.5], was listed as failing under a margin of 10)."""
    rows = []
    for black in (0.40, 0.44):
        rows += [row("leader", black, seed) for seed in range(100)]
        for lv, sc in ((0.1, "noise-10"), (0.2, "noise-20")):
            rows += [row("leader", black, seed, scenario=sc, noise=lv,
                         correct=not (lv == 0.1 and seed < 3)) for seed in range(40)]
    v = robustness.claim_noise(rows)
    pooled = v.part("leader/pooled/accuracy")
    assert pooled.effect == pytest.approx(-0.0375) and pooled.hi < 0     # significant
    assert pooled.lo > -robustness.ACCURACY_MARGIN and pooled.status == HOLDS
    for black in ("0.40", "0.44"):                 # 77/80 against 100/100: not below
        assert v.part(f"leader/{black}/accuracy").status == HOLDS
    # beyond the margin it still fails, and straddling it is not shown
    assert robustness.claim_noise(noise_rows(wrong_from=0.1)).part(
        "leader/pooled/accuracy").status == FAILS


def comm_rows(leader_change=-15.0, dist_change=12.0, slower=150.0, leader_wrong=8,
              base_wrong=0):
    rng = np.random.default_rng(8)
    rows = []
    for black in (0.40, 0.44):
        for seed in SEEDS:
            for s in ("leader", "distributed", "swarm"):
                base = 45 + rng.normal(0, 6)
                t = 400 + rng.normal(0, 50)
                rows.append(row(s, black, seed, dm=base, time_s=t,
                                correct=not (s == "leader" and seed < base_wrong)))
                change = {"leader": leader_change, "distributed": dist_change}.get(s, 0.0)
                for sc in ("comm-period-10", "comm-reduced"):
                    rows.append(row(s, black, seed, scenario=sc, comm={"drop": 0.5, "period": 5},
                                    dm=base + change + rng.normal(0, 4),
                                    time_s=t + slower + rng.normal(0, 40),
                                    correct=not (s == "leader" and seed < leader_wrong)))
    return rows


def test_r2_reduced_communication_verdict_can_fail():
    v = robustness.claim_comm(comm_rows())
    assert v.status == HOLDS and v.part("leader/comm-reduced/dm").effect < 0
    assert v.part("leader/comm-reduced/correct").effect == pytest.approx(-0.4)
    shrink = robustness.claim_comm(comm_rows(dist_change=-10))
    assert shrink.status == FAILS and shrink.part("distributed/comm-period-10/dm").status == FAILS
    faster = robustness.claim_comm(comm_rows(slower=-100))
    assert faster.status == FAILS and faster.part("leader/comm-reduced/time").status == FAILS
    # the leader's accuracy does not drop (40/40 against 40/40): no drop is shown,
    # so the claim does not hold as shown, but an equal accuracy in 40 pairs does
    # not contradict a drop (its interval reaches -9 points)
    quality = robustness.claim_comm(comm_rows(leader_wrong=0))
    part = quality.part("leader/comm-reduced/correct")
    assert part.status == NOT_SHOWN and part.effect == 0 and part.lo < 0 < part.hi
    assert quality.status == NOT_SHOWN
    # it rises significantly (24/40 correct at baseline, 40/40 disturbed): that
    # contradicts it
    better = robustness.claim_comm(comm_rows(leader_wrong=0, base_wrong=8))
    part = better.part("leader/comm-reduced/correct")
    assert part.effect == pytest.approx(0.4) and part.lo > 0
    assert part.status == FAILS and better.status == FAILS
    # the missing control of issue 30: the leader-based subset grows instead of shrinking
    grows = robustness.claim_comm(comm_rows(leader_change=+8.0))
    assert grows.status == FAILS
    assert grows.part("leader/comm-period-10/dm").status == FAILS
    assert grows.part("distributed/comm-period-10/dm").status == HOLDS


def test_a_part_of_the_wrong_sign_fails_only_when_significant():
    """Parts.direction: the claimed sign and significant holds; significantly
    the other way (interval wholly across 0, or a trend's claimed one-sided p
    above 1 - ALPHA) does not hold; the wrong sign within the noise, or no
    effect, is not shown (issue 30's audit: it does not contradict the claim)."""
    from subcdm.orchestrator.reports.verdict import Parts
    cases = [  # (effect, significant, want_up, lo, hi, p) -> status
        ((+0.2, True, True, 0.1, 0.3, NAN), HOLDS),
        ((+0.2, False, True, -0.1, 0.5, NAN), NOT_SHOWN),
        ((-0.1, False, True, -0.3, 0.1, NAN), NOT_SHOWN),     # wrong sign, noise
        ((0.0, False, True, -0.09, 0.09, NAN), NOT_SHOWN),    # no effect
        ((-0.2, False, True, -0.3, -0.1, NAN), FAILS),        # significantly the other way
        ((+0.2, False, False, 0.1, 0.3, NAN), FAILS),         # a claimed drop that rises
        ((-0.2, True, False, -0.3, -0.1, NAN), HOLDS),
        ((+0.3, True, True, NAN, NAN, 0.01), HOLDS),          # trends: no interval
        ((-0.05, False, True, NAN, NAN, 0.7), NOT_SHOWN),
        ((-0.3, False, True, NAN, NAN, 0.99), FAILS),
    ]
    for (effect, sig, up, lo, hi, p), want in cases:
        parts = Parts()
        parts.direction("x", effect, sig, up, "x", lo=lo, hi=hi, p=p, n=40)
        assert parts.items[0].status == want, (effect, sig, up, lo, hi, p)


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
    v = robustness.claim_faults(fault_rows())
    assert v.status == HOLDS and v.numbers["fault_rate"] == pytest.approx(0.1)
    part = v.part("distributed/fault-rate")
    assert part.status == HOLDS and -0.15 <= part.lo < part.effect < part.hi <= -0.05
    # both lose the same: the leader-based is not the more sensitive one
    same = robustness.claim_faults(fault_rows(leader_rel=-0.1))
    assert same.status != HOLDS and same.part("leader-vs-distributed").status != HOLDS
    # issue 30: "barely drops" (-2 %) and no drop at all (0 %) are not "about the
    # fault rate" (the old window, -f +- 10 points, let -2 % hold); nor is three
    # times the fault rate
    for rel in (-0.02, 0.0, -0.3):
        bad = robustness.claim_faults(fault_rows(leader_rel=-0.5, dist_rel=rel))
        assert bad.status == FAILS, rel
        assert bad.part("distributed/fault-rate").status == FAILS, rel
        assert bad.part("distributed/fault-rate").effect == pytest.approx(rel, abs=0.02)
        # the leader-based part is judged as before
        assert bad.part("leader/dm").status == HOLDS
    # the fault rate is the one measured (robot-time down), not an assumed 10 %:
    # at 20 % down a -20 % drop is about the fault rate, a -5 % one is not
    v = robustness.claim_faults(fault_rows(leader_rel=-0.6, dist_rel=-0.2, down=0.2))
    assert v.numbers["fault_rate"] == pytest.approx(0.2)
    assert v.part("distributed/fault-rate").status == HOLDS
    small = robustness.claim_faults(fault_rows(leader_rel=-0.6, dist_rel=-0.05, down=0.2))
    assert small.part("distributed/fault-rate").status == FAILS
    # the leader-based count does not drop under faults (it grows): its part fails
    up = robustness.claim_faults(fault_rows(leader_rel=+0.1))
    assert up.status == FAILS and up.part("leader/dm").status == FAILS
    # a drop too noisy to tell: not shown, never holds
    rng = np.random.default_rng(4)
    noisy = fault_rows()
    for r in noisy:
        if r["strategy"] == "distributed" and r["scenario"] == "faulty-robots":
            r["dm_robots_steady"] *= 1 + rng.normal(0, 0.35)
    assert robustness.claim_faults(noisy).part("distributed/fault-rate").status == NOT_SHOWN
    # the rule itself, at its edges (f = 0.1: the window is [-0.15, -0.05])
    assert robustness.fault_rate_status(-0.14, -0.06, 0.1) == HOLDS
    assert robustness.fault_rate_status(-0.08, 0.06, 0.1) == NOT_SHOWN     # the committed -1 %
    assert robustness.fault_rate_status(-0.04, 0.01, 0.1) == FAILS
    assert robustness.fault_rate_status(-0.40, -0.16, 0.1) == FAILS


def clustered(rng, n=40):
    c = rng.poisson(0.2, size=(n, n)).astype(float)
    x, y = rng.integers(5, n - 15, 2)
    c[x:x + 10, y:y + 10] += rng.poisson(6, size=(10, 10))
    return c


def checkerboard(rng, n=40):
    i, j = np.indices((n, n))
    return (((i + j) % 2) * rng.poisson(4.0, size=(n, n))).astype(float)


def spatial_rows(distributed, seeds=SEEDS):
    rng = np.random.default_rng(10)
    even = lambda: rng.poisson(2.0, size=(40, 40)).astype(float)  # noqa: E731
    rows = []
    for seed in seeds:
        rows.append(row("leader", 0.44, seed, counts=clustered(rng)))
        rows.append(row("distributed", 0.44, seed, counts=distributed(rng) if distributed
                        else even()))
        rows.append(row("swarm", 0.44, seed, counts=even()))
    return rows


def test_r4_spatial_verdict_can_fail():
    rows = spatial_rows(None)
    v = robustness.claim_spatial(rows)
    assert v.status == HOLDS and v.indicative                  # 20 runs, not the paper's 100
    assert sorted(k for k in v.numbers if isinstance(k, int)) == [8, 10, 20, 40]
    assert len(v.detail) == 2 + 4
    assert v.numbers["pooled_reading"][40] == (True, True)     # clustered, even
    assert "(coverage until the run ended (not fixed))" in v.measured
    for g in (40, 20, 10, 8):
        assert v.part(f"{g}/leader-clusters").status == HOLDS
        assert v.part(f"{g}/distributed-even").status == HOLDS
    # both readings of "over one hundred runs", numbers of their own
    per_run, pooled = v.numbers[40]["per_run"], v.numbers[40]["pooled"]
    assert per_run["leader"] > per_run["swarm"] and pooled["leader"] > pooled["swarm"]
    assert pooled["leader"] != pytest.approx(per_run["leader"])
    swapped = [dict(r, strategy={"leader": "distributed", "distributed": "leader"}.get(
        r["strategy"], r["strategy"])) for r in rows]
    s = robustness.claim_spatial(swapped)
    assert s.status == FAILS and s.part("40/leader-vs-distributed").status == FAILS
    # runs with a fixed coverage window (decision.min_time_s >= the window) are
    # the protocol: where there are any, only they count
    for r in swapped:
        r["config"] = dict(r["config"], decision={"min_time_s": 500.0})
    v = robustness.claim_spatial(rows + swapped)
    assert v.status == FAILS and "(fixed coverage window)" in v.measured
    # whichever order the rows come in (the runs of one seed share a key)
    assert robustness.claim_spatial(swapped + rows).status == FAILS


def test_r4_a_checkerboard_or_a_clustered_distributed_map_is_not_even():
    """Issue 30: the signed gap let a distributed coverage with I = -0.95 pass."""
    board = robustness.claim_spatial(spatial_rows(checkerboard))
    assert board.numbers[40]["per_run"]["distributed"] < -0.5
    assert board.status == FAILS and board.part("40/distributed-even").status == FAILS
    assert board.part("40/leader-vs-distributed").status == HOLDS    # the relative part alone passes
    assert board.numbers["pooled_reading"][40][1] is False
    like = robustness.claim_spatial(spatial_rows(clustered))
    assert like.status == FAILS and like.part("40/distributed-even").status == FAILS
    assert like.part("40/leader-clusters").status == HOLDS
    # "clustered" is absolute too: a leader-based map less clustered than the whole
    # swarm's (its map with noise added) is not, though it is above the distributed one;
    # nor is one above it in 2 runs of 20 only (not significant)
    def leader_and_swarm(pair):
        rng = np.random.default_rng(11)
        rows = []
        for seed in SEEDS:
            leader, swarm = pair(rng, seed, clustered(rng))
            rows += [row("leader", 0.44, seed, counts=leader), row("swarm", 0.44, seed, counts=swarm),
                     row("distributed", 0.44, seed, counts=rng.poisson(2.0, (40, 40)).astype(float))]
        return robustness.claim_spatial(rows)
    below = leader_and_swarm(lambda rng, seed, m: (m + rng.poisson(1.0, m.shape), m))
    assert below.part("40/leader-vs-distributed").status == HOLDS
    assert below.status == FAILS and all(below.part(f"{g}/leader-clusters").status == FAILS
                                         for g in (40, 20, 10, 8))
    assert below.part("40/leader-clusters").effect < 0
    two = leader_and_swarm(lambda rng, seed, m: (m, m.copy() if seed > 1 else
                                                 rng.poisson(2.0, m.shape).astype(float)))
    assert two.part("40/leader-clusters").effect > 0
    assert two.part("40/leader-clusters").status == NOT_SHOWN and two.status != HOLDS
    # the rule at its edges: margin 0.1
    P = type("P", (), {})
    near = P(); near.lo, near.hi = -0.05, 0.05
    assert robustness.even_status(near, 0.2, 0.3, 0.1) == HOLDS
    far = P(); far.lo, far.hi = 0.15, 0.3
    assert robustness.even_status(far, 0.5, 0.6, 0.1) == FAILS
    assert robustness.even_status(near, -0.5, -0.2, 0.1) == FAILS     # below 0 by more
    assert robustness.even_status(near, 0.2, 0.3, 0.0) == FAILS       # no clustered reference


# ------------------------------------------------------------- judged together

def test_a_verdict_refuses_rows_it_cannot_judge_together():
    rows = accuracy_rows(20)
    dmmd = [dict(r, key=r["key"] + "-m", correct=r["strategy"] == "swarm",
                 config=dict(r["config"], controller=dict(r["config"]["controller"],
                                                         dmvd={"method": "dmmd"})))
            for r in rows]
    with pytest.raises(MixedRows, match="decision methods \\(dmmd, dmvd\\)"):
        evaluate(rows + dmmd, rows + dmmd)
    with pytest.raises(MixedRows, match="decision methods"):
        claim_accuracy(rows + dmmd)
    # each list of one method, the two together of two (no single claim sees both)
    with pytest.raises(MixedRows, match="decision methods"):
        evaluate(rows, dmmd)
    other = [dict(r, key=r["key"] + "-p", profile="reference-code") for r in rows]
    with pytest.raises(MixedRows, match="profiles \\(paper, reference-code\\)"):
        evaluate(rows + other, rows + other)
    with pytest.raises(MixedRows, match="profiles"):
        robustness.claim_faults(fault_rows() + [dict(r, profile="reference-code")
                                                for r in fault_rows()])
    longer = [dict(r, key=r["key"] + "-c", config=dict(r["config"], max_time=3000.0))
              for r in rows]
    with pytest.raises(MixedRows, match="two time caps .*1500 s, 3000 s"):
        evaluate(rows + longer, rows + longer)
    # each alone is judged
    assert evaluate(dmmd, dmmd)[0].status == FAILS and evaluate(rows, rows)[0].status == HOLDS


def test_reruns_under_a_longer_cap_are_judged_apart():
    """Issue 30: a run undecided at 1500 s, rerun (same cell and seed) under
    3000 s: split_reruns keeps the table at the sweeps' cap; the reruns give
    each verdict again."""
    rows = accuracy_rows(14, undecided=True)         # 6 of 20 per point undecided at the cap
    for r in rows:
        if r["decision"] is None:
            r["sim_time_s"] = 1500.0
    reruns = [dict(r, key=r["key"] + "-3000", decision=1, correct=True, decision_time_s=2100.0,
                   sim_time_s=2150.0, config=dict(r["config"], max_time=3000.0))
              for r in rows if r["decision"] is None]
    kept, split = split_reruns(rows + reruns)
    assert sorted(r["key"] for r in kept) == sorted(r["key"] for r in rows)
    assert sorted(r["key"] for r in split) == sorted(r["key"] for r in reruns)
    at_cap = claim_accuracy(kept)
    longer = claim_accuracy(with_reruns(kept, split))
    assert at_cap.status == FAILS and at_cap.numbers["leader"]["undecided"] == 18
    assert longer.status == HOLDS and longer.numbers["leader"]["undecided"] == 0
    md = fidelity_markdown(ratio_rows(kept), kept, ["x"], split)
    assert "## The time cap: every verdict under both caps" in md
    table = next(x for x in md.splitlines() if x.startswith("| Accuracy |"))
    assert table.rstrip(" |").endswith(f"{FAILS}; with the capped runs rerun to 3000 s: {HOLDS}")
    section = md.split("## The time cap")[1].splitlines()
    line = next(x for x in section if x.startswith("| Accuracy |"))
    assert [c.strip() for c in line.strip("|").split("|")][1:3] == [FAILS, HOLDS]
    # a capped run without its rerun is counted; a fixed-s run at its cap is
    # not (its claims read the DM count at 100 s, never the decision)
    for r in kept:
        if r["decision"] is not None:
            r["sim_time_s"] = r["decision_time_s"] + 50.0
    fixed = [row("leader", 0.44, seed, fixed_s=5, time_s=None) for seed in SEEDS]

    def not_rerun(rows, reruns):
        md = fidelity_markdown(ratio_rows(kept), rows, ["x"], reruns)
        found = re.search(r"reached the cap and were not rerun: (\d+)", md)
        return int(found.group(1)) if found else 0
    assert not_rerun(kept, reruns) == 0
    assert not_rerun(kept + fixed, reruns) == 0
    assert not_rerun(kept + fixed, reruns[:-1]) == 1


def test_the_summary_sentence_is_generated(tmp_path):
    rows = noise_rows() + fault_rows()
    md = fidelity_markdown([], rows, ["x"])
    summary = next(line for line in md.splitlines() if line.startswith("**Summary"))
    assert "`paper` profile: 2 of 2 measured claims hold" in summary
    assert "not measured: Accuracy" in summary
    verdicts = {v.key: v.status for v in evaluate([], rows)}
    assert verdicts["R1"] == verdicts["R3"] == HOLDS and verdicts["accuracy"] == NOT_MEASURED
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


def test_two_stores_with_one_run_key_and_two_traces_are_refused(tmp_path):
    """A run key records the sweep point, seed and engine, not a base config's
    settings: the per-observation alpha store (docs/sweep/per-observation/) has
    the keys of the default ratio store's distributed runs. Loaded together,
    "last wins" silently put 160 per-observation runs in place of default ones
    (the audit of issue 30); different results under one key are refused, naming
    both files. One file's repeated key (a resumed sweep) still counts once."""
    import json
    a = dict(row("distributed", 0.44, 1), key="k1", trace_sha256="t-default")
    b = dict(row("distributed", 0.44, 1), key="k1", trace_sha256="t-other", correct=False)
    c = dict(row("distributed", 0.44, 2), key="k2", trace_sha256="t2")
    for name, rs in (("one.jsonl", [a, c]), ("two.jsonl", [b]), ("same.jsonl", [dict(a)])):
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in rs))
    with pytest.raises(ValueError, match="two.jsonl: run k1 is also in .*one.jsonl"):
        load_rows([str(tmp_path / "one.jsonl"), str(tmp_path / "two.jsonl")])
    # the same run in two files (the same trace) counts once, as before
    rows = load_rows([str(tmp_path / "one.jsonl"), str(tmp_path / "same.jsonl")])
    assert sorted(r["key"] for r in rows) == ["k1", "k2"]
    # within one file the last complete row of a key wins (a resumed sweep)
    (tmp_path / "resumed.jsonl").write_text(json.dumps(a) + "\n" + json.dumps(b) + "\n")
    assert [r["trace_sha256"] for r in load_rows(str(tmp_path / "resumed.jsonl"))] == ["t-other"]


def test_runs_kept_going_to_a_minimum_time_are_no_baseline():
    """The Moran's I runs (decision.min_time_s = 500) share seeds with every
    other sweep, but run on past their decision: they must not stand in for
    the baseline of R1-R3 or of the accuracy claim."""
    rows = fault_rows()
    held = [dict(r, key=r["key"] + "-m", dm_robots_steady=999.0, correct=False,
                 config=dict(r["config"], decision={"min_time_s": 500.0}))
            for r in rows if r["scenario"] == "baseline"]
    assert robustness.claim_faults(rows + held).parts == robustness.claim_faults(rows).parts
    acc = accuracy_rows(20)
    held = [dict(r, key=r["key"] + "-m", correct=False,
                 config=dict(r["config"], decision={"min_time_s": 500.0})) for r in acc]
    assert claim_accuracy(ratio_rows(acc + held)).status == HOLDS
