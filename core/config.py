"""Run configuration: frozen dataclasses, loaded from TOML, overridden by flags.

An unknown key or a bad value is a ``ConfigError`` naming the key and the file;
what a key may be is declared on its dataclass field (core/constraints.py).
Profiles: ``paper`` (default) and ``reference-code`` (values of the authors'
ARGoS code); a profile sets defaults, the file and the flags override them.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from typing import Optional, Sequence

from subcdm.core import strategies
from subcdm.core.constraints import (constraint_of, count, integer, non_negative, one_of,
                                     positive, probability, robot_id, sections, signed,
                                     strategy_name, undeclared)
from subcdm.core.geometry import placement_capacity
from subcdm.core.params import (REFERENCE_CODE, ArenaParams, BodyParams, CommParams,
                         ControllerParams, DmvdParams, NoiseParams, WalkParams)

STRATEGIES = strategies.BUILTIN   # the built-in names (the subcdm distribution's entry points)

PROFILES = ("paper", "reference-code")


class ConfigError(ValueError):
    pass


@dataclass(frozen=True)
class DecisionParams:
    threshold: float = probability(0.8)  # share of robots holding one opinion
    hold_s: float = non_negative(30.0)  # ... for at least this long
    # smallest S_DM the subset detector judges: as many robots as the leader's
    # own evaluation needs opinions (n_op), so the leader and its first few
    # members, still on their random initial opinions, cannot "decide" at 30 s
    min_subset: int = integer(10)
    # DM robots at steady state: median over the run's last window
    steady_window_s: float = non_negative(30.0)
    # when the run ends, so that its last window is a steady state:
    # "leader-final": a leader-based run (adaptive s) goes on after the primary
    # detector fires until its leader's own evaluation is final (k consistent
    # decisions: s no longer changes) and one steady window after that, or
    # max_time; "decision": every run ends when the primary detector fires
    # (the leader's evaluation may still be raising s then)
    steady: str = one_of("leader-final", ("leader-final", "decision"))
    # no run ends before this (a fixed coverage window for Moran's I)
    min_time_s: float = non_negative(0.0)


@dataclass(frozen=True)
class EmulatorParams:
    clock: str = one_of("lockstep", ("lockstep", "realtime"))
    speed: float = positive(1.0)  # realtime: multiple of 10 ticks/s
    deadline_s: float = positive(5.0)  # lockstep: longest wait for one tick's messages
    start_timeout_s: float = positive(60.0)
    # Zenoh link lease: a frozen peer is seen gone after ~this. Links expire
    # after the lease: measured with 20 robots at load ~20, 250 ms crawled (440
    # late robot-ticks in 118 ticks), 100 ms lost the world within 3 s, 1 ms
    # never started; 500 ms ran clean with 20 and 100 robots.
    lease_ms: int = integer(1000, low=500)
    # where the run's Zenoh router lives when none is given (--connect):
    # "gate" (the range-gate process hosts it: one hop for every robot message;
    # measured faster, benchmarks/bench_emulator.py --router both) or
    # "orchestrator" (embedded there)
    router: str = one_of("gate", ("orchestrator", "gate"))


@dataclass(frozen=True)
class FaultParams:
    """Disturbances injected by the orchestrator (a schedule drawn from the seed)."""
    # each robot malfunctions once with this probability
    malfunction_prob: float = probability(0.0)
    malfunction_min_s: float = non_negative(5.0)  # ... for U(min, max) seconds
    malfunction_max_s: float = non_negative(20.0)
    malfunction_window_s: float = non_negative(300.0)  # ... starting at U(0, window) s
    # Intermittent malfunctions (on when the down mean is > 0): every robot,
    # the leader included, alternates up for Exp(up mean) and down for
    # Exp(down mean) over the whole run, from the stationary state, so a
    # share down / (up + down) of robot-time is down.
    malfunction_up_mean_s: float = non_negative(0.0)
    malfunction_down_mean_s: float = non_negative(0.0)
    crash_robots: int = count(0)     # robots killed (SIGKILL in the emulator) at crash_at_s
    crash_at_s: float = non_negative(60.0)
    respawn_after_s: float = signed(-1.0)  # >= 0: a crashed robot restarts with a fresh controller
    leader_down_at_s: float = signed(-1.0)  # >= 0: the leader malfunctions at this time ...
    leader_down_s: float = non_negative(60.0)  # ... for this long


@dataclass(frozen=True)
class Config:
    profile: str = one_of("paper", PROFILES)
    # the built-in whose class says DEFAULT = True
    strategy: str = strategy_name(strategies.default_name())
    robots: int = integer(100)
    seed: int = count(7)
    black: float = probability(0.44)
    max_time: float = positive(1500.0)  # simulated seconds
    leader_id: Optional[int] = robot_id(None)  # leader-based: None = drawn from the seed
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
    strategy_params: dict = sections()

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
# keys that changed section: a file with the old name gets told the new one
MOVED = {"walk.wheel_base": "body.wheel_base"}
MAX_TILES = 10_000_000   # the floor holds 9 bytes a tile (and the recorder an image of it)


def _constraints() -> dict:
    """Dotted key -> the Constraint its field declares (core/constraints.py).
    A section with a field that declares none is refused here, at import: the
    config could not check that key."""
    out = {f.name: constraint_of(f) for f in dataclasses.fields(Config)
           if f.name in TOP_LEVEL}
    out["tick_rate"] = constraint_of(
        next(f for f in dataclasses.fields(ControllerParams) if f.name == "tick_rate"))
    for section, (_, cls) in SECTIONS.items():
        missing = undeclared(cls)
        if missing:
            raise TypeError(f"{cls.__name__} ([{section}]): field(s) {', '.join(missing)} "
                            f"declare no constraint (core/constraints.py)")
        out.update({f"{section}.{f.name}": constraint_of(f) for f in dataclasses.fields(cls)})
    missing = [k for k in TOP_LEVEL if out.get(k) is None]
    if missing:
        raise TypeError(f"Config: {', '.join(missing)} declare no constraint")
    return out


CONSTRAINTS = _constraints()


def _check_value(name: str, value, source: str):
    """A key's value checked against the constraint its field declares."""
    constraint = CONSTRAINTS[name]
    try:
        value = constraint.check(value)
    except ValueError as exc:
        raise ConfigError(f"{name!r} in {source}: {exc}") from None
    if constraint.kind == "strategy":
        try:
            strategies.resolve(value)
        except strategies.StrategyError as exc:
            raise ConfigError(f"{name!r} in {source}: {exc}") from None
    return value


def _plugin_value(name: str, value, default, source: str, constraint=None):
    """A plugin parameter: checked against the constraint its field declares
    (core/constraints.py), if it declares one; else the type of its default
    (an int is a number where the default is a float; a default of None takes
    anything), ranges being the plugin's own (its Params' __post_init__)."""
    where = f"{name!r} in {source}"
    if constraint is not None:
        try:
            return constraint.check(value)
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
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
        found = strategies.resolve(name)
    except strategies.StrategyError as exc:
        raise ConfigError(f"{where} in {source}: {exc}") from None
    params = found.params
    if found.section is not None:
        # its Params are read from that section (strategies.run_params): keys
        # here would be kept in the config and never reach a robot
        if values:
            k = next(iter(values))
            raise ConfigError(f"unknown key 'strategy.{name}.{k}' in {source}: strategy "
                              f"{name!r} reads the [{found.section}] section "
                              f"(its key is '{found.section}.{k}')")
        return {}
    if params is None:
        if values:
            raise ConfigError(f"unknown key 'strategy.{name}.{next(iter(values))}' in {source}: "
                              f"strategy {name!r} declares no Params"
                              + (f" (its parameters are the [{name}] section)"
                                 if name in SECTIONS else ""))
        return {}
    defaults = params()
    known = {f.name: f for f in dataclasses.fields(params)}
    out = dict(current)
    for k, v in values.items():
        if k not in known:
            raise ConfigError(f"unknown key 'strategy.{name}.{k}' in {source}; "
                              f"known keys of {where}: {', '.join(sorted(known))}")
        out[k] = _plugin_value(f"strategy.{name}.{k}", v, getattr(defaults, k), source,
                               constraint_of(known[k]))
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
    _check_value("profile", profile, source)
    cfg = base or defaults(profile)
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
                changes[k] = _check_value(f"{key}.{k}", v, source)
            cfg = _apply(cfg, path, changes)
        elif key == "strategy" and isinstance(value, dict):
            # [strategy] name = "..." and [strategy.<name>] sections (TOML
            # cannot hold both strategy = "..." and a [strategy.<name>] table)
            sections = dict(cfg.strategy_params)
            for name, v in value.items():
                if name == "name":
                    top["strategy"] = _check_value("strategy", v, source)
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
            if key == "tick_rate":
                cfg = _apply(cfg, ("controller",), {"tick_rate": _check_value(key, value, source)})
            else:
                top[key] = _check_value(key, value, source)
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
        # a plugin's own rule: on its [strategy.<name>] section, or on the
        # built-in's section it reads (a variant may be stricter than the
        # section's owner, checked above)
        problem_of = getattr(found.cls, "config_problem", None)
        problem = None
        owner = strategies.section_owners().get(found.section)
        if problem_of is not None and own is not None and found.cls is not owner:
            problem = problem_of(own)
        if problem:
            key = found.section if found.section is not None else f"strategy.{cfg.strategy}"
            raise ConfigError(f"'{key}.{problem[0]}' in {source}: {problem[1]}")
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


def defaults(profile: str = "paper") -> Config:
    """The profile's defaults: the paper's values, or those of the authors'
    code (core/params.py REFERENCE_CODE for the shared sections, each
    strategy's own PROFILES hook for its section)."""
    cfg = Config(profile=profile)
    if profile == "reference-code":
        for section, values in {**REFERENCE_CODE,
                                **strategies.section_profiles(profile)}.items():
            cfg = _apply(cfg, SECTIONS[section][0], values)
    return cfg


def nested(settings: dict) -> dict:
    """Settings in the TOML layout: a dotted key (``comm.drop``, a sweep's
    ``strategy.<name>.<key>``) goes into its section, a dict holds a section's
    keys, and ``strategy`` beside a ``[strategy.<name>]`` section becomes
    ``[strategy] name = ...`` (TOML cannot hold both)."""
    out: dict = {}

    def section(name: str) -> dict:
        held = out.get(name)
        if held is not None and not isinstance(held, dict):
            out[name] = held = {"name": held}
        return out.setdefault(name, {})

    for key, value in settings.items():
        if "." in key:
            head, rest = key.split(".", 1)
            section(head)[rest] = value
        elif isinstance(value, dict):
            section(key).update(value)
        elif isinstance(out.get(key), dict):
            out[key]["name"] = value
        else:
            out[key] = value
    return out


def layered(file: Optional[str] = None, scenario: Optional[str] = None,
            settings: Sequence = (), strategy_params: Optional[dict] = None) -> Config:
    """The one config pipeline of the command line, the API and sweeps:

    the profile's defaults, then the config ``file``, then the ``scenario``
    file (a path: ``path_of`` in orchestrator/experiments/scenarios/ resolves
    a built-in name), then each ``settings`` layer in order, a ``(data,
    where)`` pair: flags, API keywords or a sweep point's keys, in the TOML
    layout or dotted (``nested``), ``where`` naming where they came from
    ("command line", "subcdm settings", a sweep file). ``strategy_params``:
    keys of the ``[strategy.<name>]`` section of whichever strategy the layers
    chose (they count as the last settings layer's).

    The profile is the one the last layer naming it gives (a flag over a
    scenario over a file): its defaults are the bottom layer whichever layer
    named it. Every key is checked as its layer is read, naming the key and
    the layer's file; the whole config once, at the end (a file's arena may be
    too small for the default robots and right for the robots a flag gives),
    naming every layer given ("run.toml and noise-20.toml and command line")."""
    layers = []
    if file:
        layers.append((read_toml(file), file))
    if scenario:
        layers.append((read_toml(scenario, "scenario file"), scenario))
    given = [where for _, where in layers]
    for data, where in settings:
        if data:
            layers.append((nested(data), where))
            given.append(where)
    # strategy_params count as the last settings layer's (given even if its data is empty)
    own_where = settings[-1][1] if settings else "command line"
    if strategy_params and own_where not in given:
        given.append(own_where)
    profile, named_in = "paper", None
    for data, where in layers:
        if "profile" in data:
            profile, named_in = data["profile"], where
    if named_in is not None:
        _check_value("profile", profile, named_in)
    cfg = defaults(profile)
    for data, where in layers:
        data = {k: v for k, v in data.items() if k != "profile"}
        if data:
            cfg = build(data, where, base=cfg, partial=True)
    if strategy_params:
        cfg = build({"strategy": {cfg.strategy: dict(strategy_params)}}, own_where, base=cfg,
                    partial=True)
    return check(cfg, " and ".join(dict.fromkeys(given)) or "the defaults")


def load(path: Optional[str] = None, overrides: Optional[dict] = None) -> Config:
    """Profile defaults, then the TOML file, then flag overrides (``layered``)."""
    return layered(path, settings=[(overrides or {}, "command line")])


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
