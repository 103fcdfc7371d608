"""Strategies by name: the built-in ones and plugins, one resolver for every side.

A strategy is a controller class. It is found by name in the entry-point group
``subcdm.strategies`` (this project registers its own three there, in
pyproject.toml) or given directly as ``module:Class``. The config check, the
in-process engine, every robot, world and gate process and the CLI all go
through ``resolve``, so a name means the same class everywhere.

The contract of a strategy class (docs/api.md, "Strategy plugins"):
  - ``Cls(setup)``: built from a ``subcdm.core.messages.RobotSetup`` (robot id,
    initial opinion, the robot's own seeded ``rng``, the run's controller
    parameters, its own parameters, the initial leader, the swarm size);
  - ``step(sense, inbox) -> subcdm.core.messages.Output``: wheel speeds, a broadcast
    (a dict of ``subcdm.core.protocol.BROADCAST_FIELDS``, JSON as is) or None, and a
    ``Telemetry`` (opinion 0/1, role: ROLE_DM or ROLE_LEADER for a
    decision-making robot, s >= 0, alpha or None, final or None);
  - optional ``Params``: a dataclass (every field with a default) holding the
    keys of its ``[strategy.<name>]`` config section;
  - optional ``BROADCAST_FIELDS``: the strategy's own broadcast keys, beside
    the shared ones, as ``{key: (shape, check)}`` or ``(shape, check,
    meaning)``: a description and a predicate on the value as JSON gives it
    back. A key may not redefine a shared or built-in one (its meaning is
    fixed for every listener) but with the same shape (a variant of a
    built-in says the same).
  - optional hooks, read from the class, through which the built-ins too own
    everything of theirs (docs/api.md, "On the class"): ``CONFIG_SECTION``,
    ``PROFILES``, ``config_problem``, ``has_initial_leader``,
    ``waits_for_final``, ``TRACKS_LEADERS``, ``summary``, ``fixed_s``,
    ``RERUN_LAYERS``. Nothing in ``subcdm.core`` names a strategy.
``check`` builds one robot of a strategy and steps it on a few synthetic
ticks, so a plugin that cannot be imported or breaks the contract is a
``StrategyError`` naming it before any process starts. (Built-ins may build
through a classmethod ``from_setup`` instead of ``Cls(setup)``.)
"""
from __future__ import annotations

import dataclasses
import importlib
import inspect
import random
import re
from importlib import metadata
from typing import Any, NamedTuple, Optional

import orjson

from subcdm.core import protocol as P
from subcdm.core.messages import NOTHING_NEAR, Output, RobotSetup, Sense, Telemetry, Received
# the entry points, the built-ins and their config sections: core/sections.py
# (stdlib only, so that core/params.py's ControllerParams can read them)
from subcdm.core.sections import (BUILTIN, BUILTIN_REFS, DISTRIBUTION, GROUP,  # noqa: F401
                                  StrategyError, _load_ref, builtin_classes, default_name,
                                  section_defaults, section_names, section_owners,
                                  section_params, section_profiles, _sections)
CHECK_TICKS = 40              # synthetic ticks a strategy is stepped on by ``check``


class StrategyFailure(RuntimeError):
    """A strategy that raised or broke the contract at run time, at one robot
    and tick: the run ends (status "failed") with this as its error."""

    def __init__(self, strategy: str, robot: int, tick: int, error: str):
        self.strategy, self.robot, self.tick, self.error = strategy, robot, tick, error
        super().__init__(failure_message(strategy, robot, tick, error))


def failure_message(strategy: str, robot, tick, error: str) -> str:
    """One line naming the strategy, the robot, the tick and the error's first line."""
    lines = str(error).strip().splitlines()
    return (f"strategy {strategy!r} failed at robot {robot}, tick {tick}: "
            f"{lines[0] if lines else 'no message'}")


def exception_line(exc: BaseException) -> str:
    """``Type: first line of the message`` of an exception."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def output_problem(out, strategy: "Strategy") -> Optional[str]:
    """What in one step's output breaks the contract (the wire's checks: an
    Output, its Telemetry, wheels and broadcast as the gate reads them), or
    None. ~10 us: every robot process checks each of its outputs; the
    in-process engine checks the cheap parts every tick and this one when
    they fail (orchestrator/running/inprocess.py)."""
    return _output_problem(out, strategy)


class Strategy(NamedTuple):
    name: str                 # as given: an entry-point name or module:Class
    cls: Any                  # the controller class
    params: Optional[type]    # its Params dataclass, or None
    shapes: dict = P.BROADCAST_SHAPES   # broadcast key -> (shape, check): shared + its own
    section: Optional[str] = None       # its CONFIG_SECTION (params in cfg.controller), or None

    def broadcast_problems(self, payload: dict) -> list:
        """``subcdm.core.protocol.broadcast_problems`` with this strategy's own keys too."""
        return P.broadcast_problems(payload, self.shapes)

    def build(self, setup: RobotSetup):
        """One robot's controller."""
        make = getattr(self.cls, "from_setup", None)
        return make(setup) if make is not None else self.cls(setup)

    def params_of(self, values: Optional[dict]):
        """Its Params from a [strategy.<name>] section's (checked) values, or None."""
        if self.params is None:
            return None
        return self.params(**(values or {}))


_entry_points = None          # name -> EntryPoint of the group, read once per process
_resolved = {}                # name -> Strategy
_checked = set()              # (name, repr of the parameters) that passed ``check``


def registered() -> dict:
    """Every strategy name of the ``subcdm.strategies`` entry points (read once
    per process: the robot-process zygote reads them before it forks)."""
    global _entry_points
    if _entry_points is None:
        found, clash = {}, {}
        for ep in metadata.entry_points(group=GROUP):
            held = found.get(ep.name)
            if ep.name in BUILTIN_REFS and _dist_of(ep) != DISTRIBUTION:
                continue           # a built-in's name is this project's, whoever else claims it
            if held is not None and held.value != ep.value:
                clash.setdefault(ep.name, [held]).append(ep)
            found[ep.name] = held or ep
        _ambiguous.clear()
        _ambiguous.update(clash)
        _entry_points = found
    return _entry_points


_ambiguous = {}               # name -> its EntryPoints, when two distributions claim it


def _dist_of(ep) -> str:
    dist = getattr(ep, "dist", None)
    return (dist.metadata["Name"] or "").lower() if dist is not None else ""


# The Rerun layers a strategy may ask for (RERUN_LAYERS; drawn by
# subcdm.orchestrator.observing.rerun_draw): "leader-s", the s of the robot
# in ROLE_LEADER (a plot, and "leader elected" / "s a -> b" events);
# "s-distribution", the robots' s (mean, min, max plots, "s_i up" events);
# "alpha", the robots' mean alpha.
RERUN_LAYERS = ("leader-s", "s-distribution", "alpha")
_HOOKS = ("config_problem", "has_initial_leader", "waits_for_final", "summary", "fixed_s")


def names() -> tuple:
    """The built-in names first, then every installed plugin's."""
    return BUILTIN + tuple(sorted(set(registered()) - set(BUILTIN)))





def _entries(cls) -> dict:
    own = getattr(cls, "BROADCAST_FIELDS", None)
    return own if isinstance(own, dict) else {}


def broadcast_fields() -> dict:
    """Key -> meaning: the shared keys (core/protocol.py) and every built-in
    strategy's own (its BROADCAST_FIELDS)."""
    out = dict(P.BROADCAST_FIELDS)
    for cls in builtin_classes().values():
        for key, entry in _entries(cls).items():
            out.setdefault(key, entry[2] if len(entry) > 2 else entry[0])
    return out


def _builtin_shapes() -> dict:
    """Key -> (shape, check): the shared keys and the built-ins' own; a
    strategy may send any of these (as before each strategy declared its own)."""
    out = dict(P.BROADCAST_SHAPES)
    for cls in builtin_classes().values():
        for key, entry in _entries(cls).items():
            out.setdefault(key, (entry[0], entry[1]))
    return out


def run_params(cfg):
    """The Params instance of a run's strategy: from its CONFIG_SECTION (a
    built-in's, ``cfg.controller.sections``) or its ``[strategy.<name>]``
    section; None if it declares no Params."""
    found = resolve(cfg.strategy)
    if found.section is not None:
        values = cfg.controller.sections[found.section]
        if type(values) is found.params:
            return values
        return found.params(**dataclasses.asdict(values))
    return found.params_of(cfg.strategy_params.get(cfg.strategy))


def hook(name: str, attr: str, default=None):
    """A strategy class's optional hook (or ``default``)."""
    return getattr(resolve(name).cls, attr, default)


def resolve(name: str) -> Strategy:
    """The strategy called ``name``: an entry point of ``subcdm.strategies``
    or ``module:Class``; StrategyError (naming it) if it cannot be loaded or
    is not a strategy class."""
    got = _resolved.get(name)
    if got is not None and _current(got.cls):
        return got
    if not isinstance(name, str) or not name:
        raise StrategyError(f"strategy {name!r}: expected a name")
    if ":" in name:
        cls = _load_ref(name, name)
    else:
        ep = registered().get(name)
        if name in _ambiguous:      # which one is installed last is no answer
            raise StrategyError(f"strategy {name!r} is registered by more than one installed "
                                f"distribution ({GROUP}): " + ", ".join(
                                    f"{_dist_of(e) or '?'} ({e.value})" for e in _ambiguous[name])
                                + "; uninstall one, or give module:Class")
        ref = ep.value if ep is not None else BUILTIN_REFS.get(name)
        if ref is None:
            raise StrategyError(f"unknown strategy {name!r}: not one of {', '.join(names())} "
                                f"(entry points {GROUP}), nor module:Class")
        cls = _load_ref(name, ref)
    if not inspect.isclass(cls):
        raise StrategyError(f"strategy {name!r}: {cls!r} is not a class")
    step = getattr(cls, "step", None)
    if not callable(step):
        raise StrategyError(f"strategy {name!r}: {cls.__name__} has no step(sense, inbox)")
    try:
        inspect.signature(step).bind(None, None, None)
    except (TypeError, ValueError):
        raise StrategyError(f"strategy {name!r}: {cls.__name__}.step must take (sense, inbox), "
                            f"has {inspect.signature(step)}") from None
    params = getattr(cls, "Params", None)
    if params is not None:
        if not dataclasses.is_dataclass(params):
            raise StrategyError(f"strategy {name!r}: {cls.__name__}.Params is not a dataclass")
        missing = [f.name for f in dataclasses.fields(params)
                   if f.default is dataclasses.MISSING
                   and f.default_factory is dataclasses.MISSING]
        if missing:
            raise StrategyError(f"strategy {name!r}: {cls.__name__}.Params fields need "
                                f"defaults: {', '.join(missing)}")
    section = _section_of(name, cls, params)
    for attr in _HOOKS:
        if getattr(cls, attr, None) is not None and not callable(getattr(cls, attr)):
            raise StrategyError(f"strategy {name!r}: {cls.__name__}.{attr} is not callable")
    layers = getattr(cls, "RERUN_LAYERS", ())
    if (not isinstance(layers, tuple) or any(x not in RERUN_LAYERS for x in layers)
            or {"leader-s", "s-distribution"} <= set(layers)):   # both draw plots/s
        raise StrategyError(f"strategy {name!r}: {cls.__name__}.RERUN_LAYERS must be a tuple "
                            f"of {', '.join(RERUN_LAYERS)} (not both leader-s and "
                            f"s-distribution); got {layers!r}")
    if "s-distribution" in layers and not (params is not None and isinstance(
            getattr(params(), "s_max", None), int)):     # its plot's axis and histogram
        raise StrategyError(f"strategy {name!r}: {cls.__name__}.RERUN_LAYERS has "
                            f"'s-distribution', which needs an int s_max in its Params")
    got = Strategy(name, cls, params, _shapes_of(name, cls), section)
    _resolved[name] = got
    return got


def _section_of(name: str, cls, params) -> Optional[str]:
    """The class's CONFIG_SECTION, checked: a built-in's section, with Params
    of the same keys (a variant of a built-in reads that built-in's section)."""
    section = getattr(cls, "CONFIG_SECTION", None)
    if section is None:
        return None
    where = f"strategy {name!r}: {cls.__name__}.CONFIG_SECTION = {section!r}"
    if params is None:
        raise StrategyError(f"{where} needs a Params dataclass")
    known = _sections()
    if section not in known:
        raise StrategyError(f"{where} is not a built-in's section ({', '.join(known)}); "
                            f"a plugin's own parameters are [strategy.<name>]")
    want = [f.name for f in dataclasses.fields(known[section][0])]
    if [f.name for f in dataclasses.fields(params)] != want:
        raise StrategyError(f"{where}: its Params must have that section's keys "
                            f"({', '.join(want)})")
    return section


def _shapes_of(name: str, cls) -> dict:
    """The shared and built-in broadcast shapes plus the class's own
    BROADCAST_FIELDS (checked: a non-empty key, a description, a predicate;
    a key of the shared or built-in table only with the same shape)."""
    own = getattr(cls, "BROADCAST_FIELDS", None)
    base = _builtin_shapes()
    if own is None:
        return base
    where = f"strategy {name!r}: {cls.__name__}.BROADCAST_FIELDS"
    if not isinstance(own, dict):
        raise StrategyError(f"{where} must be a dict {{key: (shape, check)}}, "
                            f"got {type(own).__name__}")
    shapes = dict(base)
    for key, entry in own.items():
        if not isinstance(key, str) or not key:
            raise StrategyError(f"{where}: key {key!r} is not a non-empty string")
        if (not isinstance(entry, tuple) or len(entry) not in (2, 3)
                or not isinstance(entry[0], str) or not callable(entry[1])):
            raise StrategyError(f"{where}[{key!r}] must be (shape description, check), "
                                f"a string and a predicate; got {entry!r}")
        if key in base and (key in P.BROADCAST_SHAPES or base[key][0] != entry[0]):
            raise StrategyError(f"{where}: {key!r} is a built-in key "
                                f"({broadcast_fields()[key]}); choose another")
        if key in base:
            continue                  # the same key as a built-in's, the same shape
        shapes[key] = (entry[0], entry[1])
    return shapes


def _current(cls) -> bool:
    """The class is still the one its module (as imported now) holds: a
    module reloaded since (a Dask upload of a new version) makes the cached
    class stale."""
    import sys
    obj = sys.modules.get(cls.__module__)
    for part in cls.__qualname__.split("."):
        obj = getattr(obj, part, None)
    return obj is cls


def _is_builtin(cls) -> bool:
    """The class is one this project ships (one of its own built-in
    references): by identity, never by its module's name, so a user's plugin
    in a package called ``agent`` (or ``subcdm_x``) is still hashed and shipped."""
    for name, ref in BUILTIN_REFS.items():
        module, _, attr = ref.partition(":")
        import sys
        mod = sys.modules.get(module)
        if mod is not None and getattr(mod, attr, None) is cls:
            return True
    return False


def forget(name: str):
    """Drop a plugin's cached class and its modules (the top-level package
    and every submodule), so that the next ``resolve`` imports it afresh from
    sys.path: a Dask worker that was sent a new version reloads only the top
    module. Nothing for a built-in."""
    import sys
    got = _resolved.pop(name, None)
    for key in [k for k in _checked if k[0] == name]:
        _checked.discard(key)
    if got is None or _is_builtin(got.cls):
        return
    top = got.cls.__module__.split(".")[0]
    for mod in [m for m in sys.modules if m == top or m.startswith(top + ".")]:
        del sys.modules[mod]
    importlib.invalidate_caches()


def import_root(name: str) -> Optional[str]:
    """For a ``module:Class`` strategy, the sys.path entry its top-level
    package was found in (the emulator's children get it on PYTHONPATH), or
    None."""
    if ":" not in name:
        return None
    import os
    import sys
    top = name.partition(":")[0].split(".")[0]
    mod = sys.modules.get(top)
    path = getattr(mod, "__file__", None)
    if not path:
        return None
    here = os.path.dirname(os.path.abspath(path))
    if os.path.basename(path) == "__init__.py":
        here = os.path.dirname(here)
    return here


def _top_module(name: str):
    """The top-level module (or package) a plugin's class lives in."""
    import sys
    cls = resolve(name).cls
    return sys.modules[cls.__module__.split(".")[0]]


def _sources(mod) -> list:
    """[(path relative to the directory the top-level module is in, its
    bytes)] of a module, or of every .py file of a package, sorted; read
    through importlib.resources, so a package on the path as a zip (shipped
    to a Dask worker) reads as one in a directory."""
    from importlib import resources
    spec = getattr(mod, "__spec__", None)
    if spec is None or spec.origin is None:
        return []
    if not spec.submodule_search_locations:           # a single module
        return [(f"{mod.__name__}.py", spec.loader.get_data(spec.origin))]
    out = []

    def walk(node, rel):
        for child in sorted(node.iterdir(), key=lambda c: c.name):
            if child.is_dir():
                if child.name != "__pycache__":
                    walk(child, f"{rel}/{child.name}")
            elif child.name.endswith(".py"):
                out.append((f"{rel}/{child.name}", child.read_bytes()))
    walk(resources.files(mod), mod.__name__)
    return out


def plugin_code(name: str) -> Optional[str]:
    """For a plugin (not a built-in), a hash of its top-level package's
    source as this process imports it; None for a built-in (the project's own
    code, whose fingerprint is checked apart). A cluster worker with another
    version of a plugin would give other rows for the same run key."""
    import hashlib
    if _is_builtin(resolve(name).cls):
        return None
    sources = _sources(_top_module(name))
    if not sources:
        raise StrategyError(f"strategy {name!r}: no source files found for its module "
                            f"{_top_module(name).__name__!r} (a namespace package? give it an "
                            f"__init__.py)")
    h = hashlib.sha256()
    for rel, data in sources:
        h.update(rel.encode() + b"\0" + data + b"\0")
    return h.hexdigest()[:16]


def plugin_archive(name: str, directory: str) -> Optional[str]:
    """A ``module:Class`` plugin that is not installed (its top-level package
    is not under site-packages) zipped into ``directory``, its top-level
    package or module at the archive's root, for a Dask cluster to put on its
    workers' sys.path (``Client.upload_file``); None for a built-in or an
    installed plugin (every worker must have that installed itself)."""
    import os
    import site
    import sysconfig
    import zipfile
    code = plugin_code(name) if ":" in name else None
    if code is None:
        return None
    mod = _top_module(name)
    base = import_root(name)
    if not base or not os.path.isdir(base):
        return None                                     # not from a plain directory
    paths = sysconfig.get_paths()
    installed = {os.path.realpath(p) for p in (paths["purelib"], paths["platlib"],
                                                *site.getsitepackages())}
    if os.path.realpath(base) in installed:
        return None
    path = os.path.join(directory, f"subcdm-plugin-{mod.__name__}-{code}.zip")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for rel, data in _sources(mod):
            z.writestr(rel, data)
    return path


def safe_name(name: str) -> str:
    """A strategy's name in run ids and file names (module:Class -> module-Class)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name)


def _synthetic_ticks():
    """Senses and inboxes of the check: black then white ground, nothing
    near, then an obstacle ahead; a disseminating neighbour from tick 1."""
    near = tuple(0.5 if k in (0, 23) else 0.0 for k in range(24))
    heard = Received(1, 0.5, 0.3, {"o": 0, "d": 1})
    for t in range(CHECK_TICKS):
        ground = (0.0,) * 4 if (t // 5) % 2 == 0 else (1.0,) * 4
        yield Sense(t, ground, near if t >= CHECK_TICKS // 2 else NOTHING_NEAR), \
            (tuple(heard),) if t else ()


def _output_problem(out, strategy: Strategy) -> Optional[str]:
    if not isinstance(out, Output):
        return (f"step returned {type(out).__name__}, not subcdm.core.messages.Output"
                f"(command, broadcast, Telemetry(...))")
    if not isinstance(out.telemetry, Telemetry):
        return "its telemetry is not a subcdm.core.messages.Telemetry"
    try:       # the body of its robot/<id>/out message, as the gate reads it
        msg = orjson.loads(orjson.dumps({"id": 0, "w": list(out.command),
                                         "tel": list(out.telemetry), "b": out.broadcast}))
    except (TypeError, orjson.JSONEncodeError) as exc:
        return f"its output is not JSON ({exc}): command, telemetry and broadcast must be"
    try:
        P.check_out(msg, 0)
    except (P.ProtocolError, TypeError) as exc:
        return f"{exc} (got command {out.command!r}, telemetry {tuple(out.telemetry)!r})"
    b = out.broadcast
    if b is not None:
        if not isinstance(b, dict):
            return f"its broadcast {b!r} is not a dict (or None)"
        try:
            problems = strategy.broadcast_problems(b)
        except Exception as exc:   # the plugin's own check raised
            problems = [f"checking it raised {type(exc).__name__}: {exc}"]
        if problems:
            return (f"its broadcast {b!r} is outside the contract "
                    f"(core/protocol.py BROADCAST_FIELDS and the strategy's own): "
                    f"{'; '.join(problems)}")
        if orjson.loads(orjson.dumps(b)) != b:
            return (f"its broadcast {b!r} does not come back from JSON unchanged "
                    f"(lists, not tuples): the engines would differ")
    return None


def check(name: str, controller_params, strategy_params=None, robots: int = 2):
    """Build robot 0 of strategy ``name`` (the designated leader) and step it
    on CHECK_TICKS synthetic ticks, checking every output against the wire
    contract; StrategyError naming the strategy and the first problem. The
    robot draws from a throwaway stream, not the run's. Cached per process."""
    strategy = resolve(name)
    key = (name, repr(controller_params), repr(strategy_params))
    if key in _checked:
        return strategy
    setup = RobotSetup(robot_id=0, opinion=1, rng=random.Random(0), params=controller_params,
                       strategy_params=strategy_params, leader_id=0, robots=max(robots, 2))
    where = f"strategy {name!r} ({strategy.cls.__module__}.{strategy.cls.__qualname__})"
    try:
        ctrl = strategy.build(setup)
    except Exception as exc:
        raise StrategyError(f"{where}: building a robot failed: "
                            f"{type(exc).__name__}: {exc}") from None
    for sense, inbox in _synthetic_ticks():
        try:
            out = ctrl.step(sense, inbox)
        except Exception as exc:
            raise StrategyError(f"{where}: step failed at synthetic tick {sense.tick}: "
                                f"{type(exc).__name__}: {exc}") from None
        problem = _output_problem(out, strategy)
        if problem:
            raise StrategyError(f"{where}: at synthetic tick {sense.tick}, {problem}")
    _checked.add(key)
    return strategy
