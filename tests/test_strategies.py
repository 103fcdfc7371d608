"""Strategies as plugins (issue 19): the built-ins found through the entry
points, a plugin given as module:Class (the example package, not installed)
giving the same trace in both engines, and broken plugins refused with an
error naming them before any process starts."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tomllib

import pytest

from subcdm.core import strategies
from subcdm.core.config import ConfigError, build, load
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.inprocess import InProcessEngine

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "subcdm-random-subset")
PLUGIN = "subcdm_random_subset:RandomSubset"


@pytest.fixture
def example_on_path(monkeypatch):
    monkeypatch.syspath_prepend(EXAMPLE)


def test_the_built_ins_are_entry_points_of_this_project():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        declared = tomllib.load(fh)["project"]["entry-points"][strategies.GROUP]
    assert declared == strategies.BUILTIN_REFS
    found = strategies.registered()
    for name in strategies.BUILTIN:
        assert found[name].value == declared[name]      # installed: read from the metadata
        assert strategies.resolve(name).cls.__name__ == declared[name].split(":")[1]
    assert strategies.names()[:3] == strategies.BUILTIN


def test_a_plugin_by_module_and_class_with_its_own_section(example_on_path, tmp_path):
    path = tmp_path / "run.toml"
    path.write_text(textwrap.dedent(f"""\
        robots = 20
        [strategy]
        name = "{PLUGIN}"
        [strategy."{PLUGIN}"]
        p_member = 0.5
        """))
    cfg = load(str(path))
    assert cfg.strategy == PLUGIN and cfg.strategy_params == {PLUGIN: {"p_member": 0.5}}
    path.write_text(f'[strategy."{PLUGIN}"]\np_membr = 0.5\n')
    with pytest.raises(ConfigError) as err:
        load(str(path))
    assert f"strategy.{PLUGIN}.p_membr" in str(err.value) and str(path) in str(err.value)
    assert "p_member" in str(err.value)                 # the known keys
    with pytest.raises(ConfigError, match=r"p_member must be in \[0, 1\]"):
        build({"strategy": {PLUGIN: {"p_member": 1.5}}})
    with pytest.raises(ConfigError, match="expected a finite number"):
        build({"strategy": {PLUGIN: {"p_member": "half"}}})


def test_the_plugin_gives_the_same_trace_in_both_engines(example_on_path, tmp_path):
    """Lock-step parity of a plugin the emulator's processes import from the
    path this process found it on (10 robot processes, 20 s)."""
    cfg = build({"strategy": {"name": PLUGIN, PLUGIN: {"p_member": 0.6}}, "robots": 10,
                 "seed": 5, "black": 0.44, "max_time": 20.0, "decision": {"hold_s": 1000.0}})
    assert cfg.strategy == PLUGIN
    reference = InProcessEngine(cfg).run()
    assert reference["ticks"] == 200 and 0 < reference["dm_robots_steady"] < 10
    result = Emulator(cfg, log_dir=str(tmp_path)).run()
    assert result["status"] == "complete", result.get("error")
    assert result["trace_sha256"] == reference["trace_sha256"]
    assert result["dm_robots_per_s"] == reference["dm_robots_per_s"]
    assert result["lost_robots"] == [] and result["dropped_messages"]["agents"] == 0


BROKEN = {
    "import error": ("import nonexistent_dependency_xyz\n", "cannot import module",
                     "ModuleNotFoundError"),
    "wrong step signature": ("class Broken:\n    def __init__(self, setup): pass\n"
                             "    def step(self, sense): pass\n",
                             "step must take (sense, inbox)", "has (self, sense)"),
    "bad telemetry": ("from subcdm.strategy import Output, Telemetry\n"
                      "class Broken:\n    def __init__(self, setup): pass\n"
                      "    def step(self, sense, inbox):\n"
                      "        return Output((0.0, 0.0), None, Telemetry(2, 1, 0, None, None))\n",
                      "tel must be [opinion 0/1", "telemetry (2, 1, 0, None, None)"),
    "bad broadcast": ("from subcdm.strategy import Output, Telemetry\n"
                      "class Broken:\n    def __init__(self, setup): pass\n"
                      "    def step(self, sense, inbox):\n"
                      "        return Output((0.0, 0.0), {'o': 1, 'zz': 3},\n"
                      "                      Telemetry(1, 1, 0, None, None))\n",
                      "outside the contract", "'zz' is not in BROADCAST_FIELDS"),
    "own key of the wrong shape": ("from subcdm.strategy import Output, Telemetry\n"
                                   "class Broken:\n"
                                   "    BROADCAST_FIELDS = {'hd': ('heading, degrees', "
                                   "lambda v: type(v) is int and 0 <= v < 360)}\n"
                                   "    def __init__(self, setup): pass\n"
                                   "    def step(self, sense, inbox):\n"
                                   "        return Output((0.0, 0.0), {'hd': 400},\n"
                                   "                      Telemetry(1, 1, 0, None, None))\n",
                                   "outside the contract", "'hd' = 400 is not heading, degrees"),
    "own key redefining a built-in": ("class Broken:\n"
                                      "    BROADCAST_FIELDS = {'o': ('my opinion', bool)}\n"
                                      "    def __init__(self, setup): pass\n"
                                      "    def step(self, sense, inbox): pass\n",
                                      "BROADCAST_FIELDS", "'o' is a built-in key"),
}

HEADING = """\
from subcdm.strategy import Output, RandomWalk, Telemetry, ROLE_IDLE

class Heading:
    \"\"\"Broadcasts a key of its own ('hd', a count of ticks) and keeps the
    largest one it hears (its opinion: 1 once it heard one): a
    plugin-declared key end to end.\"\"\"
    BROADCAST_FIELDS = {"hd": ("an integer >= 0", lambda v: type(v) is int and v >= 0)}

    def __init__(self, setup):
        self.id, self.seen = setup.robot_id, 0
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)

    def step(self, sense, inbox):
        for _sender, _rng, _bearing, payload in inbox:
            self.seen = max(self.seen, payload.get("hd", 0))
        return Output(self.walk.step(sense.proximity), {"hd": sense.tick + self.id},
                      Telemetry(1 if self.seen else 0, ROLE_IDLE, 0, None, None))
"""


def test_a_plugin_may_declare_broadcast_keys_of_its_own(tmp_path, monkeypatch):
    """Its own keys pass the check and reach its neighbours, in both engines."""
    (tmp_path / "heading_plugin.py").write_text(HEADING)
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "heading_plugin:Heading"
    assert "hd" in strategies.resolve(name).shapes
    assert strategies.resolve(name).broadcast_problems({"hd": -1}) == [
        "'hd' = -1 is not an integer >= 0"]
    assert "hd" not in strategies.resolve("leader").shapes     # the built-ins' table is untouched
    cfg = build({"strategy": name, "robots": 10, "seed": 3, "max_time": 10.0,
                 "arena": {"size": 2.0}, "decision": {"hold_s": 1000.0}})
    reference = InProcessEngine(cfg).run()
    assert reference["ticks"] == 100
    heard = reference["white_share_all_per_s"]
    assert heard[0] < 1 and heard[-1] > 0, heard       # the key went from robot to robot
    result = Emulator(cfg, log_dir=str(tmp_path / "logs")).run()
    assert result["status"] == "complete", result.get("error")
    assert result["trace_sha256"] == reference["trace_sha256"]


@pytest.mark.parametrize("case", list(BROKEN))
def test_a_broken_plugin_is_refused_naming_it_before_any_process(case, tmp_path,
                                                                 monkeypatch, capsys):
    source, what, detail = BROKEN[case]
    module = "broken_" + case.replace(" ", "_")
    (tmp_path / f"{module}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    name = f"{module}:Broken"
    with pytest.raises(ConfigError) as err:
        build({"strategy": name, "robots": 10})
    msg = str(err.value)
    assert name in msg and what in msg and detail in msg, msg
    # the command line: exit 2, the same error, and no child process started
    # (every process of a run is started with subprocess.Popen or the
    # zygote's fork, which itself is a Popen)
    started = []
    real = subprocess.Popen.__init__

    def spy(self, *a, **k):
        started.append(a[0] if a else k.get("args"))
        real(self, *a, **k)
    monkeypatch.setattr(subprocess.Popen, "__init__", spy)
    from subcdm.orchestrator.cli import main
    code = main(["run", "--strategy", name, "--robots", "10", "--out", str(tmp_path / "r"),
                 "--no-rrd", "--quiet"])
    err_text = capsys.readouterr().err
    assert code == 2 and name in err_text and what in err_text
    assert started == [] and not (tmp_path / "r").exists()


def test_an_unknown_name_lists_the_strategies():
    with pytest.raises(ConfigError) as err:
        build({"strategy": "voting"})
    assert "voting" in str(err.value)
    assert all(name in str(err.value) for name in ("swarm", "leader", "distributed"))


@pytest.mark.parametrize("strategy", list(strategies.BUILTIN) + [PLUGIN])
def test_dmmd_runs_under_every_strategy(strategy, example_on_path):
    """dmvd.method = "dmmd": the same bouts, the majority rule at their end;
    the default (dmvd) is the trace of before (tests/test_reference_traces.py)."""
    runs = {m: InProcessEngine(build({"strategy": strategy, "robots": 20, "seed": 5,
                                      "max_time": 90.0, "arena": {"size": 3.0}, "dmvd": {"method": m},
                                      "decision": {"hold_s": 1000.0}})).run()
            for m in ("dmvd", "dmmd")}
    assert runs["dmmd"]["config"]["controller"]["dmvd"]["method"] == "dmmd"
    assert runs["dmmd"]["trace_sha256"] != runs["dmvd"]["trace_sha256"]


def test_a_sweep_over_a_plugins_parameter(example_on_path, tmp_path):
    import subcdm
    s = subcdm.sweep(strategy=PLUGIN, black=0.44, robots=20, max_time=20, jobs=1,
                     out=str(tmp_path / "s.jsonl"),
                     **{f"strategy.{PLUGIN}.p_member": [0.2, 0.8]})
    assert len(s) == 2 and s.failed == []
    by_p = {r["config"]["strategy_params"][PLUGIN]["p_member"]: r["dm_robots_steady"]
            for r in s.rows}
    assert set(by_p) == {0.2, 0.8} and by_p[0.2] < by_p[0.8]


def test_the_built_ins_resolve_without_installed_entry_points(monkeypatch):
    """A source checkout run without `pip install` (no entry points): the
    three built-in names still mean their classes."""
    monkeypatch.setattr(strategies, "_entry_points", {})
    monkeypatch.setattr(strategies, "_resolved", {})
    for name, ref in strategies.BUILTIN_REFS.items():
        assert strategies.resolve(name).cls.__name__ == ref.split(":")[1]
    with pytest.raises(strategies.StrategyError, match="unknown strategy 'random-subset'"):
        strategies.resolve("random-subset")


BEACON = """\
from dataclasses import dataclass
from subcdm.strategy import Output, RandomWalk, Telemetry, ROLE_IDLE, ROLE_LEADER

@dataclass(frozen=True)
class BeaconParams:
    lead: bool = True
    level: int = 1
    top: int = 5

class Beacon:
    \"\"\"A user's leader-based variant (not a copy of a built-in): its own
    [strategy.<name>] section, an initial leader, leader changes counted, its
    own summary key and fixed s, and the leader's s drawn, all by the hooks.\"\"\"
    Params = BeaconParams
    TRACKS_LEADERS = True
    RERUN_LAYERS = ("leader-s",)

    @staticmethod
    def config_problem(p):
        return ("level", f"{p.level} is more than top = {p.top}") if p.level > p.top else None

    @staticmethod
    def has_initial_leader(p):
        return p.lead

    @staticmethod
    def summary(p, last, leader_changes):
        return {"final_s": p.level, "leaders": sum(t.role == ROLE_LEADER for t in last),
                "leader_changes": leader_changes}

    @staticmethod
    def fixed_s(p):
        return p.level

    def __init__(self, setup):
        self.leads = setup.robot_id == setup.leader_id
        self.level = setup.strategy_params.level
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)

    def step(self, sense, inbox):
        role = ROLE_LEADER if self.leads else ROLE_IDLE
        return Output(self.walk.step(sense.proximity), None,
                      Telemetry(0, role, self.level, None, None))
"""


def test_a_plugin_has_every_hook_a_builtin_has(tmp_path, monkeypatch):
    """Issue 29: what a built-in owns, a plugin owns the same way: its own
    section and rule, an initial leader (the config's leader_id or the
    seed's), the leader-change count, summary keys, fixed s, Rerun layer."""
    from subcdm.core.run_plan import leader_of
    from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of
    (tmp_path / "beacon_plugin.py").write_text(BEACON)
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "beacon_plugin:Beacon"
    base = {"strategy": {"name": name}, "robots": 10, "seed": 3, "max_time": 5.0}
    cfg = build(base)
    assert leader_of(cfg) == leader_of(build(dict(base, strategy={"name": "leader"})))
    assert leader_of(build(dict(base, leader_id=4))) == 4
    off = build(dict(base, strategy={"name": name, name: {"lead": False}}))
    assert leader_of(off) is None                   # its hook says no
    result = InProcessEngine(build(dict(base, leader_id=4,
                                        strategy={"name": name, name: {"level": 3}}))).run()
    assert (result["final_s"], result["leaders"], result["leader_changes"]) == (3, 1, 0)
    assert fixed_s_of(result) == 3
    with pytest.raises(ConfigError, match=r"'strategy.beacon_plugin:Beacon.level'.*more than top"):
        build(dict(base, strategy={"name": name, name: {"level": 6}}))
    # a strategy without the hooks: no leader, no leader count, final_s None
    plain = InProcessEngine(build(dict(base, strategy="swarm"))).run()
    assert plain["final_s"] is None and "leader_changes" not in plain
