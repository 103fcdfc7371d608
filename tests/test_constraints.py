"""What a config key may be is declared on its dataclass field
(core/constraints.py): every field of every section declares it, the config
enforces each declared bound with a message naming the key and the file, a
section with an undeclared field is refused, and a plugin's Params field that
declares one is held to it."""
from __future__ import annotations

import dataclasses
import math

import pytest

from subcdm.core import strategies

from subcdm.core import config as C
from subcdm.core.constraints import KEY, Constraint, constraint_of, integer, undeclared
from subcdm.core.config import CONSTRAINTS, SECTIONS, TOP_LEVEL, Config, ConfigError, build
from subcdm.core.params import S_MAX


def sections_of(cls, seen=None):
    """Every dataclass reachable from ``cls`` through its fields' defaults."""
    seen = [] if seen is None else seen
    if cls in seen:
        return seen
    seen.append(cls)
    for f in dataclasses.fields(cls):
        if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(
                f.default_factory):
            sections_of(f.default_factory, seen)
    return seen


# the kind a field's default calls for
KIND_OF = {bool: {"bool"}, int: {"int"}, float: {"float"}, str: {"str", "strategy"},
           type(None): {"robot-id"}, dict: {"sections"}}


def test_every_field_of_the_config_declares_a_constraint_of_its_type():
    classes = sections_of(Config)
    # the strategies' own sections (ControllerParams.sections: their classes' Params)
    classes += [c for c in (strategies.section_params(n) for n in strategies.section_names())
                if c not in classes]
    # every section the config reads is among them (and nothing is read unseen)
    assert {cls for _, cls in SECTIONS.values()} <= set(classes)
    numeric = 0
    for cls in classes:
        assert undeclared(cls) == [], cls.__name__
        for f in dataclasses.fields(cls):
            c = constraint_of(f)
            if c is None:              # a nested section (its fields are checked here too)
                assert dataclasses.is_dataclass(f.default_factory), (cls, f.name)
                continue
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            assert c.kind in KIND_OF[type(default)], (cls.__name__, f.name, c)
            numeric += type(default) in (int, float)
            assert c.kind in ("sections", "robot-id") or c.check(default) == default, \
                (cls.__name__, f.name, "its own default breaks its constraint")
    assert numeric > 60            # 68 today: the walk finds the fields


def test_every_key_of_a_file_has_its_constraint():
    keys = set(TOP_LEVEL) | {f"{s}.{f.name}" for s, (_, cls) in SECTIONS.items()
                             for f in dataclasses.fields(cls)}
    assert set(CONSTRAINTS) == keys
    assert all(isinstance(c, Constraint) for c in CONSTRAINTS.values())


def _data(key, value):
    if "." in key:
        section, name = key.split(".")
        return {section: {name: value}}
    return {key: value}


def _outside(c: Constraint):
    """Values just outside each bound the constraint declares."""
    out = []
    if c.kind == "int":
        out.append(c.low - 1)
        if c.high is not None:
            out.append(c.high + 1)
        out.append(float(c.low) + 0.5)           # not an integer
    elif c.kind == "float":
        if c.low is not None:
            out.append(c.low - 0.25)
        if c.above_low:
            out.append(c.low)
        if c.high is not None:
            out.append(c.high + 0.25)
        out += [math.inf, math.nan, "1"]
    elif c.kind == "bool":
        out.append(1)
    elif c.kind in ("str", "strategy"):
        out += [3, "no-such-value"]
    elif c.kind == "robot-id":
        out += [-1, 1.5, True]
    return out


@pytest.mark.parametrize("key", sorted(CONSTRAINTS))
def test_every_declared_bound_is_enforced_naming_the_key_and_the_file(key, tmp_path):
    c = CONSTRAINTS[key]
    bad = _outside(c)
    assert bad, key
    for value in bad:
        with pytest.raises(ConfigError) as err:
            build(_data(key, value), "bad.toml", partial=True)
        assert f"{key!r} in bad.toml" in str(err.value), (key, value, str(err.value))
    # and the bound itself is taken (one key at a time; the whole is checked later)
    if c.kind in ("int", "float") and c.low is not None and not c.above_low:
        assert build(_data(key, c.low), "ok.toml", partial=True) is not None
    if c.kind in ("int", "float") and c.high is not None:
        assert build(_data(key, c.high), "ok.toml", partial=True) is not None


def test_the_s_limit_is_the_wires_and_the_traces():
    """One limit for s: both s_max keys are bounded by core/params.S_MAX, the
    number the wire checks s against (core/protocol.S_MAX is it) and that the
    trace's int16 holds."""
    import numpy as np
    from subcdm.core import protocol
    assert protocol.S_MAX is S_MAX == np.iinfo(np.int16).max
    for section in ("leader", "distributed"):
        assert CONSTRAINTS[f"{section}.s_max"].high == S_MAX
        build({section: {"s_max": S_MAX}}, partial=True)
        with pytest.raises(ConfigError, match=f"'{section}.s_max'.*<= {S_MAX}"):
            build({section: {"s_max": S_MAX + 1}}, partial=True)
    assert not hasattr(C, "S_LIMIT")


def test_a_section_with_an_undeclared_field_is_refused(monkeypatch):
    """The negative control of the walk above: a field added without a
    constraint is named, and the config refuses to start with it."""
    @dataclasses.dataclass(frozen=True)
    class NewParams:
        known: int = integer(3)
        forgotten: float = 0.5

    assert undeclared(NewParams) == ["forgotten"]
    monkeypatch.setitem(C.SECTIONS, "new", (("new",), NewParams))
    with pytest.raises(TypeError, match=r"NewParams \(\[new\]\): field\(s\) forgotten"):
        C._constraints()


def test_a_plugins_declared_constraint_is_held(tmp_path, monkeypatch):
    """A plugin's Params field may declare a constraint too (the same
    vocabulary); one that does not keeps the type-of-default rule."""
    (tmp_path / "bounded_strategy.py").write_text(
        "from dataclasses import dataclass\n"
        "from subcdm.core.constraints import integer, probability\n"
        "from subcdm.strategy import ROLE_IDLE, Output, RandomWalk, Telemetry\n"
        "@dataclass(frozen=True)\n"
        "class BoundedParams:\n"
        "    k: int = integer(4)\n"
        "    share: float = probability(0.5)\n"
        "    loose: float = 2.0\n"
        "class Bounded:\n"
        "    Params = BoundedParams\n"
        "    def __init__(self, setup):\n"
        "        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)\n"
        "    def step(self, sense, inbox):\n"
        "        return Output(self.walk.step(sense.proximity), None,\n"
        "                      Telemetry(0, ROLE_IDLE, 0, None, None))\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "bounded_strategy:Bounded"
    ok = build({"strategy": {"name": name, name: {"k": 1, "share": 1, "loose": -3}},
                "robots": 10}, "p.toml")
    assert ok.strategy_params[name] == {"k": 1, "share": 1.0, "loose": -3.0}
    for key, value, text in (("k", 0, "must be >= 1"), ("share", 1.5, "must be in [0, 1]"),
                             ("k", 2.5, "expected an integer")):
        with pytest.raises(ConfigError) as err:
            build({"strategy": {"name": name, name: {key: value}}, "robots": 10}, "p.toml")
        assert f"'strategy.{name}.{key}' in p.toml" in str(err.value) and text in str(err.value)


def test_the_metadata_key_is_the_constraints():
    f = next(f for f in dataclasses.fields(Config) if f.name == "black")
    assert f.metadata[KEY] == Constraint("float", low=0.0, high=1.0)
