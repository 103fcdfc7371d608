"""Decision methods side by side (issue 19): the runs of another method
(``dmvd.method = "dmmd"``, the majority rule) against the DMVD runs of the
same strategy, black fraction, profile, scenario and seed: paired, so the
floor and the start are the same and only the rule at the end of a
dissemination bout differs."""
from __future__ import annotations

import json

from subcdm.orchestrator.reports.rows import (STRATEGY_LABEL, decision_time, method_of, profile_of,
                                       scenario_of, strategies_in)
from subcdm.orchestrator.reports.stats import Paired, newcombe


def _key(row):
    """Everything that makes the run but its method: the point (its settings,
    fixed s and scenario included) without dmvd.method, the profile, the seed."""
    point = {k: v for k, v in (row.get("point") or {}).items() if k != "dmvd.method"}
    point["scenario"] = scenario_of(row)
    point["profile"] = profile_of(row)
    return json.dumps(point, sort_keys=True, default=str), row["seed"]


def _acc(rows) -> tuple:
    return sum(1 for r in rows if r.get("correct")), len(rows)


def methods_markdown(rows, methods) -> list:
    """A markdown section: per strategy, each other method against the first
    (DMVD) on the pairs both have: accuracy (k/n each, Newcombe interval of
    the difference), decision time and DM robots at steady state (paired mean
    difference, 95 % bootstrap interval, relative change)."""
    base_method = methods[0]
    base, twice = {}, set()
    for r in rows:
        if method_of(r) == base_method:
            k = _key(r)
            if k in base:
                twice.add(k)        # two runs of the same key: pair with neither
            base[k] = r
    for k in twice:
        del base[k]
    profiles = sorted({profile_of(r) for r in rows})
    out = [f"## Decision methods: {', '.join(methods[1:])} against {base_method}", "",
           f"Each run paired with the {base_method} run of the same strategy, black fraction, "
           "profile, scenario and seed. Accuracy: correct/runs each, and the 95 % Newcombe "
           "interval of the difference (points); decision time (undecided runs at their limit) "
           "and DM robots at steady state: paired mean difference [95 % bootstrap], relative "
           "change.", "",
           f"| strategy | method | black fractions | pairs | accuracy, {base_method} | "
           "accuracy, method | difference (points) | decision time (s) | DM robots steady |",
           "|---|---|---|---|---|---|---|---|---|"]
    for method in methods[1:]:
        other = [r for r in rows if method_of(r) == method]
        for strategy, profile in [(s, p) for s in strategies_in(other) for p in profiles]:
            pairs = [(r, base[_key(r)]) for r in other
                     if r["strategy"] == strategy and profile_of(r) == profile
                     and _key(r) in base]
            if not pairs:
                continue
            k1, n1 = _acc([a for a, _ in pairs])
            k0, n0 = _acc([b for _, b in pairs])
            d, lo, hi = newcombe(k1, n1, k0, n0)
            t = Paired([decision_time(a) for a, _ in pairs], [decision_time(b) for _, b in pairs])
            dm = Paired([a["dm_robots_steady"] for a, _ in pairs],
                        [b["dm_robots_steady"] for _, b in pairs])
            blacks = ", ".join(f"{x:.2f}" for x in sorted({a["black"] for a, _ in pairs}))
            label = STRATEGY_LABEL.get(strategy, strategy) + (
                f" (`{profile}`)" if len(profiles) > 1 else "")
            out.append(f"| {label} | {method} | {blacks} | "
                       f"{len(pairs)} | {k0}/{n0} | {k1}/{n1} | "
                       f"{100 * d:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}] | "
                       f"{t.text(nd=0)} | {dm.text()} |")
    return out
