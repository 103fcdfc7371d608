"""Run configuration: frozen dataclasses, loaded from TOML, overridden by flags.

An unknown key or a bad value is a ``ConfigError`` naming the key and the file.
Profiles: ``paper`` (default) and ``reference-code`` (values of the authors'
ARGoS code); a profile sets defaults, the file and the flags override them.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from typing import Optional

from subcdm.core import strategies
from subcdm.core.geometry import placement_capacity
from subcdm.core.params import (REFERENCE_CODE, ArenaParams, BodyParams, CommParams,
                         ControllerParams, DmvdParams, NoiseParams, WalkParams)

STRATEGIES = strategies.BUILTIN   # the built-in names (the subcdm distribution's entry points)

PROFILES = ("paper", "reference-code")


class ConfigError(ValueError):
    pass


@dataclass(frozen=True)
class DecisionParams:
    threshold: float = 0.8       # share of robots holding one opinion
    hold_s: float = 30.0         # ... for at least this long
    # smallest S_DM the subset detector judges: as many robots as the leader's
    # own evaluation needs opinions (n_op), so the leader and its first few
    # members, still on their random initial opinions, cannot "decide" at 30 s
    min_subset: int = 10
    steady_window_s: float = 30.0  # DM robots at steady state: median over the run's last window
    # when the run ends, so that its last window is a steady state:
    # "leader-final": a leader-based run (adaptive s) goes on after the primary
    # detector fires until its leader's own evaluation is final (k consistent
    # decisions: s no longer changes) and one steady window after that, or
    # max_time; "decision": every run ends when the primary detector fires
    # (the leader's evaluation may still be raising s then)
    steady: str = "leader-final"
    # no run ends before this (a fixed coverage window for Moran's I)
    min_time_s: float = 0.0


@dataclass(frozen=True)
class EmulatorParams:
    clock: str = "lockstep"      # or "realtime"
    speed: float = 1.0           # realtime: multiple of 10 ticks/s
    deadline_s: float = 5.0      # lockstep: longest wait for one tick's messages
    start_timeout_s: float = 60.0
    lease_ms: int = 1000         # Zenoh link lease: a frozen peer is seen gone after ~this
    # where the run's Zenoh router lives when none is given (--connect):
    # "gate" (the range-gate process hosts it: one hop for every robot message;
    # measured faster, benchmarks/bench_emulator.py --router both) or
    # "orchestrator" (embedded there)
    router: str = "gate"


@dataclass(frozen=True)
class FaultParams:
    """Disturbances injected by the orchestrator (a schedule drawn from the seed)."""
    malfunction_prob: float = 0.0    # each robot malfunctions once with this probability
    malfunction_min_s: float = 5.0   # ... for U(min, max) seconds
    malfunction_max_s: float = 20.0
    malfunction_window_s: float = 300.0  # ... starting at U(0, window) s
    # Intermittent malfunctions (on when the down mean is > 0): every robot,
    # the leader included, alternates up for Exp(up mean) and down for
    # Exp(down mean) over the whole run, from the stationary state, so a
    # share down / (up + down) of robot-time is down.
    malfunction_up_mean_s: float = 0.0
    malfunction_down_mean_s: float = 0.0
    crash_robots: int = 0            # robots killed (SIGKILL in the emulator) at crash_at_s
    crash_at_s: float = 60.0
    respawn_after_s: float = -1.0    # >= 0: a crashed robot restarts with a fresh controller
    leader_down_at_s: float = -1.0   # >= 0: the leader malfunctions at this time ...
    leader_down_s: float = 60.0      # ... for this long


@dataclass(frozen=True)
class Config:
    profile: str = "paper"
    strategy: str = strategies.default_name()   # the built-in whose class says DEFAULT = True
    robots: int = 100
    seed: int = 7
    black: float = 0.44
    max_time: float = 1500.0     # simulated seconds
    leader_id: Optional[int] = None   # leader-based: None = drawn from the seed
    controller: ControllerParams = field(default_factory=ControllerParams)
    arena: ArenaParams = field(default_factory=ArenaParams)
    body: BodyParams = field(default_factory=BodyParams)
    comm: CommParams = field(default_factory=CommParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    decision: DecisionParams = field(default_factory=DecisionParams)
    emulator: EmulatorParams = field(default_factory=EmulatorParams)
    faults: FaultParams = field(default_factory=FaultParams)
    # strategy name -> the keys of its [strategy.<name>] section (a plugin's
    # Params, core/strategies.py); empty for the built-in strategies
    strategy_params: dict = field(default_factory=dict, hash=False)

    @property
    def tick_rate(self) -> int:
        return self.controller.tick_rate

    @property
    def max_ticks(self) -> int:
        return int(round(self.max_time * self.tick_rate))


# TOML section -> (path of attributes from Config, dataclass); after the
# shared ones, every built-in strategy's own (its class's CONFIG_SECTION and
# Params: core/strategies.py), a path under controller's sections
SECTIONS = {
    "walk": (("controller", "walk"), WalkParams),
    "dmvd": (("controller", "dmvd"), DmvdParams),
    "arena": (("arena",), ArenaParams),
    "body": (("body",), BodyParams),
    "comm": (("comm",), CommParams),
    "noise": (("noise",), NoiseParams),
    "decision": (("decision",), DecisionParams),
    "emulator": (("emulator",), EmulatorParams),
    "faults": (("faults",), FaultParams),
}
SECTIONS.update({name: (("controller", name), strategies.section_params(name))
                 for name in strategies.section_names()})
TOP_LEVEL = ("profile", "strategy", "robots", "seed", "black", "max_time", "leader_id",
             "tick_rate")
CHOICES = {
    "profile": PROFILES,
    "dmvd.voter_rule": ("random-neighbour", "two-neighbours"),
    "dmvd.method": ("dmvd", "dmmd"),
    "emulator.clock": ("lockstep", "realtime"),
    "emulator.router": ("orchestrator", "gate"),
    "decision.steady": ("leader-final", "decision"),
}
PROBABILITIES = {"black", "comm.drop", "noise.ground", "decision.threshold",
                 "faults.malfunction_prob"}
NON_NEGATIVE_INT = {"faults.crash_robots"}
# a strategy section's constraints are beside its fields (metadata "choices",
# "probability", "min": agent/controllers/leader.py's LeaderParams, say)
for _section in strategies.section_names():
    for _f in dataclasses.fields(SECTIONS[_section][1]):
        _key = f"{_section}.{_f.name}"
        if "choices" in _f.metadata:
            CHOICES[_key] = tuple(_f.metadata["choices"])
        if _f.metadata.get("probability"):
            PROBABILITIES.add(_key)
        if _f.metadata.get("min") == 0:
            NON_NEGATIVE_INT.add(_key)
# keys that changed section: a file with the old name gets told the new one
MOVED = {"walk.wheel_base": "body.wheel_base"}
SIGNED = {"faults.respawn_after_s", "faults.leader_down_at_s"}   # negative = off
# > 0: a size, a mass or a divisor (0 crashed pymunk, the floor or the clock)
POSITIVE = {"max_time", "arena.size", "arena.tile", "body.diameter", "body.mass",
            "body.wheel_base", "emulator.speed", "emulator.deadline_s",
            "emulator.start_timeout_s"}
# Zenoh links expire after the lease: measured with 20 robots at load ~20,
# 250 ms crawled (440 late robot-ticks in 118 ticks), 100 ms lost the world
# within 3 s, 1 ms never started; 500 ms ran clean with 20 and 100 robots.
INT_MIN = {"emulator.lease_ms": 500}
S_LIMIT = 32767          # the trace stores s as int16 (orchestrator/observing/trace.py)
MAX_TILES = 10_000_000   # the floor holds 9 bytes a tile (and the recorder an image of it)


def _check_value(name: str, value, default, source: str):
    where = f"{name!r} in {source}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
    elif isinstance(default, int) and name != "leader_id":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        low = INT_MIN.get(name, 0 if name in NON_NEGATIVE_INT or name == "seed" else 1)
        if value < low:
            raise ConfigError(f"{where}: must be >= {low}, got {value}")
        if name.endswith("s_max") and value > S_LIMIT:
            raise ConfigError(f"{where}: must be <= {S_LIMIT}, got {value}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be a finite number, got {value}")
        if value < 0 and name not in SIGNED:
            raise ConfigError(f"{where}: must be a non-negative number, got {value}")
        if value == 0 and name in POSITIVE:
            raise ConfigError(f"{where}: must be greater than 0, got {value}")
        if name in PROBABILITIES and value > 1.0:
            raise ConfigError(f"{where}: must be in [0, 1], got {value}")
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
    if name == "strategy":
        try:
            strategies.resolve(value)
        except strategies.StrategyError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    if name in CHOICES and value not in CHOICES[name]:
        raise ConfigError(f"{where}: {value!r} is not one of {', '.join(CHOICES[name])}")
    if name == "leader_id" and value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 0):
        raise ConfigError(f"{where}: expected a robot id (integer >= 0), got {value!r}")
    return value


def _plugin_value(name: str, value, default, source: str):
    """A plugin parameter: the type of its default (an int is a number where
    the default is a float; a default of None takes anything); ranges are the
    plugin's own (its Params' __post_init__)."""
    where = f"{name!r} in {source}"
    if default is None:
        return value
    if isinstance(default, bool) or isinstance(value, bool):
        if not (isinstance(default, bool) and isinstance(value, bool)):
            raise ConfigError(f"{where}: expected a {type(default).__name__}, got {value!r}")
        return value
    if isinstance(default, float):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if not isinstance(value, type(default)):
        raise ConfigError(f"{where}: expected a {type(default).__name__}, got {value!r}")
    return value


def _strategy_section(name: str, values, current: dict, source: str) -> dict:
    """The checked keys of a [strategy.<name>] section, over ``current``:
    strict keys of the strategy's Params dataclass (core/strategies.py)."""
    where = f"[strategy.{name}]"
    if not isinstance(values, dict):
        raise ConfigError(f"'strategy.{name}' in {source}: expected a table {where}")
    try:
        params = strategies.resolve(name).params
    except strategies.StrategyError as exc:
        raise ConfigError(f"{where} in {source}: {exc}") from None
    if params is None:
        if values:
            raise ConfigError(f"unknown key 'strategy.{name}.{next(iter(values))}' in {source}: "
                              f"strategy {name!r} declares no Params"
                              + (f" (its parameters are the [{name}] section)"
                                 if name in SECTIONS else ""))
        return {}
    defaults = params()
    known = {f.name for f in dataclasses.fields(params)}
    out = dict(current)
    for k, v in values.items():
        if k not in known:
            raise ConfigError(f"unknown key 'strategy.{name}.{k}' in {source}; "
                              f"known keys of {where}: {', '.join(sorted(known))}")
        out[k] = _plugin_value(f"strategy.{name}.{k}", v, getattr(defaults, k), source)
    try:
        params(**out)    # a Params with its own checks (__post_init__) has its say
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where} in {source}: {exc}") from None
    return out


def _apply(cfg: Config, path: tuple, changes: dict) -> Config:
    if not path:
        return dataclasses.replace(cfg, **changes)
    if isinstance(cfg, ControllerParams) and path[0] in cfg.sections:   # a strategy's section
        sections = dict(cfg.sections)
        sections[path[0]] = _apply(sections[path[0]], path[1:], changes)
        return dataclasses.replace(cfg, sections=sections)
    inner = getattr(cfg, path[0])
    return dataclasses.replace(cfg, **{path[0]: _apply(inner, path[1:], changes)})


def build(data: dict, source: str = "command line", base: Optional[Config] = None,
          partial: bool = False) -> Config:
    """A Config from a nested dict (the TOML layout), checked key by key and,
    unless ``partial`` (a layer that more layers will override), as a whole
    (``check``)."""
    data = dict(data)
    profile = data.get("profile", base.profile if base else "paper")
    _check_value("profile", profile, "paper", source)
    cfg = base or Config()
    if base is None and profile == "reference-code":
        for section, values in {**REFERENCE_CODE, **strategies.section_profiles(profile)}.items():
            cfg = _apply(cfg, SECTIONS[section][0], values)
    top = {}
    for key, value in data.items():
        if key in SECTIONS:
            if not isinstance(value, dict):
                raise ConfigError(f"{key!r} in {source}: expected a table [{key}]")
            path, cls = SECTIONS[key]
            current = cfg
            for attr in path:
                current = getattr(current, attr)
            known = {f.name for f in dataclasses.fields(cls)}
            changes = {}
            for k, v in value.items():
                if k not in known:
                    moved = MOVED.get(f"{key}.{k}")
                    if moved:
                        raise ConfigError(f"key '{key}.{k}' in {source} is now '{moved}'")
                    raise ConfigError(f"unknown key '{key}.{k}' in {source}; "
                                      f"known keys of [{key}]: {', '.join(sorted(known))}")
                changes[k] = _check_value(f"{key}.{k}", v, getattr(current, k), source)
            cfg = _apply(cfg, path, changes)
        elif key == "strategy" and isinstance(value, dict):
            # [strategy] name = "..." and [strategy.<name>] sections (TOML
            # cannot hold both strategy = "..." and a [strategy.<name>] table)
            sections = dict(cfg.strategy_params)
            for name, v in value.items():
                if name == "name":
                    top["strategy"] = _check_value("strategy", v, "", source)
                elif isinstance(v, dict):
                    sections[name] = _strategy_section(name, v, sections.get(name, {}), source)
                elif "." in name:     # a sweep's dotted key: strategy.<name>.<key>
                    owner, k = name.rsplit(".", 1)
                    sections[owner] = _strategy_section(owner, {k: v}, sections.get(owner, {}),
                                                        source)
                else:
                    raise ConfigError(
                        f"'strategy.{name}' in {source}: expected 'name' (the strategy) or "
                        f"a table [strategy.<name>] of that strategy's parameters")
            cfg = dataclasses.replace(cfg, strategy_params=sections)
        elif key == "strategy_params" and isinstance(value, dict):   # from to_dict
            sections = dict(cfg.strategy_params)
            for name, v in value.items():
                sections[name] = _strategy_section(name, v, sections.get(name, {}), source)
            cfg = dataclasses.replace(cfg, strategy_params=sections)
        elif key in TOP_LEVEL:
            default = getattr(Config(), key) if key != "tick_rate" else 10
            if key == "tick_rate":
                cfg = _apply(cfg, ("controller",),
                             {"tick_rate": _check_value(key, value, default, source)})
            else:
                top[key] = _check_value(key, value, default, source)
        else:
            raise ConfigError(f"unknown key {key!r} in {source}; known: "
                              f"{', '.join(TOP_LEVEL + tuple(SECTIONS))}")
    cfg = dataclasses.replace(cfg, **top)
    return cfg if partial else check(cfg, source)


def check(cfg: Config, source: str = "command line") -> Config:
    """What no single key shows: values that only clash together. Quick
    (arithmetic only), so a run that cannot work fails before anything starts."""
    f = cfg.faults
    if f.malfunction_down_mean_s > 0 and f.malfunction_up_mean_s <= 0:
        raise ConfigError(f"'faults.malfunction_up_mean_s' in {source}: must be > 0 when "
                          f"'faults.malfunction_down_mean_s' is set (intermittent faults)")
    if cfg.leader_id is not None and cfg.leader_id >= cfg.robots:
        raise ConfigError(f"'leader_id' in {source}: {cfg.leader_id} is not a robot id "
                          f"(0..{cfg.robots - 1})")
    if cfg.max_ticks < 1:
        raise ConfigError(f"'max_time' in {source}: {cfg.max_time} s is less than one tick "
                          f"(1/{cfg.tick_rate} s)")
    a = cfg.arena
    tiles = a.size / a.tile
    if round(tiles) < 1 or abs(tiles - round(tiles)) > 1e-6 * tiles:
        raise ConfigError(f"'arena.tile' in {source}: tile = {a.tile} m does not divide "
                          f"[arena] size = {a.size} m into whole tiles ({tiles:.4g})")
    if round(tiles) ** 2 > MAX_TILES:
        raise ConfigError(f"'arena.tile' in {source}: {round(tiles)} x {round(tiles)} tiles "
                          f"(size {a.size} m, tile {a.tile} m) is more than {MAX_TILES:,}")
    fits = placement_capacity(a.size, cfg.body.diameter / 2)
    if cfg.robots > fits:
        raise ConfigError(
            f"'robots' in {source}: {cfg.robots} robots of [body] diameter = "
            f"{cfg.body.diameter} m cannot be placed in an [arena] size = {a.size} m arena "
            f"(at most {fits}: random placement without overlap)")
    # a strategy section's rules on values that clash together (its owner's
    # config_problem hook; e.g. fixed_s above s_max)
    for section, owner in strategies.section_owners().items():
        problem_of = getattr(owner, "config_problem", None)
        problem = problem_of(cfg.controller.sections[section]) if problem_of else None
        if problem:
            raise ConfigError(f"'{section}.{problem[0]}' in {source}: {problem[1]}")
    # the strategy itself: built and stepped once on synthetic ticks (cached)
    try:
        found = strategies.resolve(cfg.strategy)
        own = strategies.run_params(cfg)
        problem_of = getattr(found.cls, "config_problem", None)   # a plugin's own section
        problem = None
        if problem_of is not None and own is not None and found.section is None:
            problem = problem_of(own)
        if problem:
            raise ConfigError(f"'strategy.{cfg.strategy}.{problem[0]}' in {source}: {problem[1]}")
        strategies.check(cfg.strategy, cfg.controller, own, cfg.robots)
    except strategies.StrategyError as exc:
        raise ConfigError(f"'strategy' in {source}: {exc}") from None
    return cfg


def read_toml(path: str, what: str = "config file") -> dict:
    """A TOML file as a dict; a missing, unreadable or invalid file is a
    ConfigError naming it (config files, scenario files, sweep files)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{what} not found: {path}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:      # TOML is UTF-8 text
        raise ConfigError(f"{path}: not UTF-8 text ({what}s are TOML, UTF-8): byte "
                          f"{exc.object[exc.start]:#04x} at offset {exc.start}") from None


def load(path: Optional[str] = None, overrides: Optional[dict] = None,
         partial: bool = False) -> Config:
    """Profile defaults, then the TOML file, then flag overrides."""
    cfg = None
    if path:
        data = read_toml(path)
        if overrides and "profile" in overrides:
            data["profile"] = overrides["profile"]
        cfg = build(data, path, partial=partial or bool(overrides))
    if overrides:
        cfg = (build(overrides, "command line", base=cfg, partial=partial) if cfg
               else build(overrides, partial=partial))
    return cfg or Config()


def to_dict(cfg: Config) -> dict:
    d = dataclasses.asdict(cfg)
    # the strategies' sections sit beside walk and dmvd, as they always did
    d["controller"].update(d["controller"].pop("sections"))
    if not d["strategy_params"]:
        del d["strategy_params"]   # a built-in strategy's config as before plugins
    return d


def from_dict(d: dict) -> Config:
    """Inverse of ``to_dict`` (a result file's config, or one sent over Zenoh)."""
    d = dict(d)
    controller = d.pop("controller", {}) or {}
    data = {k: v for k, v in d.items() if k in TOP_LEVEL}
    if d.get("strategy_params"):
        data["strategy_params"] = d["strategy_params"]
    data["tick_rate"] = controller.get("tick_rate", 10)
    for section, (path, _) in SECTIONS.items():
        src = controller if path[0] == "controller" else d
        value = src.get(path[-1])
        if value:
            data[section] = value
    return build(data, "config dict", base=Config(profile=d.get("profile", "paper")))
