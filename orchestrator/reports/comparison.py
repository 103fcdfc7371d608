"""The strategies compared (issue 28): every arm present (a built-in, a
plugin, each of a plugin's parameter points), its accuracy with the wrong and
the undecided runs apart, its DM robots and its decision time; then each two
arms paired run by run where they share the floor, the scenario, the size,
the profile and the seed (the same arena and opinions, so a difference is the
strategy's). Descriptive: the paper's claims are judged in fidelity.md."""
from __future__ import annotations

import itertools
import math

import numpy as np

from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of
from subcdm.orchestrator.reports.rows import (accuracy, arm_of, arms_in, decision_time,
                                              ends_at_decision, label_of, profile_of, scenario_of)


def pair_key(row) -> tuple:
    """What two runs of two arms must share to be a pair."""
    return (row.get("black"), scenario_of(row), row.get("robots"), profile_of(row),
            row.get("seed"))


def _iqr(values, digits=0) -> str:
    v = [x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not v:
        return "-"
    p25, p50, p75 = (float(np.percentile(v, q)) for q in (25, 50, 75))
    return f"{p50:.{digits}f} [{p25:.{digits}f}, {p75:.{digits}f}]"


def arm_summary(rows) -> dict:
    """One arm's figures: runs, correct, wrong, undecided, DM robots steady and
    decision time (of the decided runs) as median [p25, p75]."""
    _, k, n = accuracy(rows)
    undecided = sum(1 for r in rows if r.get("decision") is None)
    return {"runs": n, "correct": k, "wrong": n - k - undecided, "undecided": undecided,
            "dm_robots": _iqr([r.get("dm_robots_steady") for r in rows]),
            "decision_time": _iqr([r.get("decision_time_s") for r in rows])}


def paired(rows_a, rows_b) -> list:
    """[(a, b)] runs of two arms with the same pair_key (one each: a key seen
    twice in one arm is ambiguous and left out)."""
    def index(rows):
        out, twice = {}, set()
        for r in rows:
            k = pair_key(r)
            if k in out:
                twice.add(k)
            out[k] = r
        return {k: v for k, v in out.items() if k not in twice}
    ia, ib = index(rows_a), index(rows_b)
    return [(ia[k], ib[k]) for k in sorted(set(ia) & set(ib), key=repr)]


def pair_summary(pairs) -> dict:
    """Two arms over their pairs: both correct / only the first / only the
    second / neither, and the paired differences (first minus second) of DM
    robots and of decision time (an undecided run at its time cap)."""
    ca = [a.get("correct") is True for a, _ in pairs]
    cb = [b.get("correct") is True for _, b in pairs]
    return {"pairs": len(pairs),
            "both": sum(x and y for x, y in zip(ca, cb)),
            "only_first": sum(x and not y for x, y in zip(ca, cb)),
            "only_second": sum(y and not x for x, y in zip(ca, cb)),
            "neither": sum(not x and not y for x, y in zip(ca, cb)),
            "dm_robots_diff": _iqr([a["dm_robots_steady"] - b["dm_robots_steady"]
                                    for a, b in pairs
                                    if a.get("dm_robots_steady") is not None
                                    and b.get("dm_robots_steady") is not None], 1),
            "decision_time_diff": _iqr([decision_time(a) - decision_time(b)
                                        for a, b in pairs], 0)}


def comparison_markdown(rows, title="Strategies compared") -> list:
    """Markdown lines, or [] with fewer than two arms. The runs with an
    adaptive s that end at their decision (not the fixed-s runs, nor those
    held to a minimum time for coverage)."""
    rows = [r for r in rows if fixed_s_of(r) == 0 and ends_at_decision(r)]
    arms = arms_in(rows)
    if len(arms) < 2:
        return []
    of = {a: [r for r in rows if arm_of(r) == a] for a in arms}
    out = [f"## {title}", "",
           "Every arm present (a plugin's parameter points apart), over its runs here with an "
           "adaptive s that end at their decision (every floor and scenario pooled). Accuracy: correct of runs; wrong: decided for "
           "the minority colour; undecided: no decision at the time cap. DM robots steady and "
           "decision time (of the decided runs): median [p25, p75]. Descriptive: the paper's "
           "claims are judged in [fidelity.md](fidelity.md).", "",
           "| strategy | runs | correct | wrong | undecided | DM robots steady | decision time s |",
           "|---|---|---|---|---|---|---|"]
    for a in arms:
        s = arm_summary(of[a])
        pct = 100 * s["correct"] / s["runs"] if s["runs"] else math.nan
        out.append(f"| {label_of(a)} | {s['runs']} | {pct:.0f} % ({s['correct']}/{s['runs']}) | "
                   f"{s['wrong']} | {s['undecided']} | {s['dm_robots']} | {s['decision_time']} |")
    lines = []
    for a, b in itertools.combinations(arms, 2):
        pairs = paired(of[a], of[b])
        if not pairs:
            continue
        p = pair_summary(pairs)
        lines.append(f"| {label_of(a)} vs {label_of(b)} | {p['pairs']} | {p['both']} | "
                     f"{p['only_first']} | {p['only_second']} | {p['neither']} | "
                     f"{p['dm_robots_diff']} | {p['decision_time_diff']} |")
    out.append("")
    if lines:
        out += ["Paired by run: the two arms' runs with the same black fraction, scenario, "
                "robots, profile and seed (the same floor and initial opinions). Differences "
                "are the first arm minus the second, median [p25, p75]; an undecided run's "
                "decision time is its time cap.", "",
                "| A vs B | pairs | both correct | only A | only B | neither | "
                "DM robots A - B | decision time A - B (s) |",
                "|---|---|---|---|---|---|---|---|", *lines, ""]
    else:
        out += ["No two arms share a run's floor, scenario and seed here: nothing is paired.", ""]
    return out
