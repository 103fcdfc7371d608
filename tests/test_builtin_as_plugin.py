"""Built-ins are plugins (issue 29, item 2): a verbatim copy of each built-in
controller module, copied at test time from agent/controllers/ into a
directory of its own and registered as a plugin under another name
(``copied_<name>:<Class>``, module:Class), is the built-in in every respect
the project reads: the pinned reference trace hash, the detectors and every
result key, the sweep rows the report reads, and the Rerun entities and
their data. It can only be so if nothing outside the class treats a built-in
by its name (core/ is checked for that: tests/test_architecture_strategy_names.py).

The trace hash covers the tick, the poses and every robot's telemetry, not
the strategy's name (orchestrator/observing/trace.py), so the copy's hash is
compared with the built-in's pin as it is. What does differ by name and is
left out of the comparisons: the result's ``strategy`` and the config's
``strategy`` (the copy's ``module:Class``), a sweep row's ``key`` and
``point.strategy``, wall and CPU times, and the Rerun recording's id and its
``/run`` text (both name the strategy).
"""
from __future__ import annotations

import dataclasses
import importlib.util
import re
import shutil
import sys

import pytest

from subcdm.core import strategies
from subcdm.core.config import check, to_dict
from subcdm.orchestrator.experiments.sweep_task import run_task
from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of, holds_s
from subcdm.orchestrator.reports import rows as R
from subcdm.orchestrator.running.inprocess import InProcessEngine

from conftest import cfg_for
from test_recording import ARENA, PER_STRATEGY, PLOTS, read_chunks, record, rerun_cli
from test_reference_traces import REFERENCE, reference_config

VOLATILE = {"wall_time_s", "real_time_factor", "host", "cpu_time_s"}
FAST_CASES = {"swarm/baseline", "leader/baseline", "distributed/baseline"}


@pytest.fixture(scope="module")
def copies(tmp_path_factory):
    """built-in name -> the module:Class of its verbatim copy (on sys.path)."""
    where = tmp_path_factory.mktemp("copied_builtins")
    refs = {}
    for name, ref in strategies.BUILTIN_REFS.items():
        module, _, cls = ref.partition(":")
        source = importlib.util.find_spec(module).origin
        target = where / f"copied_{name}.py"
        shutil.copyfile(source, target)
        assert target.read_bytes() == open(source, "rb").read()      # verbatim
        refs[name] = f"copied_{name}:{cls}"
    sys.path.insert(0, str(where))
    try:
        for name, ref in refs.items():
            copy, builtin = strategies.resolve(ref), strategies.resolve(name)
            # another class, in another module, and not a built-in
            assert copy.cls is not builtin.cls and copy.cls.__module__ == f"copied_{name}"
            assert not strategies._is_builtin(copy.cls) and strategies._is_builtin(builtin.cls)
            assert strategies.plugin_code(ref) is not None and strategies.plugin_code(name) is None
        yield refs
    finally:
        sys.path.remove(str(where))
        for ref in refs.values():
            strategies.forget(ref)


def as_copy(cfg, ref):
    """The same run with the copy as its strategy (checked, as any config)."""
    return check(dataclasses.replace(cfg, strategy=ref))


def same_result(copy: dict, builtin: dict, ref: str, name: str):
    """Every key of the results equal but the name and the wall clock."""
    assert copy["strategy"] == ref and builtin["strategy"] == name
    keys = (set(copy) | set(builtin)) - VOLATILE - {"strategy", "config"}
    diff = {k: (copy.get(k), builtin.get(k)) for k in sorted(keys) if copy.get(k) != builtin.get(k)}
    assert not diff, f"{ref} differs from {name}: {diff}"
    assert dict(copy["config"], strategy=name) == builtin["config"]


@pytest.mark.parametrize("case", [c if c in FAST_CASES else pytest.param(c, marks=pytest.mark.slow)
                                  for c in sorted(REFERENCE)])
def test_a_copy_gives_the_builtins_pinned_trace_and_detectors(case, copies):
    name = case.split("/")[0]
    ref = copies[name]
    cfg = reference_config(case)
    copy = InProcessEngine(as_copy(cfg, ref)).run()
    assert (copy["ticks"], copy["trace_sha256"]) == REFERENCE[case]
    # the detectors, the events and the strategy's own summary keys
    # (final_s, leader_changes, s_distribution) are the built-in's
    same_result(copy, InProcessEngine(cfg).run(), ref, name)


def test_a_copy_reads_the_builtins_config_section(copies):
    """Its Params come from the built-in's section ([leader], [distributed]),
    profile values (reference-code) and --set keys included."""
    cfg = cfg_for("leader", profile="reference-code", leader={"election": "start", "k": 3})
    own = strategies.run_params(as_copy(cfg, copies["leader"]))
    assert type(own).__module__ == "copied_leader"
    assert (own.election, own.k, own.n_op, own.leader_hop) == ("start", 3, 11, 1)
    cfg = cfg_for("distributed", distributed={"alpha_update": "per-observation"})
    own = strategies.run_params(as_copy(cfg, copies["distributed"]))
    assert own.alpha_update == "per-observation" and type(own).__module__ == "copied_distributed"
    assert strategies.run_params(as_copy(cfg_for("swarm"), copies["swarm"])) is None


def sweep_row(strategy: str, point: dict) -> dict:
    """One sweep run's row, as subcdm sweep stores it (sweep_runner.run_task)."""
    point = dict(point, strategy=strategy)
    task = {"key": f"k-{strategy}", "rep": 1, "root_seed": 5, "seed": 5, "point": point,
            "axes": {"strategy": strategy}, "engine": "in-process", "coverage": None}
    row = run_task(task)
    assert row["status"] == "complete", row.get("error")
    return row


@pytest.mark.parametrize("point", [{}, {"fixed_s": 2}], ids=["adaptive", "fixed_s=2"])
def test_a_copy_gives_the_same_report_rows(copies, point):
    point = dict(point, robots=20, max_time=30.0, black=0.44)
    for name, ref in copies.items():
        builtin, copy = sweep_row(name, point), sweep_row(ref, point)
        assert copy["point"]["strategy"] == ref
        for row in (builtin, copy):
            row.pop("key"), row.pop("axes"), row["point"].pop("strategy")
        same_result(copy, builtin, ref, name)
        # what the report reads of a row (orchestrator/reports/rows.py)
        want = point.get("fixed_s", 0)      # swarm: the point's setting, as before
        assert fixed_s_of(copy) == fixed_s_of(builtin) == copy["fixed_s"] == want, name
        for of in (R.scenario_of, R.profile_of, R.method_of, R.ends_at_decision,
                   R.decision_time, R.own_params_of):
            assert of(copy) == of(builtin), (name, of.__name__)
        assert R.ratio_rows([copy]) == ([copy] if not want else [])
        assert R.ratio_rows([builtin]) == ([builtin] if not want else [])
        assert R.accuracy([copy]) == R.accuracy([builtin])
        # the fixed-s figure takes a strategy's runs by its fixed_s hook, not its name
        assert holds_s(ref) == holds_s(name) == (name != "swarm")


BLUEPRINT = re.compile(r"^/(view|container)/[0-9a-f-]{36}")


def entities_of(rrd) -> set:
    """The entity paths `rerun rrd print` lists; the blueprint's views and
    containers (ids drawn afresh for every recording) as how many there are."""
    printed = rerun_cli("rrd", "print", str(rrd)).stdout
    paths = set(re.findall(r" - (/\S+) - ", printed))
    views = {m.group(0) for p in paths for m in [BLUEPRINT.match(p)] if m}
    return {p for p in paths if not BLUEPRINT.match(p)} | {f"<{len(views)} views, containers>"}


def content(entity):
    """An entity's chunks without their row ids and log times (drawn afresh)."""
    if entity is None:
        return None
    keep = lambda k: not k.startswith("rerun.controls") and k != "log_time"
    return dict(entity, data=[{k: v for k, v in d.items() if keep(k)} for d in entity["data"]])


def test_a_copy_draws_the_same_rerun_entities(copies, tmp_path):
    for name, ref in copies.items():
        extra = ({"distributed": {"alpha_update": "per-tick", "alpha_hold_s": 0.0}}
                 if name == "distributed" else {})     # so that s_i rises within 30 s
        cfg = cfg_for(name, max_time=30.0, **extra)
        record(cfg, tmp_path / f"{name}.rrd")
        record(as_copy(cfg, ref), tmp_path / f"copy-{name}.rrd")
        builtin, copy = entities_of(tmp_path / f"{name}.rrd"), entities_of(tmp_path / f"copy-{name}.rrd")
        # (30 s of the whole swarm decides nothing: no event to log)
        events = set() if name == "swarm" else {"/events"}
        assert builtin >= ARENA | PLOTS | PER_STRATEGY[name] | events, name
        assert copy == builtin, (name, copy ^ builtin)
        # and the same data in each of them (but /run, whose text names the strategy)
        _, a = read_chunks(tmp_path / f"{name}.rrd")
        _, b = read_chunks(tmp_path / f"copy-{name}.rrd")
        for entity in sorted(builtin - {"/run"}):
            if entity.startswith("/") and not entity.startswith("/<"):
                assert content(a.get(entity)) == content(b.get(entity)), (name, entity)


def test_the_comparisons_see_a_difference(copies, tmp_path):
    """Negative control: a copy whose hooks differ (leader whose
    has_initial_leader says no, and without its Rerun layer) gives another
    trace and result and other entities, and the checks above say so."""
    where = tmp_path / "altered"
    where.mkdir()
    source = open(importlib.util.find_spec("subcdm.agent.controllers.leader").origin).read()
    altered = source.replace('        return p.election != "start"', "        return False").replace(
        '    RERUN_LAYERS = ("leader-s",)', "    RERUN_LAYERS = ()")
    assert altered.count("return False") == source.count("return False") + 1
    assert altered != source
    (where / "altered_leader.py").write_text(altered)
    sys.path.insert(0, str(where))
    ref = "altered_leader:LeaderController"
    try:
        cfg = cfg_for("leader", max_time=30.0)
        with pytest.raises(AssertionError, match="trace_sha256"):
            same_result(InProcessEngine(as_copy(cfg, ref)).run(), InProcessEngine(cfg).run(),
                        ref, "leader")
        record(as_copy(cfg, ref), tmp_path / "altered.rrd")
        record(cfg, tmp_path / "leader.rrd")
        missing = entities_of(tmp_path / "leader.rrd") - entities_of(tmp_path / "altered.rrd")
        assert "/plots/s" in missing, missing
    finally:
        sys.path.remove(str(where))
        strategies.forget(ref)


@pytest.mark.slow
def test_a_copy_runs_in_the_emulator(copies, tmp_path):
    """Robot processes import the copy (its directory goes on their
    PYTHONPATH) and give the in-process built-in's trace, in lock-step."""
    from subcdm.orchestrator.running.emulator import Emulator
    cfg = cfg_for("leader", robots=6, max_time=10.0)
    builtin = InProcessEngine(cfg).run()
    result = Emulator(as_copy(cfg, copies["leader"]), log_dir=str(tmp_path)).run()
    assert result["status"] == "complete", result.get("error")
    assert (result["ticks"], result["trace_sha256"]) == (builtin["ticks"], builtin["trace_sha256"])
    assert result["final_s"] == builtin["final_s"]
    assert result["leader_changes"] == builtin["leader_changes"]
