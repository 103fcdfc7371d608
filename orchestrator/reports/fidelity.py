"""``fidelity.md``: does a sweep reproduce the paper's qualitative results?

For each claim of the paper's results section (as issue 9 lists them) this
writes the paper's statement, the measured figure (median and spread, runs,
seeds) and a verdict, computed from the sweep rows alone, so the file
regenerates with the data (``subcdm report`` writes it beside the figures).

Rows used: the ratio claims take the adaptive runs of the baseline scenario
(``rows.ratio_rows``); the fixed-s claims the runs with a fixed s. A claim
whose rows are missing says so. Tests of a trend are exact or seeded
permutation tests (numpy only), so the same rows give the same file.
"""
from __future__ import annotations

import functools
import math
from collections import defaultdict

import numpy as np

from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of
from subcdm.orchestrator.experiments.sweep_store import black_white_ratio
from subcdm.orchestrator.reports.rows import (STRATEGY_LABEL as LABEL, decision_time, tally,
                                       tally_text)
from subcdm.orchestrator.reports.stats import (ALPHA, PERMUTATIONS, Paired, linear_fit, newcombe,  # noqa: F401
                                        p_text, slope, spearman_trend, spread, wilson)
from subcdm.orchestrator.reports.verdict import (FAILS, HOLDS, NOT_MEASURED, NOT_SHOWN, Parts,  # noqa: F401
                                          STATUSES, Verdict, cap_of, check_judgeable,
                                          not_measured, split_reruns)

PAPER_REPS = 20                  # repetitions per point issue 9 asks for
FIXED_S_SETTLE_S = 100           # fixed s: DM robots counted after this (role changes settle)
# "comparable accuracy" as a non-inferiority margin: a subset strategy may be
# at most this far below the whole swarm (pooled over the difficulties), and
# at no difficulty significantly below it
ACCURACY_MARGIN = 0.10
# a plateau: from the knee (the first s whose median reaches 90 % of the
# largest) on, at least PLATEAU_POINTS values of s, growing less than
# PLATEAU_SLOPE_RATIO times as fast as before the knee
PLATEAU_POINTS = 3
PLATEAU_SLOPE_RATIO = 0.25
# linear: the slopes over the lower and the upper half of s agree within this
# factor (a saturating curve bends: its upper slope is much smaller)
LINEAR_HALVES = (0.8, 1.25)

CLAIMS = {
    "accuracy": ("Both strategies reach accuracy comparable to the whole swarm at every "
                 "difficulty."),
    "dm_grows": ("The number of DM robots at steady state grows with task difficulty "
                 "(black-to-white ratio closer to 1) and stays below the whole swarm, for "
                 "both strategies."),
    "leader_fixed_s": ("With s held fixed, the leader-based subset grows with s until it holds "
                       "the reachable swarm (around s = 9) and then plateaus."),
    "distributed_fixed_s": "With s held fixed, the distributed subset grows linearly with s "
                           "(p_i = 0.1 s_i).",
    "convergence": "The whole swarm converges faster than either subset strategy.",
    "accuracy_falls": ("Accuracy decreases as the task gets harder (black-to-white ratio closer "
                       "to 1), for each strategy."),
    "time_grows": "Convergence time lengthens as the task gets harder, for each strategy.",
}


# ------------------------------------------------------------------ claims

def _vals(rows, key):
    return [r[key] for r in rows if r.get(key) is not None]


def _group(rows, key):
    g = defaultdict(list)
    for r in rows:
        g[key(r)].append(r)
    return dict(sorted(g.items()))


def _runs_note(rows, points) -> str:
    seeds = sorted({r.get("seed") for r in rows})
    per = [len(v) for v in points.values()] if points else [0]
    span = str(min(per)) if min(per) == max(per) else f"{min(per)}-{max(per)}"
    return f"{len(rows)} runs, {span} per point, {len(seeds)} seeds"


def _indicative(points) -> str:
    least = min((len(v) for v in points.values()), default=0)
    return "" if least >= PAPER_REPS else f"{least} run(s) at the thinnest point (< {PAPER_REPS})"


def claim(key):
    """A claim function: refuses rows it cannot judge together (verdict.
    check_judgeable), and names its verdict."""
    def wrap(fn):
        @functools.wraps(fn)
        def judged(rows, *a, **kw):
            rows = list(rows)
            check_judgeable(rows, f"{key} claim")
            v = fn(rows, *a, **kw)
            v.key = v.key or key
            return v
        return judged
    return wrap


@claim("accuracy")
def claim_accuracy(rows):
    """Non-inferiority: at no black fraction is a subset strategy significantly
    below the whole swarm (Newcombe's 95 % interval of the difference wholly
    below 0), and pooled over the black fractions the interval's lower end is
    above -ACCURACY_MARGIN. Overlapping Wilson intervals are not enough: 14/20
    against 20/20 overlap, and that is no comparable accuracy."""
    strategies = {r["strategy"] for r in rows}
    if "swarm" not in strategies or not strategies & {"leader", "distributed"}:
        return not_measured("accuracy", "no whole-swarm and subset runs of the baseline")
    by_black = _group(rows, lambda r: r["black"])
    shown = [s for s in ("leader", "distributed", "swarm") if s in strategies]
    detail = ["| black (ratio) | " + " | ".join(f"{LABEL[s]}: correct (wrong, undecided) [95 %]"
                                               for s in shown) + " | "
              + " | ".join(f"{LABEL[s]} - whole swarm [95 %]" for s in shown if s != "swarm")
              + " |", "|---|" + "---|" * (2 * len(shown) - 1)]
    parts, points = Parts(), {}
    for black, rs in by_black.items():
        cells, kn = [], {}
        for s in shown:
            sr = [r for r in rs if r["strategy"] == s]
            points[(black, s)] = sr
            k, w, u, n = tally(sr)
            kn[s] = (k, n)
            lo, hi = wilson(k, n)
            cells.append(f"{100 * k / n:.0f} % ({k}/{n}; {w}, {u}) [{100 * lo:.0f}, {100 * hi:.0f}]"
                         if sr else "-")
        for s in shown:
            if s == "swarm":
                continue
            if kn[s][1] and kn["swarm"][1]:
                d, lo, hi = newcombe(*kn[s], *kn["swarm"])
                cells.append(f"{100 * d:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}]")
                sr = [r for r in rs if r["strategy"] == s]
                parts.add(f"{s}/{black:.2f}", FAILS if hi < 0 else HOLDS,
                          f"{LABEL[s]} at {black:.2f} {'significantly below' if hi < 0 else 'not below'}"
                          f" the whole swarm ({tally_text(sr)} against "
                          f"{kn['swarm'][0]}/{kn['swarm'][1]})", d, lo, hi, kn[s][1])
            else:
                cells.append("-")
        detail.append(f"| {black:.2f} ({black_white_ratio(black):.2f}) | " + " | ".join(cells) + " |")
    measured, numbers = [], {}
    swarm_rows = [r for r in rows if r["strategy"] == "swarm"]
    ks, _, _, ns = tally(swarm_rows)
    margin = f"{100 * ACCURACY_MARGIN:.0f} points"
    for s in shown:
        sr = [r for r in rows if r["strategy"] == s]
        k, w, u, n = tally(sr)
        numbers[s] = {"correct": k, "wrong": w, "undecided": u, "runs": n}
        text = f"{LABEL[s]} {100 * k / n:.0f} % correct overall, {tally_text(sr)}"
        if s != "swarm" and n and ns:
            d, lo, hi = newcombe(k, n, ks, ns)
            text += f" ({100 * d:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] against the whole swarm)"
            # inferior beyond the margin: wholly below it; a small significant
            # loss within the margin is still non-inferior
            status = FAILS if hi < -ACCURACY_MARGIN else NOT_SHOWN if lo <= -ACCURACY_MARGIN else HOLDS
            parts.add(f"{s}/pooled", status,
                      f"{LABEL[s]}, pooled: {100 * d:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] "
                      f"against the whole swarm ({tally_text(sr)} against {ks}/{ns}; "
                      f"non-inferiority margin {margin})", d, lo, hi, n)
        measured.append(text)
    return parts.verdict(
        "accuracy", "; ".join(measured) + f" ({_runs_note(rows, points)}; a run without a "
        "decision counts as not correct)", detail, _indicative(points),
        holds_text=(f"non-inferior to the whole swarm with a margin of {margin} (pooled 95 % "
                    f"interval of the difference above -{margin}), and at no black fraction "
                    "significantly below it"), numbers=numbers)


def _difficulty_trend(rows, key, value, want_up, what, detail_cell):
    """Per strategy, a Spearman trend of value(row) against the black-to-white
    ratio (one-sided, the claimed direction)."""
    strategies = [s for s in ("leader", "distributed", "swarm") if any(r["strategy"] == s
                                                                        for r in rows)]
    if len({r["black"] for r in rows}) < 2 or not strategies:
        return not_measured(key, "needs runs at two black fractions or more")
    parts, measured, points = Parts(), [], {}
    detail = ["| black (ratio) | " + " | ".join(LABEL[s] for s in strategies) + " |",
              "|---|" + "---|" * len(strategies)]
    for black, rs in _group(rows, lambda r: r["black"]).items():
        cells = []
        for s in strategies:
            sr = [r for r in rs if r["strategy"] == s]
            points[(black, s)] = sr
            cells.append(detail_cell(sr) if sr else "-")
        detail.append(f"| {black:.2f} ({black_white_ratio(black):.2f}) | " + " | ".join(cells) + " |")
    for s in strategies:
        sr = [r for r in rows if r["strategy"] == s]
        x, y = [black_white_ratio(r["black"]) for r in sr], [value(r) for r in sr]
        rho, p = spearman_trend(x, y)
        if math.isnan(rho):
            text = (f"{LABEL[s]}: {what} is the same in all {len(sr)} runs, so no trend can be "
                    "seen")
            if key == "accuracy_falls":
                k, w, u, n = tally(sr)
                text = (f"{LABEL[s]}: {k}/{n} correct at every difficulty ({w} wrong, {u} "
                        f"undecided): no fall can be seen; with none wrong in {n} runs the error "
                        f"rate is below {300 / n:.1f} % (95 %, rule of three), and a fall smaller "
                        "than that is beyond these runs")
            parts.add(f"{s}", NOT_SHOWN, text, n=len(sr))
            measured.append(text)
            continue
        pd = p if want_up else _down_p(x, y)
        text = f"{LABEL[s]}: {what} vs ratio rho {rho:+.2f} (one-sided p {p_text(pd)})"
        parts.direction(f"{s}", rho, pd < ALPHA, want_up, text, n=len(sr), p=pd)
        measured.append(text)
    return parts.verdict(key, "; ".join(measured) + f" ({_runs_note(rows, points)})", detail,
                         _indicative(points),
                         holds_text=f"for every strategy (Spearman, one-sided p < {ALPHA})")


def _down_p(x, y):
    """One-sided p of a falling trend: the rising test of -y."""
    return spearman_trend(x, [-v for v in y])[1]


def correct01(row) -> float:
    return 1.0 if row.get("correct") is True else 0.0


@claim("accuracy_falls")
def claim_accuracy_falls(rows):
    """Accuracy (a run without a decision counts as not correct) falls as the
    ratio nears 1: Spearman of correct (0/1) against the ratio, per strategy."""
    return _difficulty_trend(rows, "accuracy_falls", correct01, False, "correct",
                             lambda sr: tally_text(sr))


@claim("time_grows")
def claim_time_grows(rows):
    """Decision time (an undecided run at its cap) grows as the ratio nears 1."""
    def cell(sr):
        t = _vals(sr, "decision_time_s")
        return f"{spread(t, 0)} ({len(t)}/{len(sr)} decided)"
    return _difficulty_trend(rows, "time_grows", decision_time, True,
                             "decision time (undecided at the cap)", cell)


@claim("dm_grows")
def claim_dm_grows(rows):
    subset = [r for r in rows if r["strategy"] in ("leader", "distributed")
              and r.get("dm_robots_steady") is not None]
    if not subset or len({r["black"] for r in subset}) < 2:
        return not_measured("dm_grows", "needs subset runs at two black fractions or more")
    swarm = [r["dm_robots_steady"] for r in rows if r["strategy"] == "swarm"
             and r.get("dm_robots_steady") is not None]
    whole = float(np.median(swarm)) if swarm else float(max(r["robots"] for r in rows))
    detail = ["| black (ratio) | strategy | runs | DM robots steady, median [p25, p75] (min-max) |",
              "|---|---|---|---|"]
    parts, measured, points = Parts(), [], {}
    for s in ("leader", "distributed"):
        sr = [r for r in subset if r["strategy"] == s]
        if not sr:
            continue
        g = _group(sr, lambda r: r["black"])
        for black, rs in g.items():
            points[(black, s)] = rs
            detail.append(f"| {black:.2f} ({black_white_ratio(black):.2f}) | {LABEL[s]} | {len(rs)} | "
                          f"{spread(_vals(rs, 'dm_robots_steady'))} |")
        rho, p = spearman_trend([black_white_ratio(r["black"]) for r in sr],
                                [r["dm_robots_steady"] for r in sr])
        medians = {b: float(np.median(_vals(rs, "dm_robots_steady"))) for b, rs in g.items()}
        lo_b, hi_b = min(medians), max(medians)
        top = max(medians.values())
        measured.append(f"{LABEL[s]}: median {medians[lo_b]:.1f} at {lo_b:.2f} to "
                        f"{medians[hi_b]:.1f} at {hi_b:.2f}, Spearman rho {rho:.2f} "
                        f"(one-sided p {p_text(p)}), highest median {top:.1f}")
        rises = medians[hi_b] > medians[lo_b] and rho > 0
        parts.add(f"{s}/grows", HOLDS if rises and p < ALPHA else NOT_SHOWN if rises else FAILS,
                  f"{LABEL[s]}: {'grows' if rises else 'does not grow'} with the ratio "
                  f"(rho {rho:.2f}, p {p_text(p)})", rho, n=len(sr), p=p)
        parts.add(f"{s}/below", HOLDS if top < whole else FAILS,
                  f"{LABEL[s]}: highest median {top:.1f} "
                  f"{'below' if top < whole else 'reaches'} the whole swarm ({whole:.0f})",
                  top - whole, n=len(sr))
    return parts.verdict(
        "dm_grows", "; ".join(measured) + f" ({_runs_note(subset, points)})", detail,
        _indicative(points), holds_text=("both grow with the ratio (Spearman, p < 0.05) and every "
                                         f"median stays below the whole swarm ({whole:.0f})"))


def _dm_after_settle(row):
    """DM robots of a fixed-s run: the median of its per-second count after the
    first FIXED_S_SETTLE_S seconds (the last 30 s if it ended before)."""
    series = row.get("dm_robots_per_s") or []
    tail = series[FIXED_S_SETTLE_S:] or series[-30:]
    return float(np.median(tail)) if tail else row.get("dm_robots_steady")


def claim_fixed_s(rows, strategy):
    return (_claim_fixed_s_leader if strategy == "leader" else _claim_fixed_s_distributed)(rows)


def _fixed(rows, strategy):
    fixed = [r for r in rows if r["strategy"] == strategy and fixed_s_of(r) > 0]
    if len({fixed_s_of(r) for r in fixed}) < 3:
        return None
    g = _group(fixed, fixed_s_of)
    med = {s: float(np.median([_dm_after_settle(r) for r in rs])) for s, rs in g.items()}
    detail = [f"| s | {LABEL[strategy]} runs | DM robots after {FIXED_S_SETTLE_S} s, median "
              "[p25, p75] (min-max) |", "|---|---|---|"]
    detail += [f"| {s} | {len(rs)} | {spread([_dm_after_settle(r) for r in rs])} |"
               for s, rs in g.items()]
    return fixed, med, g, _runs_note(fixed, g), detail


@claim("leader_fixed_s")
def _claim_fixed_s_leader(rows):
    got = _fixed(rows, "leader")
    if got is None:
        return not_measured("leader_fixed_s", f"needs {LABEL['leader']} runs at three fixed s or more")
    return _plateau_verdict(*got)


@claim("distributed_fixed_s")
def _claim_fixed_s_distributed(rows):
    got = _fixed(rows, "distributed")
    if got is None:
        return not_measured("distributed_fixed_s",
                            f"needs {LABEL['distributed']} runs at three fixed s or more")
    return _linear_verdict(*got)


def _linear_verdict(fixed, med, g, note, detail):
    """Linear in s: r^2 >= 0.9, the slope within 25 % of p_step x robots, and
    no bend: the slopes over the lower and upper half of the s values agree
    within LINEAR_HALVES (a curve that saturates, as the leader-based one does,
    has a high r^2 and the right mean slope, but its upper half is flatter)."""
    robots = fixed[0]["robots"]
    p_step = ((fixed[0].get("config") or {}).get("controller", {}).get("distributed", {})
              .get("p_step", 0.1))
    below_cap = [r for r in fixed if min(1.0, p_step * fixed_s_of(r)) < 1.0]
    xs = [fixed_s_of(r) for r in below_cap]
    ys = [_dm_after_settle(r) for r in below_cap]
    a, b, r2 = linear_fit(xs, ys)
    expected = p_step * robots
    svals = sorted(set(xs))
    mid = svals[len(svals) // 2] if svals else 0
    lower = slope([x for x in xs if x <= mid], [y for x, y in zip(xs, ys) if x <= mid])
    upper = slope([x for x in xs if x >= mid], [y for x, y in zip(xs, ys) if x >= mid])
    ratio = upper / lower if lower and not math.isnan(lower) and lower > 0 else math.nan
    measured = (f"slope {b:.2f} DM robots per step of s (p_step x robots = {expected:.1f}), "
                f"intercept {a:.1f}, r^2 {r2:.3f} over s < {1 / p_step:.0f}; slope over s <= {mid} "
                f"{lower:.2f}, over s >= {mid} {upper:.2f} (ratio {ratio:.2f}); medians "
                + ", ".join(f"s={s}: {m:.0f}" for s, m in med.items()))
    parts = Parts()
    parts.add("r2", HOLDS if r2 >= 0.9 else FAILS, f"r^2 {r2:.3f} ({'>=' if r2 >= 0.9 else '<'} 0.9)",
              r2, n=len(xs))
    ok = abs(b - expected) <= 0.25 * expected
    parts.add("slope", HOLDS if ok else FAILS,
              f"slope {b:.2f} {'within' if ok else 'not within'} 25 % of {expected:.1f}", b,
              n=len(xs))
    straight = LINEAR_HALVES[0] <= ratio <= LINEAR_HALVES[1]
    parts.add("halves", HOLDS if straight else FAILS,
              f"upper-half slope {ratio:.2f} x the lower half's"
              + ("" if straight else " (it bends)"), ratio, n=len(xs))
    return parts.verdict(
        "distributed_fixed_s", measured + f" ({note})", detail, _indicative(g),
        holds_text=("linear in s (r^2 >= 0.9, slope within 25 % of p_step x robots, the upper "
                    f"and lower halves' slopes within {LINEAR_HALVES[0]}-{LINEAR_HALVES[1]}x)"))


def _plateau_verdict(fixed, med, g, note, detail):
    """Grows, then plateaus: Spearman growth up to the knee (the first s whose
    median reaches 90 % of the largest), and from the knee on at least
    PLATEAU_POINTS values of s whose fitted slope is below PLATEAU_SLOPE_RATIO
    of the slope up to the knee. (Reaching 90 % of the largest median is not a
    plateau: every rising curve does.)"""
    top = max(med.values())
    knee = min(s for s, m in med.items() if m >= 0.9 * top)
    s_values = sorted(med)
    # the tail judged: from the knee on, and at least the last PLATEAU_POINTS
    # values of s (a rising curve's knee is near its end: its tail still rises)
    start = min(knee, s_values[-PLATEAU_POINTS]) if len(s_values) >= PLATEAU_POINTS else knee
    at_or_after = [s for s in s_values if s >= start]
    rho, p = spearman_trend([fixed_s_of(r) for r in fixed if fixed_s_of(r) <= knee],
                            [_dm_after_settle(r) for r in fixed if fixed_s_of(r) <= knee])
    pre = [r for r in fixed if fixed_s_of(r) <= start]
    post = [r for r in fixed if fixed_s_of(r) >= start]
    before = slope([fixed_s_of(r) for r in pre], [_dm_after_settle(r) for r in pre])
    after = slope([fixed_s_of(r) for r in post], [_dm_after_settle(r) for r in post])
    ratio = after / before if before and not math.isnan(before) and before > 0 else math.nan
    measured = ("medians " + ", ".join(f"s={s}: {m:.0f}" for s, m in med.items())
                + f"; reaches 90 % of its largest median ({top:.0f}) at s = {knee} "
                f"(paper: around 9); growth up to there: Spearman rho {rho:.2f} (p {p_text(p)}), "
                f"slope {before:.2f} per step of s up to s = {start}; from s = {start} on "
                f"({len(at_or_after)} values of s): slope {after:.2f} (ratio {ratio:.2f})")
    parts = Parts()
    grows = rho > 0 and p < ALPHA
    parts.add("grows", HOLDS if grows else FAILS,
              f"{'growth' if grows else 'no growth'} with s up to the knee (rho {rho:.2f}, "
              f"p {p_text(p)})", rho, n=len(pre), p=p)
    if grows:
        if len(at_or_after) < PLATEAU_POINTS:
            parts.add("points", NOT_SHOWN, f"only {len(at_or_after)} value(s) of s from the knee on "
                      f"(a plateau needs {PLATEAU_POINTS}: sweep s further)", len(at_or_after))
        else:
            flat = ratio < PLATEAU_SLOPE_RATIO
            parts.add("plateau", HOLDS if flat else FAILS,
                      f"from s = {start} on it grows {ratio:.2f} x as fast as before "
                      f"({'a plateau' if flat else 'no plateau'}: < {PLATEAU_SLOPE_RATIO})",
                      ratio, n=len(post))
    holds = f"grows with s, then plateaus from s = {knee}"
    if not 7 <= knee <= 10:
        holds += f" (the paper's knee is around 9; here {knee})"
    return parts.verdict("leader_fixed_s", measured + f" ({note})", detail, _indicative(g),
                         holds_text=holds, numbers={"knee": knee})


def pairs(rows_a, rows_b, value, key=lambda r: (r["black"], r["seed"])):
    """(a values, b values) of the runs of the two lists that share a key (by
    default black fraction and seed: the same floor and start)."""
    b_of = {key(r): r for r in rows_b}
    a, b = [], []
    for r in rows_a:
        other = b_of.get(key(r))
        if other is not None:
            va, vb = value(r), value(other)
            if va is not None and vb is not None:
                a.append(va)
                b.append(vb)
    return a, b


@claim("convergence")
def claim_convergence(rows):
    """The whole swarm's median decision time below each subset strategy's at
    every black fraction, and, pooled over them, the paired difference (same
    seed and floor; an undecided run counted at its limit) significantly > 0."""
    strategies = {r["strategy"] for r in rows}
    if "swarm" not in strategies or not strategies & {"leader", "distributed"}:
        return not_measured("convergence", "no whole-swarm and subset runs of the baseline")
    by_black = _group(rows, lambda r: r["black"])
    detail = ["| black (ratio) | strategy | decided | decision time s, median [p25, p75] (min-max) |",
              "|---|---|---|---|"]
    parts, points, faster, total = Parts(), {}, 0, 0
    for black, rs in by_black.items():
        med = {}
        for s in ("leader", "distributed", "swarm"):
            sr = [r for r in rs if r["strategy"] == s]
            if not sr:
                continue
            points[(black, s)] = sr
            t = _vals(sr, "decision_time_s")
            med[s] = float(np.median(t)) if t else math.nan
            detail.append(f"| {black:.2f} ({black_white_ratio(black):.2f}) | {LABEL[s]} | "
                          f"{len(t)}/{len(sr)} | {spread(t)} |")
        for s in ("leader", "distributed"):
            if s in med and "swarm" in med and not math.isnan(med[s]) and not math.isnan(
                    med["swarm"]):
                gap = med[s] - med["swarm"]
                total += 1
                faster += gap > 0
                parts.add(f"{s}/{black:.2f}", HOLDS if gap > 0 else FAILS,
                          f"the whole swarm {'faster' if gap > 0 else 'not faster'} than "
                          f"{LABEL[s]} at {black:.2f} (medians {med['swarm']:.0f} s and "
                          f"{med[s]:.0f} s)", gap, n=len(points[(black, s)]))
    if not total:
        return not_measured("convergence", "no point where both decided", detail)
    swarm = [r for r in rows if r["strategy"] == "swarm"]
    paired = []
    for s in ("leader", "distributed"):
        sub = [r for r in rows if r["strategy"] == s]
        if not sub:
            continue
        pr = Paired(*pairs(sub, swarm, decision_time))
        paired.append(f"{LABEL[s]} - whole swarm {pr.text(' s', 0)}")
        parts.direction(f"{s}/pooled", pr.mean, pr.up, True,
                        f"{LABEL[s]} - whole swarm, paired: {pr.text(' s', 0)} (p {p_text(pr.p_up)})",
                        lo=pr.lo, hi=pr.hi, n=pr.n, p=pr.p_up)
    measured = (f"the whole swarm's median decision time is below the subset strategy's at "
                f"{faster} of {total} (strategy, black fraction) points; paired difference "
                "of the decision time (undecided at the limit), mean [95 %]: " + "; ".join(paired))
    return parts.verdict("convergence", measured + f" ({_runs_note(rows, points)})", detail,
                         _indicative(points), holds_text=("faster at every point, and "
                                                          "significantly so pooled (paired, p < 0.05)"))


NAMES = {"accuracy": "Accuracy", "accuracy_falls": "Accuracy vs difficulty",
         "dm_grows": "DM robots vs difficulty", "time_grows": "Convergence time vs difficulty",
         "leader_fixed_s": "Leader-based, fixed s", "distributed_fixed_s": "Distributed, fixed s",
         "convergence": "Convergence time"}
# claims whose parts are per strategy: the table cell shows each strategy's status
PER_STRATEGY = ("accuracy_falls", "time_grows")


def evaluate(ratio_rows, all_rows) -> list:
    """The ``Verdict`` of every claim, baseline and robustness, on these rows.
    They must be one profile's and one decision method's, each cell and seed
    under one time cap (verdict.check_judgeable: else MixedRows, a ValueError)."""
    from subcdm.orchestrator.reports.robustness import CLAIMS as R_CLAIMS, NAMES as R_NAMES, ROBUSTNESS
    ratio_rows, all_rows = list(ratio_rows), list(all_rows)
    check_judgeable(ratio_rows + all_rows)
    results = [
        claim_accuracy(ratio_rows),
        claim_accuracy_falls(ratio_rows),
        claim_dm_grows(ratio_rows),
        claim_time_grows(ratio_rows),
        claim_fixed_s(all_rows, "leader"),
        claim_fixed_s(all_rows, "distributed"),
        claim_convergence(ratio_rows),
    ] + [fn(all_rows) for _, fn in ROBUSTNESS]
    for v in results:
        v.name = NAMES.get(v.key) or R_NAMES[v.key]
        v.statement = CLAIMS.get(v.key) or R_CLAIMS[v.key]
    return results


def status_cell(v: Verdict) -> str:
    """A verdict in the summary table: its status, each strategy's where the
    claim is per strategy and they differ, and "(indicative)" if too few runs."""
    text = v.status
    if v.key in PER_STRATEGY and len({p.status for p in v.parts}) > 1:
        text += " (" + "; ".join(f"{LABEL.get(p.key, p.key)}: {p.status}" for p in v.parts) + ")"
    return text + (" (indicative)" if v.indicative else "")


def summary_sentence(per_profile: dict) -> str:
    """The verdicts in one sentence per profile, generated (never written by hand)."""
    parts = []
    for profile, claims in per_profile.items():
        groups = {}
        for v in claims:
            groups.setdefault(v.status, []).append(v.name)
        measured = [v for v in claims if v.status != NOT_MEASURED]
        text = (f"`{profile}` profile: {len(groups.get(HOLDS, []))} of {len(measured)} measured "
                "claims hold")
        for st in (NOT_SHOWN, FAILS, NOT_MEASURED):
            if groups.get(st):
                text += f"; {st}: {', '.join(groups[st])}"
        parts.append(text + ".")
    return "**Summary (generated from the verdicts):** " + " ".join(parts)


def profile_order(rows) -> list:
    from subcdm.orchestrator.reports.rows import profile_of
    present = {profile_of(r) for r in rows}
    return [p for p in ("paper", "reference-code") if p in present] + sorted(
        present - {"paper", "reference-code"})


def _by_profile(rows, p):
    from subcdm.orchestrator.reports.rows import profile_of
    return [r for r in rows if profile_of(r) == p]


def fidelity_markdown(ratio_rows, all_rows, sources, reruns=()) -> str:
    """fidelity.md. ``reruns``: rows of the same cells and seeds under a longer
    time cap (verdict.split_reruns), whose verdicts are shown beside."""
    profiles = profile_order(list(all_rows) + list(ratio_rows)) or ["paper"]
    per_profile = {p: evaluate(_by_profile(ratio_rows, p), _by_profile(all_rows, p))
                   for p in profiles}
    caps = sorted({float(cap_of(r)) for r in ratio_rows if cap_of(r)})
    out = ["# Does it reproduce the paper?", "",
           f"Computed by `subcdm report` from {', '.join(sources)} (regenerates with the data). "
           "The paper's statements are its qualitative results in our words (issues 9, 17 and "
           "30). Ratio claims: the adaptive runs of the baseline scenario; fixed-s claims: the "
           "runs with a fixed s; robustness claims (R1-R4): each disturbed run paired with the "
           "baseline run of the same strategy, black fraction and seed. Spread: median [25th, "
           "75th percentile] (min-max). Trend tests: Spearman's rho with a one-sided permutation "
           f"p-value ({PERMUTATIONS} seeded permutations); paired effects: mean difference with a "
           "95 % bootstrap interval and a one-sided sign-flip p-value; proportions: Wilson, and "
           "Newcombe for a difference; every accuracy figure gives the wrong and the undecided "
           "runs apart (a run undecided at its time cap counts as not correct"
           + (f"; the ratio runs' cap: {', '.join(f'{c:g} s' for c in caps)}" if caps else "")
           + "). A verdict from fewer runs than it needs says it is indicative only.", "",
           summary_sentence(per_profile), "",
           "| claim | the paper | " + " | ".join(f"`{p}` profile" for p in profiles) + " |",
           "|---|---|" + "---|" * len(profiles)]
    reruns = list(reruns)
    longer = {p: evaluate(with_reruns(_by_profile(ratio_rows, p), mine),
                          with_reruns(_by_profile(all_rows, p), mine))
              for p in profiles for mine in [_by_profile(reruns, p)] if mine}
    cap1 = "/".join(f"{c:g}" for c in sorted({float(cap_of(r)) for r in reruns}))

    def cell(p, i):
        # a verdict that turns on the time cap says so in the table itself
        text = status_cell(per_profile[p][i])
        if p in longer and status_cell(longer[p][i]) != text:
            text += f"; with the capped runs rerun to {cap1} s: {status_cell(longer[p][i])}"
        return text
    first = per_profile[profiles[0]]
    for i, v in enumerate(first):
        out.append(f"| {v.name} | {v.statement} | "
                   + " | ".join(cell(p, i) for p in profiles) + " |")
    out.append("")
    for p in profiles:
        out += [f"## The `{p}` profile", "", "| claim | the paper | measured | verdict |",
                "|---|---|---|---|"]
        out += [f"| {v.name} | {v.statement} | {v.measured} | {v.text} |" for v in per_profile[p]]
        out.append("")
        for v in per_profile[p]:
            if v.detail:
                out += [f"### {v.name} (`{p}`)", "", *v.detail, ""]
    out += cap_section(ratio_rows, all_rows, reruns, profiles, per_profile, longer)
    out += steady_reading(ratio_rows, all_rows, profiles, per_profile)
    return "\n".join(out)


def _identity(row):
    from subcdm.orchestrator.reports.rows import profile_of
    from subcdm.orchestrator.reports.verdict import _cell
    return profile_of(row), _cell(row)


def with_reruns(rows, reruns) -> list:
    """The rows with each run replaced by its rerun under the longest cap."""
    best = {}
    for r in reruns:
        k = _identity(r)
        if k not in best or float(cap_of(r)) > float(cap_of(best[k])):
            best[k] = r
    return [best.get(_identity(r), r) for r in rows]


def _capped(row) -> bool:
    return row.get("decision") is None or row.get("sim_time_s", 0) >= float(cap_of(row) or 0) - 0.05


def cap_section(ratio_rows, all_rows, reruns, profiles, per_profile, longer) -> list:
    """Every verdict again with the runs that reached their cap rerun under a
    longer one (paired by seed: the same cell and seed), beside the table's."""
    reruns = list(reruns)
    if not reruns:
        return []
    base = {_identity(r): r for r in list(all_rows) + list(ratio_rows)}
    matched = [(base[_identity(r)], r) for r in reruns if _identity(r) in base]
    capped = [(b, r) for b, r in matched if b.get("sim_time_s", 0) >= float(cap_of(b)) - 0.05]
    early = [(b, r) for b, r in matched if (b, r) not in capped]
    same = sum(1 for b, r in early if (b.get("decision"), b.get("decision_time_s"),
                                       b.get("dm_robots_steady")) == (
        r.get("decision"), r.get("decision_time_s"), r.get("dm_robots_steady")))
    same_trace = sum(1 for b, r in early if b.get("trace_sha256") == r.get("trace_sha256"))
    cap0 = "/".join(f"{c:g}" for c in sorted({float(cap_of(b)) for b, _ in matched}))
    cap1 = "/".join(f"{c:g}" for c in sorted({float(cap_of(r)) for _, r in matched}))
    decided = [r for _, r in capped if r.get("decision") is not None]
    right = sum(1 for r in decided if r.get("correct") is True)
    rerun_keys = {_identity(r) for r in reruns}
    # runs with s held fixed are left out: their claims read the DM count at
    # 100 s, never the decision, so their cap decides nothing (counted, they
    # made the 3000 s column look incomplete: 131 of the paper profile's 131)
    left = {p: sum(1 for r in _by_profile(list(base.values()), p)
                   if _capped(r) and not fixed_s_of(r) and _identity(r) not in rerun_keys)
            for p in profiles}
    shown = [p for p in profiles if p in longer]
    out = ["## The time cap: every verdict under both caps", "",
           f"A run undecided at its cap counts as not correct, and its decision time is the cap. "
           f"The {len(capped)} runs that reached the {cap0} s cap were rerun under a {cap1} s cap "
           f"(the same cell and seed, so paired): {len(decided)} of them decided by then, "
           f"{right} correctly and {len(decided) - right} wrongly; "
           f"{len(capped) - len(decided)} are still undecided. Control: {len(early)} reruns of "
           f"runs that had ended before the cap give the same decision, decision time and DM "
           f"count in {same} ({same_trace} with the same trace hash), so a longer cap changes "
           "only the runs that reached it, and the reruns give each verdict as a whole sweep "
           f"under {cap1} s would. The table above is under the sweeps' own cap (a cell whose "
           "verdict differs says so); here each verdict with the capped runs replaced by their "
           "reruns."
           + "".join(f" Runs of the `{p}` profile that reached the cap and were not rerun: "
                     f"{n} (their verdicts count them undecided under both caps)."
                     for p, n in left.items() if n)
           + " Runs with s held fixed are not rerun: their claims read the DM count at 100 s, "
             "not the decision.", "",
           "| claim | " + " | ".join(f"`{p}`, {cap0} s | `{p}`, {cap1} s (reruns)" for p in shown)
           + " |", "|---|" + "---|---|" * len(shown)]
    for i, v in enumerate(per_profile[profiles[0]]):
        cells = []
        for p in shown:
            cells += [status_cell(per_profile[p][i]), status_cell(longer[p][i])]
        out.append(f"| {v.name} | " + " | ".join(cells) + " |")
    out.append("")
    for p in shown:
        for v0, v1 in zip(per_profile[p], longer[p]):
            if v0.measured != v1.measured or v0.text != v1.text:
                out += [f"- {v1.name} (`{p}`), under the {cap1} s cap: {v1.measured}; {v1.text}"]
    return out + [""]


def at_decision(row) -> dict:
    """The row as the ``decision.steady = "decision"`` reading gives it: the
    DM count at the subset rule's decision (``dm_robots_at_decision``, kept
    in every row) as its steady state. Decision and decision time are the
    same under both readings (the run only goes on after the decision)."""
    alt = row.get("dm_robots_at_decision")
    if alt is None or alt == row.get("dm_robots_steady"):
        return row
    return dict(row, dm_robots_steady=alt)


def steady_reading(ratio_rows, all_rows, profiles, per_profile) -> list:
    """A section: every verdict again under the other steady-state reading,
    from the same rows (issue 17: which reading is the default is decided by
    the verdicts)."""
    changed = [r for r in all_rows if at_decision(r) is not r]
    if not changed:
        return []
    out = ["## The steady-state reading", "",
           "`decision.steady = \"leader-final\"` (the default: a leader-based run goes on to one "
           "steady window after its leader's own final decision) against `\"decision\"` (the "
           "steady state at the subset rule's decision, mid-evaluation): every verdict from the "
           f"same rows, the second with `dm_robots_at_decision` as the steady state "
           f"({len(changed)} rows differ; decisions and decision times are the same).", "",
           "| claim | " + " | ".join(f"`{p}`, leader-final | `{p}`, decision" for p in profiles)
           + " |", "|---|" + "---|---|" * len(profiles)]
    alt = {p: evaluate([at_decision(r) for r in _by_profile(ratio_rows, p)],
                       [at_decision(r) for r in _by_profile(all_rows, p)])
           for p in profiles}
    for i, v in enumerate(per_profile[profiles[0]]):
        cells = []
        for p in profiles:
            cells += [per_profile[p][i].status, alt[p][i].status]
        out.append(f"| {v.name} | " + " | ".join(cells) + " |")
    out.append("")
    for p in profiles:
        for v0, v1 in zip(per_profile[p], alt[p]):
            if v0.measured != v1.measured:
                out += [f"- {v1.name} (`{p}`), under `decision`: {v1.measured}; {v1.text}"]
    return out + [""]


README_BEGIN = "<!-- fidelity table: written by `subcdm report --readme`, do not edit -->"
README_END = "<!-- end of fidelity table -->"


def claims_table(fidelity_md: str) -> str:
    """The generated summary sentence and the verdict table (header to its
    last row) of a fidelity.md: what the README shows."""
    lines = fidelity_md.splitlines()
    summary = next(line for line in lines if line.startswith("**Summary"))
    start = next(i for i, line in enumerate(lines) if line.startswith("| claim |"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return "\n".join([summary, ""] + lines[start:end])


def _table_span(readme_text: str, path: str):
    """(start, end) of the text between the README's fidelity markers."""
    try:
        begin = readme_text.index(README_BEGIN) + len(README_BEGIN)
        end = readme_text.index(README_END, begin)
    except ValueError:
        raise ValueError(f"{path}: no fidelity table markers ({README_BEGIN!r} ... "
                         f"{README_END!r})") from None
    return begin, end


def readme_table(readme_text: str, path: str = "README.md") -> str:
    """The fidelity table embedded in a README between the markers."""
    begin, end = _table_span(readme_text, path)
    return readme_text[begin:end].strip("\n")


def embed_in_readme(path: str, fidelity_md: str) -> None:
    """Replace what stands between the README's markers with this fidelity.md's table."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    begin, end = _table_span(text, path)
    text = text[:begin] + "\n" + claims_table(fidelity_md) + "\n" + text[end:]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
