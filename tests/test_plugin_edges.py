"""Where a plugin meets the built-ins' hooks (issue 29 review): settings that
would be kept and never reach a robot, a variant's own rule, a sweep's
fixed_s, and a plugin distribution claiming a built-in's name. Each case
has its control (the same path on input that must pass)."""
from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from subcdm.core import strategies
from subcdm.core.config import ConfigError, build, layered
from subcdm.orchestrator.experiments.sweep_runner import run_sweep
from subcdm.orchestrator.experiments.sweep_spec import load_spec

LEADER = importlib.util.find_spec("subcdm.agent.controllers.leader").origin


def test_a_section_reading_strategys_own_table_is_refused():
    """[strategy.leader] k = 3 was kept in the config (and the result) while
    the robots read [leader] k = 2: now the one-line error naming the key the
    value belongs to, from a file, the API's strategy_params and a flag."""
    for data in ({"strategy": {"name": "leader", "leader": {"k": 3}}},
                 {"strategy": "leader", "strategy.leader.k": 3}):
        with pytest.raises(ConfigError, match=r"unknown key 'strategy\.leader\.k' in command "
                                              r"line: .*\[leader\] section .*'leader\.k'"):
            layered(settings=[(data, "command line")])
    with pytest.raises(ConfigError, match=r"'strategy\.distributed\.alpha_update' in subcdm "
                                          r"settings.*'distributed\.alpha_update'"):
        layered(settings=[({"strategy": "distributed"}, "subcdm settings")],
                strategy_params={"alpha_update": "per-tick"})
    # control: the section's own key reaches the strategy's params
    cfg = layered(settings=[({"strategy": "leader", "leader.k": 3}, "command line")])
    assert strategies.run_params(cfg).k == 3 and cfg.strategy_params == {}


def test_a_variant_of_a_builtin_has_its_own_config_problem(tmp_path, monkeypatch):
    """A variant reading [leader] (CONFIG_SECTION) with a stricter rule: its
    config_problem is checked too, naming the section's key (it was skipped:
    only the section owner's rule ran)."""
    source = open(LEADER).read()
    old = "        if p.fixed_s > p.s_max:\n"
    assert source.count(old) == 1
    (tmp_path / "strict_leader.py").write_text(source.replace(
        old, '        if p.k < 3:\n            return "k", f"{p.k} is less than 3"\n' + old))
    (tmp_path / "same_leader.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    base = {"robots": 10, "max_time": 2.0}
    with pytest.raises(ConfigError, match=r"'leader\.k' in command line: 2 is less than 3"):
        build(dict(base, strategy="strict_leader:LeaderController"))
    assert build(dict(base, strategy="strict_leader:LeaderController", leader={"k": 3}))
    # controls: a verbatim copy passes where the built-in does, and fails
    # (once, by the owner's rule) where it does
    assert build(dict(base, strategy="same_leader:LeaderController"))
    with pytest.raises(ConfigError, match=r"'leader\.fixed_s' in command line: 40 is more"):
        build(dict(base, strategy="same_leader:LeaderController", leader={"fixed_s": 40}))
    for ref in ("strict_leader:LeaderController", "same_leader:LeaderController"):
        strategies.forget(ref)


FIXED = """\
from dataclasses import dataclass
from subcdm.strategy import Output, RandomWalk, Telemetry, ROLE_DM

@dataclass(frozen=True)
class Params:
    fixed_s: int = 0

class Held:
    \"\"\"Holds s at its fixed_s (its own [strategy.<name>] key), and says so.\"\"\"
    Params = Params

    @staticmethod
    def fixed_s(p):
        return p.fixed_s

    def __init__(self, setup):
        self.s = setup.strategy_params.fixed_s or 1
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)

    def step(self, sense, inbox):
        return Output(self.walk.step(sense.proximity), None,
                      Telemetry(0, ROLE_DM, self.s, None, None))

class Hooked(Held):
    \"\"\"A fixed_s hook on Params without the key: it always runs adaptive.\"\"\"
    @dataclass(frozen=True)
    class Params:
        level: int = 0

    @staticmethod
    def fixed_s(p):
        return 0

    def __init__(self, setup):
        self.s = 1
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)
"""


def test_a_sweeps_fixed_s_reaches_a_plugins_own_key_and_its_row_says_what_ran(tmp_path,
                                                                              monkeypatch):
    """sweep --fixed-s 2 set [leader] and [distributed] fixed_s only: a
    plugin with its own fixed_s ran adaptive and its row said fixed_s 2 (the
    point's), so the report put an adaptive run in its fixed-s figure. Real
    in-process runs: the plugin's key is set, and a row's fixed_s is what the
    strategy's hook says of the params it ran with."""
    (tmp_path / "held_plugin.py").write_text(FIXED)
    monkeypatch.syspath_prepend(str(tmp_path))
    held, hooked = "held_plugin:Held", "held_plugin:Hooked"
    out = tmp_path / "s.jsonl"
    spec = load_spec(None, {"strategy": f"{held},{hooked},leader", "fixed_s": "2",
                            "robots": "10", "max_time": "3", "black": "0.44"}, {"reps": 1})
    assert run_sweep(spec, str(out), jobs=1, quiet=True)["done"] == 3
    rows = {r["strategy"]: r for r in map(json.loads, out.read_text().splitlines())}
    assert rows[held]["config"]["strategy_params"] == {held: {"fixed_s": 2}}
    assert rows[held]["fixed_s"] == 2 and rows[held]["final_s"] is None
    assert rows[hooked]["fixed_s"] == 0          # ran adaptive, and its row says so
    assert rows["leader"]["fixed_s"] == 2 == rows["leader"]["final_s"]   # control
    for ref in (held, hooked):
        strategies.forget(ref)


def _dist(where, name: str, entries: str):
    info = where / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{strategies.GROUP}]\n{entries}")


def test_a_plugin_distribution_cannot_take_a_builtins_name(tmp_path, monkeypatch):
    """An installed distribution registering ``leader`` in subcdm.strategies
    replaced the built-in whenever it came after this one on the path (the
    last entry point of a name won); two plugins of one name, likewise. Real
    distributions' metadata on sys.path after site-packages."""
    pkg = tmp_path / "other_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "from subcdm.agent.controllers.swarm import SwarmController\n"
        "class A(SwarmController):\n    pass\n"
        "class B(SwarmController):\n    pass\n")
    _dist(tmp_path, "othera", "leader = other_pkg:A\nshared = other_pkg:A\nsolo = other_pkg:A\n")
    _dist(tmp_path, "otherb", "leader = other_pkg:B\nshared = other_pkg:B\n")
    monkeypatch.setattr(sys, "path", sys.path + [str(tmp_path)])
    monkeypatch.setattr(strategies, "_entry_points", None)
    monkeypatch.setattr(strategies, "_resolved", {})
    monkeypatch.setattr(strategies, "_ambiguous", {}, raising=False)
    try:
        assert strategies.resolve("leader").cls is strategies.builtin_classes()["leader"]
        with pytest.raises(strategies.StrategyError, match=r"'shared' is registered by more "
                                                           r"than one.*othera.*otherb"):
            strategies.resolve("shared")
        # control: a plugin's own name resolves to its class
        assert strategies.resolve("solo").cls.__name__ == "A"
        assert {"solo", "shared"} <= set(strategies.names())
    finally:
        sys.modules.pop("other_pkg", None)


LAYERED = """\
from dataclasses import dataclass
from subcdm.strategy import Output, RandomWalk, Telemetry, ROLE_DM

@dataclass(frozen=True)
class WithMax:
    s_max: int = 5

class Drawn:
    \"\"\"Asks for the s-distribution layer, which needs an int s_max.\"\"\"
    RERUN_LAYERS = ("s-distribution",)

    def __init__(self, setup):
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)

    def step(self, sense, inbox):
        return Output(self.walk.step(sense.proximity), None,
                      Telemetry(0, ROLE_DM, 1, None, None))

class DrawnWithMax(Drawn):
    Params = WithMax
"""


def test_a_layer_a_strategy_cannot_have_is_a_config_error_before_the_run(tmp_path, monkeypatch,
                                                                         capsys):
    """RERUN_LAYERS = ("s-distribution",) without an int s_max in Params was a
    ValueError traceback (exit 1) when the recording opened; now the one-line
    config error (exit 2) and nothing written, like every broken contract."""
    from subcdm.orchestrator.cli import main
    (tmp_path / "drawn_plugin.py").write_text(LAYERED)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    args = ["simulate", "--robots", "10", "--max-time", "2", "--quiet", "--out", str(out)]
    assert main(args + ["--strategy", "drawn_plugin:Drawn"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'s-distribution', which needs an int s_max" in err
    assert not out.exists() or not any(out.iterdir())
    # control: with its s_max the same plugin runs and records
    assert main(args + ["--strategy", "drawn_plugin:DrawnWithMax"]) == 0
    assert any(p.suffix == ".rrd" for p in out.iterdir())
    for ref in ("drawn_plugin:Drawn", "drawn_plugin:DrawnWithMax"):
        strategies.forget(ref)
