"""Sweep rows as the report reads them: loading (one row per run), and the
selections the figures and verdicts share (by scenario, profile, baseline)."""
from __future__ import annotations

import json
import math
import os
from collections import defaultdict

import numpy as np

from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of, owner_of
from subcdm.orchestrator.experiments.sweep_store import read_rows

STRATEGY_ORDER = ("leader", "distributed", "swarm")
STRATEGY_LABEL = {"leader": "leader-based", "distributed": "distributed", "swarm": "whole swarm"}
BASELINE = ("baseline", None, "", "none")


def scenario_of(row) -> str:
    sc = row.get("scenario")
    return "baseline" if sc in BASELINE else os.path.splitext(os.path.basename(str(sc)))[0]


def profile_of(row) -> str:
    return row.get("profile") or (row.get("config") or {}).get("profile") or "paper"


def method_of(row) -> str:
    """The run's decision method (dmvd.method: dmvd, the default, or dmmd)."""
    ctrl = (row.get("config") or {}).get("controller") or {}
    return (ctrl.get("dmvd") or {}).get("method") or "dmvd"


def _same_run(row):
    """Rows of one run stored by two sweeps (the ratio sweep's baseline at 0.44
    and the disturbance sweep's, say: same settings, same seed, so the same
    trace) count once. The point is part of the identity so that two settings
    which happen to give the same trace (an election that never fires) stay
    two points."""
    point = dict(row.get("point") or {})
    point.setdefault("scenario", "baseline")
    if point["scenario"] in BASELINE:
        point["scenario"] = "baseline"
    return row.get("trace_sha256"), json.dumps(point, sort_keys=True, default=str)


def load_rows(paths) -> list:
    """Complete rows of the given JSONL files; a run key seen twice in a file
    counts once (last wins: a resumed sweep), and so does a run stored by two
    sweeps (the row with coverage wins). A key two files give different traces
    is a ValueError: the key records the point, seed and engine, not a base
    config's settings (the per-observation alpha store has the default ratio
    store's keys), so "last wins" would silently mix two settings' runs."""
    if isinstance(paths, str):
        paths = [paths]
    by_key, origin = {}, {}
    for path in paths:
        if not os.path.exists(path):
            raise FileNotFoundError(f"no such results file: {path}")
        for i, row in enumerate(read_rows(path)):
            if row.get("status") != "complete":
                continue
            key = row.get("key") or f"{path}:{i}"
            seen = by_key.get(key)
            if (seen is not None and origin[key] != path and row.get("trace_sha256")
                    and seen.get("trace_sha256") and row["trace_sha256"] != seen["trace_sha256"]):
                raise ValueError(f"{path}: run {key} is also in {origin[key]} with another "
                                 "trace (the stores differ in a setting the run key does not "
                                 "record, e.g. a config file's): report them apart")
            by_key[key], origin[key] = row, path
    by_run = {}
    for key, row in by_key.items():
        ident = _same_run(row) if row.get("trace_sha256") else key
        if ident not in by_run or (row.get("coverage") and not by_run[ident].get("coverage")):
            by_run[ident] = row
    return list(by_run.values())


def own_params_of(row) -> dict:
    """The strategy's own parameters the run set (its ``[strategy.<name>]``
    keys, from the recorded config, else from the sweep point's
    ``strategy.<name>.<key>``); {} for a built-in strategy."""
    name = row.get("strategy")
    own = ((row.get("config") or {}).get("strategy_params") or {}).get(name)
    if own:
        return dict(own)
    return {k.rsplit(".", 1)[1]: v for k, v in (row.get("point") or {}).items()
            if owner_of(k) == name}


def arm_of(row) -> str:
    """The strategy as the report's tables group it: its name, and a plugin's
    own parameters after it (``quorum k=2``), so two parameter points of one
    plugin are two rows, never pooled. A built-in strategy is its bare name
    (the fidelity verdicts and the committed reports read it so)."""
    own = own_params_of(row)
    name = row.get("strategy")
    if not own:
        return name
    return f"{name} " + " ".join(f"{k}={v}" for k, v in sorted(own.items()))


def arm_order(row) -> tuple:
    """Sort key of a row's arm: the built-ins in STRATEGY_ORDER, then the
    plugins by name and their parameters' values (numbers as numbers: k=2
    before k=10)."""
    name = row.get("strategy")
    rank = STRATEGY_ORDER.index(name) if name in STRATEGY_ORDER else len(STRATEGY_ORDER)
    values = tuple((k, (0, float(v), "") if isinstance(v, (int, float)) else (1, 0.0, str(v)))
                   for k, v in sorted(own_params_of(row).items()))
    return rank, str(name), values


def arms_in(rows) -> list:
    """The arms present (arm_of: a plugin's parameter points apart), in
    arm_order: what a figure draws one colour and one legend entry for."""
    first = {}
    for r in rows:
        first.setdefault(arm_of(r), r)
    return sorted(first, key=lambda a: arm_order(first[a]))


def label_of(arm: str) -> str:
    """An arm's legend and table label: a built-in's paper name, else the arm."""
    return STRATEGY_LABEL.get(arm, arm)


def strategies_in(rows) -> list:
    present = {r["strategy"] for r in rows}
    return [s for s in STRATEGY_ORDER if s in present] + sorted(present - set(STRATEGY_ORDER))


def ends_at_decision(row) -> bool:
    """The run ended by its decision rule, not kept going to a minimum time
    (decision.min_time_s: the Moran's I runs, whose steady state and end
    differ): only such runs are the baseline of the other claims."""
    return not float(((row.get("config") or {}).get("decision") or {}).get("min_time_s") or 0)


def ratio_rows(rows) -> list:
    adaptive = [r for r in rows if fixed_s_of(r) == 0 and ends_at_decision(r)]
    base = [r for r in adaptive if scenario_of(r) == "baseline"]
    return base or adaptive


def common_blacks(rows) -> list:
    """The adaptive runs at the black fractions every scenario has (so the
    disturbances are compared on the same floors)."""
    adaptive = [r for r in rows if fixed_s_of(r) == 0 and ends_at_decision(r)]
    per = defaultdict(set)
    for r in adaptive:
        per[scenario_of(r)].add(r["black"])
    common = set.intersection(*per.values()) if per else set()
    return [r for r in adaptive if r["black"] in common] if common else adaptive


def pct(values, q):
    v = [x for x in values if x is not None]
    return float(np.percentile(v, q)) if v else math.nan


def decision_time(row) -> float:
    """Decision time, an undecided run counted at its limit (censored: a
    comparison it enters is then conservative for the faster side)."""
    t = row.get("decision_time_s")
    if t is not None:
        return float(t)
    return float((row.get("config") or {}).get("max_time") or row.get("sim_time_s") or math.nan)


def accuracy(rows):
    n = len(rows)
    k = sum(1 for r in rows if r.get("correct") is True)
    return (k / n if n else math.nan), k, n


def tally(rows) -> tuple:
    """(correct, wrong, undecided, runs): a run without a decision (at the
    cap) is not correct, but it is not a wrong decision either."""
    k = sum(1 for r in rows if r.get("correct") is True)
    u = sum(1 for r in rows if r.get("decision") is None)
    return k, len(rows) - k - u, u, len(rows)


def tally_text(rows) -> str:
    k, w, u, n = tally(rows)
    return f"{k}/{n} ({w} wrong, {u} undecided)"


def by(rows, *keys):
    out = defaultdict(list)
    for r in rows:
        out[tuple(k(r) if callable(k) else r.get(k) for k in keys)].append(r)
    return out
