"""Finished rows that this code would no longer produce.

A run key hashes the point's settings (and seed, engine, coverage), not the
resolved configuration: a default that changed since a store was written (a
model fix, a reading switched) leaves the keys as they were, and a resume
would reuse the old rows as if they were run now. So before resuming, each
finished row's recorded config is compared with the config its task resolves
to today; a mismatch is an error that names the settings, never a silent mix.

Sections a built-in strategy never reads are not compared (a leader-based
run ignores the distributed strategy's parameters: the pinned reference
traces of the other strategies did not move when those changed), nor, for an
in-process run, the emulator's own settings (router, clock, deadlines: how the
separate processes are driven, not the model). Keys that an
older row lacks (settings added since, at their neutral default) are not
compared either.
"""
from __future__ import annotations

import json

from subcdm.core.config import ConfigError, to_dict
from subcdm.orchestrator.experiments.sweep_spec import canonical, config_for, flatten

def unread(strategy) -> tuple:
    """The controller sections a strategy does not read: every strategy's
    config section (core/strategies.py) but its own CONFIG_SECTION."""
    from subcdm.core import strategies
    try:
        own = strategies.resolve(strategy).section if strategy else None
    except strategies.StrategyError:      # a plugin not installed here
        own = None
    return tuple(f"controller.{s}." for s in strategies.section_names() if s != own)


def _flat(config: dict) -> dict:
    # through JSON, as the stored row went: tuples become lists, keys strings
    return flatten(json.loads(json.dumps(config)))


def resolved(task: dict, cache: dict) -> dict:
    """The flat config a task resolves to now. Built once per point: the
    repetitions of a point differ only in their seed (a store of 1080 rows has
    54 points), so a resume does not rebuild every row's config."""
    point = canonical(task["point"])
    if point not in cache:
        cache[point] = _flat(to_dict(config_for(task)))
    return dict(cache[point], seed=int(task["seed"]))


def differences(row: dict, task: dict, cache: dict = None) -> dict:
    """setting -> (recorded, now) for a finished row against its task."""
    recorded = row.get("config")
    if not isinstance(recorded, dict):
        return {}
    now = resolved(task, {} if cache is None else cache)
    old = _flat(recorded)
    skip = unread(row.get("strategy") or now.get("strategy"))
    if (row.get("engine") or task.get("engine")) == "in-process":
        skip = skip + ("emulator.",)
    return {k: (old[k], now[k]) for k in sorted(old.keys() & now.keys())
            if old[k] != now[k] and not k.startswith(skip)}


def stale_rows(tasks: list, rows: list) -> list:
    """(task, row, differences) for every finished row of these tasks whose
    config differs from the one its task resolves to now."""
    by_key = {t["key"]: t for t in tasks}
    cache = {}
    out = []
    for row in rows:
        task = by_key.get(row.get("key"))
        if task is None or row.get("status") != "complete":
            continue
        diff = differences(row, task, cache)
        if diff:
            out.append((task, row, diff))
    return out


def check_store(tasks: list, rows: list, path: str) -> None:
    """ConfigError if a finished row of these tasks was made with settings
    this code no longer gives it."""
    stale = stale_rows(tasks, rows)
    if not stale:
        return
    merged = {}
    for _, _, diff in stale:
        for k, (old, now) in diff.items():
            merged.setdefault(k, (old, now))
    shown = "; ".join(f"{k.removeprefix('controller.')} was {old!r}, is {now!r}"
                      for k, (old, now) in list(merged.items())[:4])
    more = f" (and {len(merged) - 4} more)" if len(merged) > 4 else ""
    raise ConfigError(
        f"{path}: {len(stale)} finished runs were made with settings this code no longer "
        f"gives them (a default changed since): {shown}{more}. Resuming would reuse them "
        f"as if run now. Move those rows out of the store to rerun them, or pass the old "
        f"values with --set to keep them.")
