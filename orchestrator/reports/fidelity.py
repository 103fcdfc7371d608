"""``fidelity.md``: does a sweep reproduce the paper's qualitative results?

For each claim of the paper's results section (as issue 9 lists them) this
writes the paper's statement, the measured figure (median and spread, runs,
seeds) and a verdict, computed from the sweep rows alone, so the file
regenerates with the data (``subcdm report`` writes it beside the figures).

Rows used: the ratio claims take the adaptive runs of the baseline scenario
(``report.ratio_rows``); the fixed-s claims the runs with a fixed s. A claim
whose rows are missing says so. Tests of a trend are exact or seeded
permutation tests (numpy only), so the same rows give the same file.
"""
from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from orchestrator.reports.figures import wilson
from orchestrator.experiments.sweep_spec import fixed_s_of
from orchestrator.experiments.sweep_store import black_white_ratio

PAPER_REPS = 20                  # repetitions per point issue 9 asks for
ALPHA = 0.05                     # one-sided level of the trend tests
PERMUTATIONS = 4000
FIXED_S_SETTLE_S = 100           # fixed s: DM robots counted after this (role changes settle)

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
LABEL = {"leader": "leader-based", "distributed": "distributed", "swarm": "whole swarm"}


# ------------------------------------------------------------------ statistics

def _vals(rows, key):
    return [r[key] for r in rows if r.get(key) is not None]


def spread(values, nd=1) -> str:
    """median [p25, p75] (min-max) of the values, or '-'."""
    v = [x for x in values if x is not None]
    if not v:
        return "-"
    q = np.percentile(v, [0, 25, 50, 75, 100])
    f = f"{{:.{nd}f}}"
    if len(v) == 1:
        return f.format(q[2])
    return (f"{f.format(q[2])} [{f.format(q[1])}, {f.format(q[3])}] "
            f"({f.format(q[0])}-{f.format(q[4])})")


def _ranks(x) -> np.ndarray:
    x = np.asarray(x, float)
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):                # ties share their mean rank
        m = x == v
        r[m] = r[m].mean()
    return r


def spearman_trend(x, y, seed: int = 9):
    """Spearman's rho of (x, y) and the one-sided permutation p-value of
    rho >= observed (seeded, so reproducible)."""
    if len(x) < 3 or len(set(x)) < 2 or len(set(y)) < 2:
        return math.nan, math.nan
    rx, ry = _ranks(x), _ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt((rx * rx).sum() * (ry * ry).sum())
    rho = float((rx * ry).sum() / den)
    rng = np.random.default_rng(seed)
    perm = np.array([(rx * rng.permutation(ry)).sum() / den for _ in range(PERMUTATIONS)])
    p = float((1 + np.sum(perm >= rho - 1e-12)) / (PERMUTATIONS + 1))
    return rho, p


def p_text(p) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def linear_fit(x, y):
    """Least squares y = a + b x: (a, b, r^2)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3 or np.ptp(x) == 0:
        return math.nan, math.nan, math.nan
    b, a = np.polyfit(x, y, 1)
    res = y - (a + b * x)
    tot = ((y - y.mean()) ** 2).sum()
    return float(a), float(b), float(1 - (res ** 2).sum() / tot) if tot > 0 else math.nan


# ------------------------------------------------------------------ claims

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
    strategies = {r["strategy"] for r in rows}
    if "swarm" not in strategies or not strategies & {"leader", "distributed"}:
        return None, "no whole-swarm and subset runs of the baseline", []
    by_black = _group(rows, lambda r: r["black"])
    detail = ["| black (ratio) | " + " | ".join(
        LABEL[s] for s in ("leader", "distributed", "swarm") if s in strategies) + " |",
        "|---|" + "---|" * len(strategies & set(LABEL))]
    failed, points = [], {}
    for black, rs in by_black.items():
        cells, ci = [], {}
        for s in ("leader", "distributed", "swarm"):
            if s not in strategies:
                continue
            sr = [r for r in rs if r["strategy"] == s]
            points[(black, s)] = sr
            k = sum(1 for r in sr if r.get("correct") is True)
            lo, hi = wilson(k, len(sr))
            ci[s] = (lo, hi)
            cells.append(f"{100 * k / len(sr):.0f} % ({k}/{len(sr)}) [{100 * lo:.0f}, {100 * hi:.0f}]"
                         if sr else "-")
        detail.append(f"| {black:.2f} ({black_white_ratio(black):.2f}) | " + " | ".join(cells) + " |")
        for s in ("leader", "distributed"):
            if s in ci and "swarm" in ci and not math.isnan(ci[s][0]) and (
                    ci[s][1] < ci["swarm"][0]):
                failed.append(f"{LABEL[s]} at {black:.2f}")
    acc = {s: [r.get("correct") is True for r in rows if r["strategy"] == s] for s in strategies}
    measured = "; ".join(f"{LABEL[s]} {100 * np.mean(v):.0f} % correct overall"
                         for s, v in sorted(acc.items(), key=lambda kv: list(LABEL).index(kv[0])))
    verdict = ("holds: at every black fraction each subset strategy's 95 % Wilson interval "
               "reaches the whole swarm's" if not failed else
               "does not hold: below the whole swarm's 95 % interval at " + ", ".join(failed))
    return (verdict + _indicative(points), measured + f" ({_runs_note(rows, points)}; a run "
            "without a decision counts as not correct)", detail)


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
        robots = fixed[0]["robots"]
        p_step = ((fixed[0].get("config") or {}).get("controller", {}).get("distributed", {})
                  .get("p_step", 0.1))
        xs = [fixed_s_of(r) for r in fixed if min(1.0, p_step * fixed_s_of(r)) < 1.0]
        ys = [_dm_after_settle(r) for r in fixed if min(1.0, p_step * fixed_s_of(r)) < 1.0]
        a, b, r2 = linear_fit(xs, ys)
        expected = p_step * robots
        measured = (f"slope {b:.2f} DM robots per step of s (p_step x robots = {expected:.1f}), "
                    f"intercept {a:.1f}, r^2 {r2:.3f} over s < {1 / p_step:.0f}; medians "
                    + ", ".join(f"s={s}: {m:.0f}" for s, m in med.items()))
        ok = r2 >= 0.9 and abs(b - expected) <= 0.25 * expected
        verdict = ("holds: linear in s (r^2 >= 0.9) with a slope within 25 % of p_step x robots"
                   if ok else f"does not hold: slope {b:.2f} vs {expected:.1f}, r^2 {r2:.3f}")
        return verdict + _indicative(g), measured + f" ({note})", detail
    top = max(med.values())
    knee = min(s for s, m in med.items() if m >= 0.9 * top)
    after = [s for s in med if s > knee]
    rho, p = spearman_trend([fixed_s_of(r) for r in fixed if fixed_s_of(r) <= knee],
                            [_dm_after_settle(r) for r in fixed if fixed_s_of(r) <= knee])
    measured = ("medians " + ", ".join(f"s={s}: {m:.0f}" for s, m in med.items())
                + f"; reaches 90 % of its largest median ({top:.0f}) at s = {knee} "
                f"(paper: around 9); growth up to there: Spearman rho {rho:.2f} (p {p_text(p)})")
    grows = rho > 0 and p < ALPHA
    plateau = bool(after) and all(med[s] >= 0.9 * top for s in after)
    if grows and plateau:
        verdict = f"holds: grows with s, then plateaus from s = {knee}"
        if not 7 <= knee <= 10:
            verdict += f" (the paper's knee is around 9; here {knee})"
    elif grows:
        verdict = ("partly: grows with s; no plateau within the s swept" if not after
                   else "does not hold: grows, but no plateau after the knee")
    else:
        verdict = f"does not hold: no growth with s up to the knee (p {p_text(p)})"
    return verdict + _indicative(g), measured + f" ({note})", detail


def claim_convergence(rows):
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
    measured = (f"the whole swarm's median decision time is below the subset strategy's at "
                f"{len(faster)} of {total} (strategy, black fraction) points")
    verdict = (("holds: at every point" if not slower else
                "does not hold: the whole swarm is not faster for " + ", ".join(slower))
               if total else None)
    if verdict is None:
        return None, "no point where both decided", detail
    return verdict + _indicative(points), measured + f" ({_runs_note(rows, points)})", detail


def fidelity_markdown(ratio_rows, all_rows, sources) -> str:
    out = ["# Does it reproduce the paper?", "",
           f"Computed by `subcdm report` from {', '.join(sources)} (regenerates with the data). "
           "The paper's statements are its qualitative results as issue 9 lists them. Ratio "
           "claims: the adaptive runs of the baseline scenario; fixed-s claims: the runs with a "
           "fixed s. Spread: median [25th, 75th percentile] (min-max). Trend tests: Spearman's "
           f"rho with a one-sided permutation p-value ({PERMUTATIONS} seeded permutations).", "",
           "| claim | the paper | measured | verdict |", "|---|---|---|---|"]
    results = [
        ("accuracy", claim_accuracy(ratio_rows)),
        ("dm_grows", claim_dm_grows(ratio_rows)),
        ("leader_fixed_s", claim_fixed_s(all_rows, "leader")),
        ("distributed_fixed_s", claim_fixed_s(all_rows, "distributed")),
        ("convergence", claim_convergence(ratio_rows)),
    ]
    names = {"accuracy": "Accuracy", "dm_grows": "DM robots vs difficulty",
             "leader_fixed_s": "Leader-based, fixed s", "distributed_fixed_s": "Distributed, fixed s",
             "convergence": "Convergence time"}
    for key, (verdict, measured, _) in results:
        if verdict is None:              # ``measured`` says what is missing
            measured, verdict = "-", "not measured: " + measured
        out.append(f"| {names[key]} | {CLAIMS[key]} | {measured} | {verdict} |")
    out.append("")
    for key, (verdict, measured, detail) in results:
        if detail:
            out += [f"## {names[key]}", "", *detail, ""]
    return "\n".join(out)


README_BEGIN = "<!-- fidelity table: written by `subcdm report --readme`, do not edit -->"
README_END = "<!-- end of fidelity table -->"


def claims_table(fidelity_md: str) -> str:
    """The claims table (header to its last row) of a fidelity.md."""
    lines = fidelity_md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| claim |"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return "\n".join(lines[start:end])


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
