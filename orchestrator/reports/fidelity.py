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

import math
from collections import defaultdict

import numpy as np

from orchestrator.experiments.sweep_spec import fixed_s_of
from orchestrator.experiments.sweep_store import black_white_ratio
from orchestrator.reports.rows import STRATEGY_LABEL as LABEL, decision_time
from orchestrator.reports.stats import (ALPHA, PERMUTATIONS, Paired, linear_fit, newcombe,  # noqa: F401
                                        p_text, slope, spearman_trend, spread, wilson)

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
    return "" if least >= PAPER_REPS else \
        f"; indicative only: {least} run(s) at the thinnest point (< {PAPER_REPS})"


def claim_accuracy(rows):
    """Non-inferiority: at no black fraction is a subset strategy significantly
    below the whole swarm (Newcombe's 95 % interval of the difference wholly
    below 0), and pooled over the black fractions the interval's lower end is
    above -ACCURACY_MARGIN. Overlapping Wilson intervals are not enough: 14/20
    against 20/20 overlap, and that is no comparable accuracy."""
    strategies = {r["strategy"] for r in rows}
    if "swarm" not in strategies or not strategies & {"leader", "distributed"}:
        return None, "no whole-swarm and subset runs of the baseline", []
    by_black = _group(rows, lambda r: r["black"])
    shown = [s for s in ("leader", "distributed", "swarm") if s in strategies]
    detail = ["| black (ratio) | " + " | ".join(LABEL[s] for s in shown) + " | "
              + " | ".join(f"{LABEL[s]} - whole swarm [95 %]" for s in shown if s != "swarm")
              + " |", "|---|" + "---|" * (2 * len(shown) - 1)]
    below, points = [], {}
    pooled = {s: [0, 0] for s in shown}
    for black, rs in by_black.items():
        cells, kn = [], {}
        for s in shown:
            sr = [r for r in rs if r["strategy"] == s]
            points[(black, s)] = sr
            k = sum(1 for r in sr if r.get("correct") is True)
            kn[s] = (k, len(sr))
            pooled[s][0] += k
            pooled[s][1] += len(sr)
            lo, hi = wilson(k, len(sr))
            cells.append(f"{100 * k / len(sr):.0f} % ({k}/{len(sr)}) [{100 * lo:.0f}, {100 * hi:.0f}]"
                         if sr else "-")
        for s in shown:
            if s == "swarm":
                continue
            if kn[s][1] and kn["swarm"][1]:
                d, lo, hi = newcombe(*kn[s], *kn["swarm"])
                cells.append(f"{100 * d:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}]")
                if hi < 0:
                    below.append(f"{LABEL[s]} at {black:.2f} ({kn[s][0]}/{kn[s][1]} against "
                                 f"{kn['swarm'][0]}/{kn['swarm'][1]})")
            else:
                cells.append("-")
        detail.append(f"| {black:.2f} ({black_white_ratio(black):.2f}) | " + " | ".join(cells) + " |")
    measured, wide = [], []
    for s in shown:
        k, n = pooled[s]
        text = f"{LABEL[s]} {100 * k / n:.0f} % correct overall"
        if s != "swarm" and n and pooled["swarm"][1]:
            d, lo, hi = newcombe(k, n, *pooled["swarm"])
            text += f" ({100 * d:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] against the whole swarm)"
            if lo <= -ACCURACY_MARGIN:
                wide.append(f"{LABEL[s]} (lower end {100 * lo:+.1f})")
        measured.append(text)
    margin = f"{100 * ACCURACY_MARGIN:.0f} points"
    if below:
        verdict = "does not hold: significantly below the whole swarm at " + ", ".join(below)
    elif wide:
        verdict = (f"not shown: a loss of more than {margin} against the whole swarm cannot be "
                   "excluded for " + ", ".join(wide))
    else:
        verdict = (f"holds: non-inferior to the whole swarm with a margin of {margin} (pooled "
                   "95 % interval of the difference above -" + margin + "), and at no black "
                   "fraction significantly below it")
    return (verdict + _indicative(points), "; ".join(measured) + f" ({_runs_note(rows, points)}; "
            "a run without a decision counts as not correct)", detail)


def claim_dm_grows(rows):
    subset = [r for r in rows if r["strategy"] in ("leader", "distributed")
              and r.get("dm_robots_steady") is not None]
    if not subset or len({r["black"] for r in subset}) < 2:
        return None, "needs subset runs at two black fractions or more", []
    swarm = [r["dm_robots_steady"] for r in rows if r["strategy"] == "swarm"
             and r.get("dm_robots_steady") is not None]
    whole = float(np.median(swarm)) if swarm else float(max(r["robots"] for r in rows))
    detail = ["| black (ratio) | strategy | runs | DM robots steady, median [p25, p75] (min-max) |",
              "|---|---|---|---|"]
    measured, problems, weak, points = [], [], [], {}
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
        measured.append(f"{LABEL[s]}: median {medians[lo_b]:.1f} at {lo_b:.2f} to "
                        f"{medians[hi_b]:.1f} at {hi_b:.2f}, Spearman rho {rho:.2f} "
                        f"(one-sided p {p_text(p)}), highest median {max(medians.values()):.1f}")
        if medians[hi_b] <= medians[lo_b] or not rho > 0:
            problems.append(f"{LABEL[s]} does not grow with the ratio")
        elif not p < ALPHA:
            weak.append(f"{LABEL[s]} (p {p_text(p)})")
        if max(medians.values()) >= whole:
            problems.append(f"{LABEL[s]} reaches the whole swarm ({whole:.0f})")
    if problems:
        verdict = "does not hold: " + "; ".join(problems)
    elif weak:
        verdict = ("not shown: the medians rise and stay below the whole swarm, but the rise is "
                   "not significant for " + ", ".join(weak))
    else:
        verdict = ("holds: both grow with the ratio (Spearman, p < 0.05) and every median stays "
                   f"below the whole swarm ({whole:.0f})")
    return verdict + _indicative(points), "; ".join(measured) + f" ({_runs_note(subset, points)})", \
        detail


def _dm_after_settle(row):
    """DM robots of a fixed-s run: the median of its per-second count after the
    first FIXED_S_SETTLE_S seconds (the last 30 s if it ended before)."""
    series = row.get("dm_robots_per_s") or []
    tail = series[FIXED_S_SETTLE_S:] or series[-30:]
    return float(np.median(tail)) if tail else row.get("dm_robots_steady")


def claim_fixed_s(rows, strategy):
    fixed = [r for r in rows if r["strategy"] == strategy and fixed_s_of(r) > 0]
    if len({fixed_s_of(r) for r in fixed}) < 3:
        return None, f"needs {LABEL[strategy]} runs at three fixed s or more", []
    g = _group(fixed, fixed_s_of)
    med = {s: float(np.median([_dm_after_settle(r) for r in rs])) for s, rs in g.items()}
    detail = [f"| s | {LABEL[strategy]} runs | DM robots after {FIXED_S_SETTLE_S} s, median "
              "[p25, p75] (min-max) |", "|---|---|---|"]
    detail += [f"| {s} | {len(rs)} | {spread([_dm_after_settle(r) for r in rs])} |"
               for s, rs in g.items()]
    note = _runs_note(fixed, g)
    if strategy == "distributed":
        return _linear_verdict(fixed, med, g, note, detail)
    return _plateau_verdict(fixed, med, g, note, detail)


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
    problems = []
    if not r2 >= 0.9:
        problems.append(f"r^2 {r2:.3f} < 0.9")
    if not abs(b - expected) <= 0.25 * expected:
        problems.append(f"slope {b:.2f} not within 25 % of {expected:.1f}")
    if not LINEAR_HALVES[0] <= ratio <= LINEAR_HALVES[1]:
        problems.append(f"it bends: upper-half slope {ratio:.2f} x the lower half's")
    verdict = ("holds: linear in s (r^2 >= 0.9, slope within 25 % of p_step x robots, the "
               f"upper and lower halves' slopes within {LINEAR_HALVES[0]}-{LINEAR_HALVES[1]}x)"
               if not problems else "does not hold: " + "; ".join(problems))
    return verdict + _indicative(g), measured + f" ({note})", detail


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
    grows = rho > 0 and p < ALPHA
    if not grows:
        verdict = f"does not hold: no growth with s up to the knee (p {p_text(p)})"
    elif len(at_or_after) < PLATEAU_POINTS:
        verdict = (f"not shown: grows with s, but only {len(at_or_after)} value(s) of s from the "
                   f"knee on (a plateau needs {PLATEAU_POINTS}: sweep s further)")
    elif not ratio < PLATEAU_SLOPE_RATIO:
        verdict = (f"does not hold: grows, but no plateau: from s = {start} on it still grows "
                   f"{ratio:.2f} x as fast as before (a plateau: < {PLATEAU_SLOPE_RATIO})")
    else:
        verdict = f"holds: grows with s, then plateaus from s = {knee}"
        if not 7 <= knee <= 10:
            verdict += f" (the paper's knee is around 9; here {knee})"
    return verdict + _indicative(g), measured + f" ({note})", detail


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


def claim_convergence(rows):
    """The whole swarm's median decision time below each subset strategy's at
    every black fraction, and, pooled over them, the paired difference (same
    seed and floor; an undecided run counted at its limit) significantly > 0."""
    strategies = {r["strategy"] for r in rows}
    if "swarm" not in strategies or not strategies & {"leader", "distributed"}:
        return None, "no whole-swarm and subset runs of the baseline", []
    by_black = _group(rows, lambda r: r["black"])
    detail = ["| black (ratio) | strategy | decided | decision time s, median [p25, p75] (min-max) |",
              "|---|---|---|---|"]
    slower, faster, points = [], [], {}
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
                (faster if med["swarm"] < med[s] else slower).append(f"{LABEL[s]} at {black:.2f}")
    total = len(faster) + len(slower)
    if not total:
        return None, "no point where both decided", detail
    swarm = [r for r in rows if r["strategy"] == "swarm"]
    paired, weak = [], []
    for s in ("leader", "distributed"):
        sub = [r for r in rows if r["strategy"] == s]
        if not sub:
            continue
        pr = Paired(*pairs(sub, swarm, decision_time))
        paired.append(f"{LABEL[s]} - whole swarm {pr.text(' s', 0)}")
        if not pr.up:
            weak.append(f"{LABEL[s]} (p {p_text(pr.p_up)})")
    measured = (f"the whole swarm's median decision time is below the subset strategy's at "
                f"{len(faster)} of {total} (strategy, black fraction) points; paired difference "
                "of the decision time (undecided at the limit), mean [95 %]: " + "; ".join(paired))
    if slower:
        verdict = "does not hold: the whole swarm is not faster for " + ", ".join(slower)
    elif weak:
        verdict = "not shown: faster at every point, but not significantly for " + ", ".join(weak)
    else:
        verdict = "holds: faster at every point, and significantly so pooled (paired, p < 0.05)"
    return verdict + _indicative(points), measured + f" ({_runs_note(rows, points)})", detail


NAMES = {"accuracy": "Accuracy", "dm_grows": "DM robots vs difficulty",
         "leader_fixed_s": "Leader-based, fixed s", "distributed_fixed_s": "Distributed, fixed s",
         "convergence": "Convergence time"}
STATUSES = ("holds", "partly", "not shown", "does not hold", "not measured")


def status_of(verdict: str) -> str:
    return next(s for s in STATUSES if verdict.startswith(s))


def evaluate(ratio_rows, all_rows) -> list:
    """(key, name, the paper's statement, verdict, measured, detail) of every
    claim, baseline and robustness, on these rows (one profile's)."""
    from orchestrator.reports.robustness import CLAIMS as R_CLAIMS, NAMES as R_NAMES, ROBUSTNESS
    results = [
        ("accuracy", claim_accuracy(ratio_rows)),
        ("dm_grows", claim_dm_grows(ratio_rows)),
        ("leader_fixed_s", claim_fixed_s(all_rows, "leader")),
        ("distributed_fixed_s", claim_fixed_s(all_rows, "distributed")),
        ("convergence", claim_convergence(ratio_rows)),
    ] + [(key, fn(all_rows)) for key, fn in ROBUSTNESS]
    out = []
    for key, (verdict, measured, detail) in results:
        if verdict is None:              # ``measured`` says what is missing
            measured, verdict = "-", "not measured: " + measured
        name = NAMES.get(key) or R_NAMES[key]
        out.append((key, name, CLAIMS.get(key) or R_CLAIMS[key], verdict, measured, detail))
    return out


def summary_sentence(per_profile: dict) -> str:
    """The verdicts in one sentence per profile, generated (never written by hand)."""
    parts = []
    for profile, claims in per_profile.items():
        groups = {}
        for _, name, _, verdict, _, _ in claims:
            groups.setdefault(status_of(verdict), []).append(name)
        measured = [c for c in claims if status_of(c[3]) != "not measured"]
        held = groups.get("holds", [])
        text = f"`{profile}` profile: {len(held)} of {len(measured)} measured claims hold"
        for st in ("partly", "not shown", "does not hold", "not measured"):
            if groups.get(st):
                text += f"; {st}: {', '.join(groups[st])}"
        parts.append(text + ".")
    return "**Summary (generated from the verdicts):** " + " ".join(parts)


def profile_order(rows) -> list:
    from orchestrator.reports.rows import profile_of
    present = {profile_of(r) for r in rows}
    return [p for p in ("paper", "reference-code") if p in present] + sorted(
        present - {"paper", "reference-code"})


def fidelity_markdown(ratio_rows, all_rows, sources) -> str:
    from orchestrator.reports.rows import profile_of
    profiles = profile_order(list(all_rows) + list(ratio_rows)) or ["paper"]
    per_profile = {p: evaluate([r for r in ratio_rows if profile_of(r) == p],
                               [r for r in all_rows if profile_of(r) == p]) for p in profiles}
    out = ["# Does it reproduce the paper?", "",
           f"Computed by `subcdm report` from {', '.join(sources)} (regenerates with the data). "
           "The paper's statements are its qualitative results in our words (issues 9 and 17). "
           "Ratio claims: the adaptive runs of the baseline scenario; fixed-s claims: the runs "
           "with a fixed s; robustness claims (R1-R4): each disturbed run paired with the "
           "baseline run of the same strategy, black fraction and seed. Spread: median [25th, "
           "75th percentile] (min-max). Trend tests: Spearman's rho with a one-sided permutation "
           f"p-value ({PERMUTATIONS} seeded permutations); paired effects: mean difference with a "
           "95 % bootstrap interval and a one-sided sign-flip p-value; proportions: Wilson, and "
           "Newcombe for a difference. A verdict from fewer runs than it needs says it is "
           "indicative only.", "",
           summary_sentence(per_profile), "",
           "| claim | the paper | " + " | ".join(f"`{p}` profile" for p in profiles) + " |",
           "|---|---|" + "---|" * len(profiles)]
    first = per_profile[profiles[0]]
    for i, (key, name, statement, _, _, _) in enumerate(first):
        cells = []
        for p in profiles:
            verdict = per_profile[p][i][3]
            short = status_of(verdict)
            if "indicative only" in verdict:
                short += " (indicative)"
            cells.append(short)
        out.append(f"| {name} | {statement} | " + " | ".join(cells) + " |")
    out.append("")
    for p in profiles:
        out += [f"## The `{p}` profile", "", "| claim | the paper | measured | verdict |",
                "|---|---|---|---|"]
        out += [f"| {name} | {statement} | {measured} | {verdict} |"
                for _, name, statement, verdict, measured, _ in per_profile[p]]
        out.append("")
        for _, name, _, _, _, detail in per_profile[p]:
            if detail:
                out += [f"### {name} (`{p}`)", "", *detail, ""]
    out += steady_reading(ratio_rows, all_rows, profiles, per_profile)
    return "\n".join(out)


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
    from orchestrator.reports.rows import profile_of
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
    alt = {p: evaluate([at_decision(r) for r in ratio_rows if profile_of(r) == p],
                       [at_decision(r) for r in all_rows if profile_of(r) == p])
           for p in profiles}
    for i, (_, name, _, _, _, _) in enumerate(per_profile[profiles[0]]):
        cells = []
        for p in profiles:
            cells += [status_of(per_profile[p][i][3]), status_of(alt[p][i][3])]
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    out.append("")
    for p in profiles:
        for (_, name, _, v0, m0, _), (_, _, _, v1, m1, _) in zip(per_profile[p], alt[p]):
            if m0 != m1:
                out += [f"- {name} (`{p}`), under `decision`: {m1}; {v1}"]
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
