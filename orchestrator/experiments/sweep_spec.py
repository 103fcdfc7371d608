"""A sweep's specification: its axes, repetitions and seeds, and the runs they expand to.

Every list-valued setting is an axis (as in Mesa's batch runner); the runs are
the Cartesian product of the axes times the repetitions. A setting is any
config key (``black``, ``strategy``, ``robots``, ``leader.fixed_s``, ...), plus
``scenario`` (a built-in name or a TOML file) and ``fixed_s`` (sets both
``leader.fixed_s`` and ``distributed.fixed_s``, and a plugin's own). Values come from a sweep TOML
(the layout of a config file, where any value may be a list, or a range
string "0.34:0.48:0.02", stop inclusive) and/or from flags
(``--black 0.34:0.48:0.02``, ``--strategy leader,distributed,swarm``,
``--set leader.fixed_s=1:10``); a flag replaces the file's value of its key.

Seeds: repetition r of every point runs with seed ``derive_seed(seed0, "sweep/rep/r")``
(mod 2^31), so all points share the same seed per repetition (common random
numbers), and the seed and rep are recorded in each row. ``seeds = [...]``
gives explicit seeds instead.

Each finished run is appended at once to the JSONL file (one line, flushed and
fsync'ed) with its run key: a hash of its settings, seed, engine and coverage
options. A rerun skips the keys already there, so an interrupted sweep loses
no finished run and resumes where it stopped. A summary CSV (one row per run)
is written at the end.

The sweep TOML's own options live in a ``[sweep]`` table::

    strategy = ["leader", "distributed", "swarm"]
    black = "0.34:0.48:0.02"
    robots = 100
    [sweep]
    reps = 20         # repetitions per point
    seed0 = 1         # root seed
    coverage = false  # record DM-robot coverage (orchestrator/observing/coverage.py)
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
from typing import Optional

from subcdm.core import strategies
from subcdm.core.config import SECTIONS, TOP_LEVEL, Config, ConfigError, layered, read_toml

SPECIAL = ("scenario", "fixed_s")
SWEEP_OPTIONS = {"reps": 1, "seed0": 1, "seeds": None, "coverage": False,
                 "coverage_cells": 40, "coverage_window_s": 500.0, "engine": "in-process",
                 "jobs": None}
ENGINES = ("in-process", "emulator")
# A sweep is planned in full (every run's key) before it starts: bounded so
# that a slip (--reps 1e9, a step of 1e-9) is refused at once instead of
# planned for minutes. The paper's campaign is 1080 runs a store.
MAX_VALUES = 100_000        # values of one setting
MAX_RUNS = 100_000          # runs of one sweep (points x repetitions)
_RANGE = re.compile(r"^\s*(-?[\d.eE+-]+)\s*:\s*(-?[\d.eE+-]+)\s*(?::\s*(-?[\d.eE+-]+)\s*)?$")


# ----------------------------------------------------------------- values and axes

def default_of(key: str):
    """The default value of a dotted config key (its type types the sweep values),
    or None if the key is not a config key (yet)."""
    cfg = Config()
    if "." not in key:
        if key == "tick_rate":
            return cfg.controller.tick_rate
        return getattr(cfg, key, None) if key in TOP_LEVEL else None
    section, name = key.split(".", 1)
    if section not in SECTIONS:
        return None
    obj = cfg
    for attr in SECTIONS[section][0]:
        obj = getattr(obj, attr)
    return getattr(obj, name, None)


def _literal(text: str):
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    return t


def frange(start: float, stop: float, step: float) -> list:
    """start, start+step, ... up to stop inclusive (rounded to 10 digits)."""
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise ConfigError(f"bad range {start}:{stop}:{step}")
    if step == 0 or (stop - start) / step < 0:
        raise ConfigError(f"bad range {start}:{stop}:{step}")
    n = int(math.floor((stop - start) / step + 1e-9))
    _check_count(n + 1, f"{start}:{stop}:{step}")
    return [round(start + i * step, 10) for i in range(n + 1)]


def _check_count(n: int, what: str) -> None:
    if n > MAX_VALUES:
        raise ConfigError(f"the range {what} has {n} values, more than a sweep takes "
                          f"({MAX_VALUES}; docs/sweeps.md)")


def _coerce(key: str, value):
    """A value typed like the key's default (so 1 and 1.0 give the same run key)."""
    default = default_of(fixed_s_keys()[0] if key == "fixed_s" and fixed_s_keys() else key)
    if isinstance(default, bool) or isinstance(value, bool):
        return value
    if isinstance(default, float) and isinstance(value, int):
        return float(value)
    if isinstance(value, float):
        return round(value, 10)
    return value


def parse_values(key: str, value) -> list:
    """The list of values of one setting: a list, a range string
    "start:stop[:step]" (stop inclusive; step 1 if omitted), a comma list
    string (from a flag), or one value. Strings are typed (int, float, bool)
    unless the key holds strings (strategy, profile, scenario, ...)."""
    text_key = key == "scenario" or isinstance(default_of(key), str)
    if isinstance(value, list):
        items = list(value)
    elif isinstance(value, str) and not text_key and _RANGE.match(value):
        a, b, c = _RANGE.match(value).groups()
        parts = [_literal(a), _literal(b), _literal(c) if c else 1]
        if all(isinstance(p, int) for p in parts):
            if parts[2] == 0:
                raise ConfigError(f"{key!r}: bad range {value!r}")
            r = range(parts[0], parts[1] + (1 if parts[2] > 0 else -1), parts[2])
            _check_count(len(r), value)
            items = list(r)
        else:
            items = frange(*map(float, parts))
        if not items:
            raise ConfigError(f"{key!r}: empty range {value!r}")
    elif isinstance(value, str):
        items = [v.strip() for v in value.split(",") if v.strip()]
        if not text_key:
            items = [_literal(v) for v in items]
    else:
        items = [value]
    if not items:
        raise ConfigError(f"{key!r}: no values")
    out = []
    for v in items:
        v = _coerce(key, v)
        if v not in out:
            out.append(v)
    return out


def flatten(data: dict, prefix: str = "") -> dict:
    """TOML layout -> {dotted key: value}."""
    out = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@dataclasses.dataclass
class SweepSpec:
    settings: dict                 # dotted key -> list of values (len > 1: an axis)
    reps: int = 1
    seed0: int = 1
    seeds: Optional[list] = None
    coverage: bool = False
    coverage_cells: int = 40
    coverage_window_s: float = 500.0
    engine: str = "in-process"
    jobs: Optional[int] = None
    # dotted key -> where it was set (the sweep file's path, "command line",
    # "subcdm settings"): a bad value's error names it
    sources: dict = dataclasses.field(default_factory=dict)

    @property
    def axes(self) -> list:
        return [k for k, v in self.settings.items() if len(v) > 1]

    def seed_of(self, rep: int) -> int:
        if self.seeds is not None:
            return int(self.seeds[rep])
        return rep_seed(self.seed0, rep)

    @property
    def n_reps(self) -> int:
        return len(self.seeds) if self.seeds is not None else self.reps


def rep_seed(root: int, rep: int) -> int:
    from subcdm.core.seeding import derive_seed
    return derive_seed(root, f"sweep/rep/{rep}") % (2 ** 31)


def load_spec(path: Optional[str] = None, overrides: Optional[dict] = None,
              options: Optional[dict] = None, source: str = "command line") -> SweepSpec:
    """The sweep TOML (optional), then flag settings (dotted key -> raw value)
    and flag options (reps, seed0, ...) on top; ``source`` names where the
    overrides come from (their errors say it)."""
    data = {}
    if path:
        data = read_toml(path, "sweep file")
    opts = dict(SWEEP_OPTIONS)
    sweep_table = data.pop("sweep", {}) or {}
    for k, v in sweep_table.items():
        if k not in SWEEP_OPTIONS:
            raise ConfigError(f"unknown key 'sweep.{k}' in {path}; known: {', '.join(SWEEP_OPTIONS)}")
        opts[k] = v
    for k, v in (options or {}).items():
        if v is not None:
            opts[k] = v
    raw = flatten(data)
    sources = {k: path for k in raw if k not in (overrides or {})}
    sources.update({k: source for k in overrides or {}})
    raw.update(overrides or {})
    settings = {k: parse_values(k, v) for k, v in raw.items()}
    if opts["engine"] not in ENGINES:
        raise ConfigError(f"engine must be one of {', '.join(ENGINES)}, got {opts['engine']!r}")
    if opts["seeds"] is not None:
        seeds = parse_values("seed", opts["seeds"])
        bad = [v for v in seeds if isinstance(v, bool) or not isinstance(v, int) or v < 0]
        if bad:
            raise ConfigError(f"seeds must be whole numbers >= 0 (e.g. 1,2,3 or 1:20), "
                              f"got {bad[0]!r}")
        opts["seeds"] = seeds
    for k, low in (("reps", 1), ("seed0", 0), ("coverage_cells", 2)):
        v = opts[k]
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ConfigError(f"{k} must be a whole number >= {low}, got {v!r}")
    w = opts["coverage_window_s"]
    if isinstance(w, bool) or not isinstance(w, (int, float)) or not (0 < w < math.inf):
        raise ConfigError(f"coverage_window_s must be a number of seconds > 0, got {w!r}")
    if "seed" in settings:
        raise ConfigError("'seed' is set per run from 'seed0' and the repetition; "
                          "use --seed0/--reps or --seeds (sweep.seeds) instead")
    n_reps = len(opts["seeds"]) if opts["seeds"] is not None else opts["reps"]
    runs = n_reps * math.prod(len(v) for v in settings.values())
    if runs > MAX_RUNS:
        raise ConfigError(f"the sweep has {runs} runs ({n_reps} repetitions of "
                          f"{runs // n_reps} points), more than a sweep takes ({MAX_RUNS}; "
                          f"split it into several stores: docs/sweeps.md)")
    spec = SweepSpec(settings=settings, reps=int(opts["reps"]), seed0=int(opts["seed0"]),
                     seeds=opts["seeds"], coverage=bool(opts["coverage"]),
                     coverage_cells=int(opts["coverage_cells"]),
                     coverage_window_s=float(opts["coverage_window_s"]),
                     engine=opts["engine"], jobs=opts["jobs"], sources=sources)
    return spec


# ------------------------------------------------------------------------ runs

def canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def run_key(point: dict, seed: int, engine: str, coverage: Optional[dict]) -> str:
    body = {"point": point, "seed": int(seed), "engine": engine}
    if coverage:
        body["coverage"] = coverage
    return hashlib.sha256(canonical(body).encode()).hexdigest()[:16]


def owner_of(key: str) -> Optional[str]:
    """The strategy a ``strategy.<name>.<key>`` setting belongs to (the name
    may hold dots: ``pkg.mod:Class``; a Params field cannot), else None."""
    if key.startswith("strategy.") and key.count(".") >= 2:
        return key[len("strategy."):].rsplit(".", 1)[0]
    return None


def strategy_of(point: dict) -> Optional[str]:
    """The strategy a point names (``strategy``, or ``strategy.name`` from a
    TOML ``[strategy]`` table), or None if it leaves it to the defaults."""
    return point.get("strategy.name", point.get("strategy"))


def own_point(point: dict) -> dict:
    """The point without the other strategies' own settings: a strategy's axes
    are crossed only with that strategy (a leader-based run does not read
    ``strategy.quorum.k``, so three values of it would be three identical
    runs). A point that names no strategy keeps everything."""
    name = strategy_of(point)
    if name is None:
        return point
    return {k: v for k, v in point.items() if owner_of(k) in (None, name)}


def expand(spec: SweepSpec) -> list:
    """Every run of the sweep, repetition-major (all points of rep 0 first, so an
    interrupted sweep has whole repetitions), one dict per run. Each point
    keeps only its own strategy's ``strategy.<name>.<key>`` settings, so the
    same run is planned once (its key is the one a sweep without the other
    strategy's axes gives it)."""
    keys = list(spec.settings)
    combos = [own_point(dict(zip(keys, values)))
              for values in itertools.product(*(spec.settings[k] for k in keys))]
    named = {strategy_of(c) for c in combos}
    if None not in named:
        for k in keys:
            owner = owner_of(k)
            if owner is not None and owner not in named:
                raise ConfigError(f"'{k}': strategy {owner!r} is not one of this sweep's "
                                  f"strategies ({', '.join(sorted(named))})")
    axes = spec.axes
    cov = ({"cells": spec.coverage_cells, "window_s": spec.coverage_window_s}
           if spec.coverage else None)
    tasks, seen = [], set()
    for rep in range(spec.n_reps):
        seed = spec.seed_of(rep)
        for point in combos:
            key = run_key(point, seed, spec.engine, cov)
            if key in seen:
                continue
            seen.add(key)
            tasks.append({"key": key, "rep": rep, "seed": seed, "root_seed": spec.seed0
                          if spec.seeds is None else None,
                          "point": point, "axes": {k: point[k] for k in axes if k in point},
                          "engine": spec.engine, "coverage": cov, "sources": spec.sources})
    return tasks


def config_for(task: dict):
    """The run's Config: core/config.layered with the point's scenario and its
    settings (the order of `subcdm simulate`: a setting overrides the
    scenario, a profile among them gives the defaults), then the seed. The
    settings are a layer per place they were set (the sweep file, the
    flags), so a bad one's error names its file."""
    point = dict(task["point"])
    sources = dict(task.get("sources") or {})
    scenario = point.pop("scenario", None)
    fixed_s = point.pop("fixed_s", None)
    if fixed_s is not None:     # every strategy section with a fixed_s key
        for key in fixed_s_keys(strategy_of(point)):
            if key not in point:
                point[key] = fixed_s
                sources[key] = sources.get("fixed_s", "sweep")
    layers: dict = {}
    for where in dict.fromkeys(sources.values()):     # the file's layer before the flags'
        layers[where] = {}
    for key, value in point.items():
        layers.setdefault(sources.get(key, "sweep"), {})[key] = value
    layers = {where: data for where, data in layers.items() if data} or {"sweep": {}}
    list(layers.values())[-1]["seed"] = int(task["seed"])
    if scenario:
        from subcdm.orchestrator.experiments.scenarios import path_of
        scenario = path_of(scenario)
    return layered(None, scenario, [(data, where) for where, data in layers.items()])


def validate(tasks: list, this_host: bool = True):
    """Build the config of every distinct point once: a bad setting or scenario
    fails before any run starts (ConfigError naming the key). ``this_host``:
    the runs are to run here, so an emulator run's processes must fit (on a
    cluster each worker checks its own host when it starts a run). Returns
    the sorted names of the strategies the runs use."""
    seen, strategies = set(), set()
    for t in tasks:
        k = canonical(t["point"])
        if k not in seen:
            seen.add(k)
            cfg = config_for(t)
            strategies.add(cfg.strategy)
            if t["engine"] == "emulator" and this_host:     # one robot process each
                from subcdm.orchestrator.running.processes import check_room_for_robots
                check_room_for_robots(cfg.robots)
    return sorted(strategies)


def fixed_s_keys(strategy: Optional[str] = None) -> list:
    """``<section>.fixed_s`` of every strategy section that has one (the
    ``fixed_s`` sweep key sets them all), and ``strategy.<name>.fixed_s`` of
    ``strategy``, a plugin whose own Params have a fixed_s (as a built-in's)."""
    keys = [f"{name}.fixed_s" for name in strategies.section_names()
            if "fixed_s" in {f.name for f in dataclasses.fields(strategies.section_params(name))}]
    try:
        found = strategies.resolve(strategy) if strategy else None
    except strategies.StrategyError:       # named in the config check's error
        found = None
    if (found is not None and found.section is None and found.params is not None
            and "fixed_s" in {f.name for f in dataclasses.fields(found.params)}):
        keys.append(f"strategy.{strategy}.fixed_s")
    return keys


def holds_s(strategy) -> bool:
    """The strategy has a fixed-s mode (its class's ``fixed_s`` hook), so its
    fixed-s runs go into the report's fixed-s figure; False if it cannot be
    loaded here."""
    try:
        return bool(strategy) and strategies.hook(strategy, "fixed_s") is not None
    except strategies.StrategyError:
        return False


def fixed_s_of(row: dict) -> int:
    """The run's fixed s (0 = adaptive): the strategy's ``fixed_s`` hook on
    its params as the row's config holds them, else its settings."""
    config = row.get("config") or {}
    strategy = row.get("strategy")
    section = None
    try:
        found = strategies.resolve(strategy) if strategy else None
    except strategies.StrategyError:      # a plugin not installed here
        found = None
    of = getattr(found.cls, "fixed_s", None) if found is not None else None
    if found is not None:
        section = found.section
        # a plugin's section left out of the config (to_dict drops an empty
        # strategy_params) ran on its Params' defaults, not the point's fixed_s
        values = ((config.get("controller") or {}).get(section) if section
                  else (config.get("strategy_params") or {}).get(strategy,
                                                                 {} if config else None))
        if of is not None and found.params is not None and values is not None:
            try:
                return int(of(found.params(**values)))
            except TypeError:              # keys of another version: the settings decide
                pass
    point = row.get("point") or {}
    for k in (f"{section or strategy}.fixed_s", "fixed_s"):
        if point.get(k) is not None:
            return int(point[k])
    return 0
