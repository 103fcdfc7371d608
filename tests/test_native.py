"""Issue 27: the compiled tick (world/csrc/, orchestrator/running/native_tick.py)
gives the pure-Python path's runs bit for bit: the same trace hashes, and the
same state in every robot's controller, field by field, random stream included.

Each case runs twice in this process, once with SUBCDM_PURE_PYTHON=1 (the
fallback, the Python code the compiled one must repeat), and compares.
"""
from __future__ import annotations

import dataclasses

import pytest

from subcdm.core.config import build
from subcdm.orchestrator.experiments.scenarios import apply_scenario
from subcdm.orchestrator.running.inprocess import InProcessEngine
from subcdm.world import fast

pytestmark = pytest.mark.skipif(not fast.built(), reason="the compiled module is not built "
                                "(no C compiler at install time): only the Python path exists")


def engine(cfg, monkeypatch, pure: bool) -> InProcessEngine:
    if pure:
        monkeypatch.setenv("SUBCDM_PURE_PYTHON", "1")
    else:
        monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    eng = InProcessEngine(cfg)
    assert (eng.native is None) == pure, "the path asked for is the path taken"
    return eng


def state(obj, seen=None) -> dict:
    """Every field of a controller and of its parts (slots and __dict__), each
    with its type, random streams as their getstate()."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return {"<shared>": type(obj).__name__}
    seen.add(id(obj))
    names = list(getattr(obj, "__dict__", {}))
    for cls in type(obj).__mro__:
        names += [n for n in getattr(cls, "__slots__", ()) if n not in names]
    out = {}
    for name in names:
        value = getattr(obj, name)
        if hasattr(value, "getstate") and hasattr(value, "random"):
            out[name] = value.getstate()
        elif dataclasses.is_dataclass(value) or isinstance(value, (int, float, str, type(None),
                                                                    bool, tuple)):
            # with its type: 1 == 1.0 == True, but the Python path's types must come back
            out[name] = (type(value).__name__, value)
        elif isinstance(value, (dict, list)):
            out[name] = repr(value)
        else:
            out[name] = state(value, seen)
    return out


def compare(cfg, monkeypatch, ticks: int):
    """Step both paths ``ticks`` ticks; the traces and every controller's state agree."""
    runs = []
    for pure in (True, False):
        eng = engine(cfg, monkeypatch, pure)
        for _ in range(ticks):
            if eng.step():
                break
        runs.append((eng.tick, eng.trace.hexdigest(), [state(c) for c in eng.controllers]))
    (t0, h0, s0), (t1, h1, s1) = runs
    assert (t0, h0) == (t1, h1)
    for rid, (a, b) in enumerate(zip(s0, s1)):
        assert a == b, f"robot {rid}'s controller differs after {ticks} ticks"


def swarm_cfg(**over):
    base = {"strategy": "swarm", "robots": 40, "seed": 11, "black": 0.44, "max_time": 200.0,
            "arena": {"size": 4.4}, "decision": {"hold_s": 1000.0}}
    for key, value in over.items():
        if isinstance(value, dict):
            base.setdefault(key, {}).update(value)
        else:
            base[key] = value
    return build(base)


@pytest.mark.parametrize("name, over", [
    ("defaults", {}),
    ("dmmd", {"dmvd": {"method": "dmmd"}}),
    ("two-neighbours", {"dmvd": {"voter_rule": "two-neighbours",
                                  "quality_floor": True}}),
    ("lossy radio", {"comm": {"drop": 0.3, "period": 3, "range": 0.7}}),
    ("noise", {"noise": {"ground": 0.2}}),
])
def test_the_whole_swarm_controllers_are_the_python_ones(name, over, monkeypatch):
    compare(swarm_cfg(**over), monkeypatch, 600)


@pytest.mark.slow   # (the fast tier keeps 8 reference traces with faults on the compiled path)
@pytest.mark.parametrize("scenario", ["faulty-robots", "crash"])
def test_faults_and_respawns_step_the_same(scenario, monkeypatch):
    compare(apply_scenario(swarm_cfg(max_time=400.0), scenario), monkeypatch, 1500)


def test_a_plugin_or_a_subclass_steps_in_python(monkeypatch, tmp_path):
    from subcdm.agent.controllers.swarm import SwarmController
    mod = tmp_path / "sub_swarm.py"
    mod.write_text("from subcdm.agent.controllers.swarm import SwarmController\n"
                   "class Sub(SwarmController):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    eng = InProcessEngine(swarm_cfg(strategy="sub_swarm:Sub"))
    assert eng.native is None and type(eng.controllers[0]) is not SwarmController
    assert InProcessEngine(swarm_cfg()).native is not None     # the control: a built-in does


def test_the_state_comparison_sees_a_controller_left_behind(monkeypatch):
    """The negative control of ``compare``: the compiled tick's controllers
    before their state is put back (as they were at tick 0) differ."""
    cfg = swarm_cfg()
    pure = engine(cfg, monkeypatch, True)
    for _ in range(200):
        pure.step()
    native = engine(cfg, monkeypatch, False)
    for _ in range(200):
        native.step()
    assert native.trace.hexdigest() == pure.trace.hexdigest()
    behind = [state(c) for c in native._controllers]          # not yet synced
    assert behind != [state(c) for c in pure.controllers]
    assert [state(c) for c in native.controllers] == [state(c) for c in pure.controllers]


def test_a_build_older_than_its_sources_is_not_used(tmp_path):
    """An editable install whose C changed after ``pip install -e .`` would
    compute what the sources no longer say: world/fast.py refuses it."""
    import shutil
    from subcdm.world import _native
    copy = tmp_path / "csrc"
    shutil.copytree(fast.HERE_SOURCES, copy)
    assert fast._stale(_native, str(copy)) == ""            # the sources it was built from
    with open(copy / "mt.h", "a") as fh:
        fh.write("/* changed */\n")
    assert "other C sources" in fast._stale(_native, str(copy))


# -- the distributed controllers (world/csrc/distributed.c) --------------------

def distributed_cfg(**over):
    """A dense arena, so members, relays and their tables meet often."""
    return swarm_cfg(**{"strategy": "distributed", **over})


@pytest.mark.parametrize("name, over", [
    ("defaults", {}),
    ("reference-code", {"profile": "reference-code"}),
    ("per-observation", {"distributed": {"alpha_update": "per-observation",
                                         "alpha_hold_s": 0.0}}),
    ("per-observation held", {"distributed": {"alpha_update": "per-observation"}}),
    ("virtual opinion", {"distributed": {"virtual_opinion": True, "alpha_hold_s": 2.0}}),
    ("fixed s", {"distributed": {"fixed_s": 4}}),
    ("fast roles, big steps", {"distributed": {"role_mean_s": 2.0, "p_step": 0.3,
                                               "alpha_step": 0.2, "gamma": 0.2,
                                               "alpha_hold_s": 0.5, "s_max": 4}}),
    ("role every tick", {"distributed": {"role_mean_s": 0.0, "p_step": 0.5}}),
    ("wide relay table", {"distributed": {"relay_slots": 12, "relay_max_age_s": 20.0,
                                          "role_mean_s": 3.0}}),
    ("one slot, no age", {"distributed": {"relay_slots": 1, "relay_max_age_s": 0.0}}),
    ("dmmd", {"dmvd": {"method": "dmmd"}, "distributed": {"role_mean_s": 3.0}}),
    ("two-neighbours", {"dmvd": {"voter_rule": "two-neighbours", "quality_floor": True},
                        "distributed": {"role_mean_s": 3.0}}),
    ("lossy radio", {"comm": {"drop": 0.3, "period": 3, "range": 0.7}}),
    ("noise", {"noise": {"ground": 0.2}}),
])
def test_the_distributed_controllers_are_the_python_ones(name, over, monkeypatch):
    compare(distributed_cfg(**over), monkeypatch, 600)


@pytest.mark.slow   # (the fast tier keeps 8 reference traces with faults on the compiled path)
@pytest.mark.parametrize("scenario", ["faulty-robots", "crash"])
def test_distributed_faults_and_respawns_step_the_same(scenario, monkeypatch):
    compare(apply_scenario(distributed_cfg(max_time=400.0), scenario), monkeypatch, 1500)


def test_a_relay_table_past_the_cap_steps_in_python(monkeypatch):
    DISTRIBUTED_RELAY_CAP = fast.native().DISTRIBUTED_RELAY_CAP
    monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    big = distributed_cfg(distributed={"relay_slots": DISTRIBUTED_RELAY_CAP + 1})
    assert InProcessEngine(big).native is None
    at_cap = distributed_cfg(distributed={"relay_slots": DISTRIBUTED_RELAY_CAP})
    assert InProcessEngine(at_cap).native is not None     # the control: the cap itself is compiled
    # and the refused run is the Python path's, trace for trace
    runs = []
    for pure in ("1", None):
        if pure:
            monkeypatch.setenv("SUBCDM_PURE_PYTHON", pure)
        else:
            monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
        eng = InProcessEngine(big)
        for _ in range(200):
            eng.step()
        runs.append(eng.trace.hexdigest())
    assert runs[0] == runs[1]


def test_a_distributed_subclass_steps_in_python(monkeypatch, tmp_path):
    from subcdm.agent.controllers.distributed import DistributedController
    mod = tmp_path / "sub_distributed.py"
    mod.write_text("from subcdm.agent.controllers.distributed import DistributedController\n"
                   "class Sub(DistributedController):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    eng = InProcessEngine(distributed_cfg(strategy="sub_distributed:Sub"))
    assert eng.native is None and type(eng.controllers[0]) is not DistributedController
    assert InProcessEngine(distributed_cfg()).native is not None


@pytest.mark.slow
@pytest.mark.parametrize("name, over", [
    # s_i rises only after 50 s below the threshold: long enough for it to
    ("reference-code", {"profile": "reference-code"}),
    ("defaults", {}),
    ("per-observation", {"distributed": {"alpha_update": "per-observation",
                                         "alpha_hold_s": 0.0}}),
])
def test_long_distributed_runs_step_the_same(name, over, monkeypatch):
    compare(distributed_cfg(robots=60, max_time=400.0, arena={"size": 5.4}, **over),
            monkeypatch, 4000)


def test_distributed_telemetry_has_the_python_types(monkeypatch):
    """The trace hashes what it is given: the compiled tick's Telemetry must
    carry the Python path's types (int opinion, role and s, float alpha, None)."""
    tels = []
    for pure in (True, False):
        eng = engine(distributed_cfg(), monkeypatch, pure)
        for _ in range(300):
            eng.step()
        tels.append(list(eng.monitor.last))
    for a, b in zip(*tels):
        assert type(a) is type(b) and a == b
        assert [type(x) for x in a] == [type(x) for x in b] == [int, int, int, float, type(None)]


# -- the leader controllers (world/csrc/leader.c) ------------------------------

def leader_cfg(**over):
    return swarm_cfg(**{"strategy": "leader", **over})


# the leader's evaluation within a short run: few opinions, short holds and
# time limits (so s rises, by both reasons, and a final decision is reached)
QUICK = {"n_op": 4, "tau_op_s": 2.0, "s_time_limit_s": 20.0}


@pytest.mark.parametrize("name, over, ticks", [
    ("defaults", {}, 600),
    ("reference-code", {"profile": "reference-code"}, 600),
    ("evaluation", {"leader": QUICK}, 1000),
    ("k = 1", {"leader": {**QUICK, "k": 1}}, 1000),
    ("k = 3, s_max = 2", {"leader": {**QUICK, "k": 3, "s_max": 2}}, 1000),
    ("max_opinions, r_op", {"leader": {**QUICK, "n_op": 2, "max_opinions": 3, "r_op": 0.6}}, 1000),
    ("collect_while_disseminating, leader_hop",
     {"leader": {**QUICK, "collect_while_disseminating": True, "leader_hop": 1}}, 1500),
    ("fixed_s, max_hops, role_mean_s", {"leader": {"fixed_s": 2, "max_hops": 2,
                                                   "role_mean_s": 3.0}}, 600),
    ("election from the start", {"leader": {"election": "start", "election_settle_s": 2.0}}, 800),
    ("fixed election, short timeouts", {"leader": {"election": "fixed", "election_timeout_s": 3.0,
                                                   "hop_timeout_s": 1.0}}, 1000),
    ("lossy radio", {"comm": {"drop": 0.3, "period": 3, "range": 0.7},
                     "leader": {"election": "fixed"}}, 1000),
    ("noise", {"noise": {"ground": 0.2}, "leader": QUICK}, 800),
    ("dmmd", {"dmvd": {"method": "dmmd"}, "leader": QUICK}, 800),
    ("two-neighbours", {"dmvd": {"voter_rule": "two-neighbours", "quality_floor": True},
                        "leader": QUICK}, 800),
])
def test_the_leader_controllers_are_the_python_ones(name, over, ticks, monkeypatch):
    compare(leader_cfg(**over), monkeypatch, ticks)


@pytest.mark.slow   # (the fast tier keeps 8 reference traces with faults on the compiled path)
@pytest.mark.parametrize("scenario, ticks", [("faulty-robots", 1500), ("crash", 1000),
                                             ("leader-loss", 1800), ("comm-reduced", 1500)])
def test_leader_faults_respawns_and_elections_step_the_same(scenario, ticks, monkeypatch):
    compare(apply_scenario(leader_cfg(max_time=400.0), scenario), monkeypatch, ticks)


def test_a_leader_config_the_bank_refuses_steps_in_python(monkeypatch):
    """Integers beyond the C side's range (here max_hops): the Python path,
    and the same run as without the refusal (any max_hops above the hops
    that occur gives the same trace)."""
    monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    huge = InProcessEngine(leader_cfg(leader={"max_hops": 10 ** 12}))
    assert huge.native is None
    assert InProcessEngine(leader_cfg(leader={"max_hops": 10 ** 6})).native is not None
    small = engine(leader_cfg(leader={"max_hops": 10 ** 6}), monkeypatch, False)
    for _ in range(300):
        huge.step()
        small.step()
    assert huge.trace.hexdigest() == small.trace.hexdigest()


def test_a_leader_subclass_steps_in_python(monkeypatch, tmp_path):
    from subcdm.agent.controllers.leader import LeaderController
    (tmp_path / "sub_leader.py").write_text(
        "from subcdm.agent.controllers.leader import LeaderController\n"
        "class Sub(LeaderController):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    eng = InProcessEngine(leader_cfg(strategy="sub_leader:Sub"))
    assert eng.native is None and type(eng.controllers[0]) is not LeaderController
    assert InProcessEngine(leader_cfg()).native is not None


def test_the_leader_state_comparison_sees_a_controller_left_behind(monkeypatch):
    """``compare``'s negative control for the leader bank: before the state is
    put back the controllers differ; an election in C (a LeaderEvaluation
    made by ``store``) comes back too."""
    cfg = leader_cfg(leader={**QUICK, "election": "start", "election_settle_s": 2.0})
    pure = engine(cfg, monkeypatch, True)
    native = engine(cfg, monkeypatch, False)
    for _ in range(400):
        pure.step()
        native.step()
    assert native.trace.hexdigest() == pure.trace.hexdigest()
    assert not any(c.is_leader for c in native._controllers)      # not yet synced
    assert [state(c) for c in native._controllers] != [state(c) for c in pure.controllers]
    assert [state(c) for c in native.controllers] == [state(c) for c in pure.controllers]
    assert any(c.evaluation is not None for c in native.controllers)


def test_the_leader_bank_sends_when_the_python_controllers_do(monkeypatch):
    """Who broadcasts at each tick (a payload of None or {} sends nothing):
    the Python path's outboxes at the range gate, the bank's sent()."""
    cfg = apply_scenario(leader_cfg(leader={"election": "start", "election_settle_s": 2.0},
                                    max_time=400.0), "faulty-robots")
    pure = engine(cfg, monkeypatch, True)
    sent = []
    send = pure.gate.send

    def recording_send(tick, at, outboxes, *rest):
        sent.append({rid for rid, b in outboxes.items() if b is not None})
        return send(tick, at, outboxes, *rest)
    pure.gate.send = recording_send
    native = engine(cfg, monkeypatch, False)
    by_native = []
    for _ in range(600):
        pure.step()
        native.step()
        by_native.append(native.native.sent())
    assert by_native == sent
    assert any(s and len(s) < cfg.robots for s in sent)     # some send, some do not


@pytest.mark.parametrize("strategy, over", [
    ("swarm", {"walk": {"straight_mean_s": 1e300}}),
    ("distributed", {"dmvd": {"explore_mean_s": 1e16}}),
    ("leader", {"leader": {"role_mean_s": 1e16}}),
])
def test_numbers_beyond_what_c_holds_step_in_python(strategy, over, monkeypatch):
    """Durations in ticks are C longs in the banks: a parameter beyond 1e15
    (allowed, never used) would overflow there, so the run steps in Python;
    the control: the same strategy with its defaults is compiled."""
    monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    assert InProcessEngine(swarm_cfg(strategy=strategy, **over)).native is None
    assert InProcessEngine(swarm_cfg(strategy=strategy)).native is not None


@pytest.mark.parametrize("strategy", ["swarm", "leader", "distributed"])
def test_a_zero_hard_turn_fails_the_run_on_both_paths(strategy, monkeypatch):
    """walk.hard_turn_deg = 0 is allowed (non-negative) and the walk divides by
    it: the Python path's ZeroDivisionError fails the run naming the robot;
    C would carry an infinity on (found by the adversarial probe), so such a
    run steps in Python and fails the same way."""
    cfg = swarm_cfg(strategy=strategy, robots=10, max_time=30.0, arena={"size": 3.0},
                    walk={"hard_turn_deg": 0.0})
    results = [engine(cfg, monkeypatch, True).run()]
    monkeypatch.delenv("SUBCDM_PURE_PYTHON")
    compiled_path = InProcessEngine(cfg)
    assert compiled_path.native is None                 # refused: it steps in Python
    assert InProcessEngine(swarm_cfg(strategy=strategy)).native is not None   # the control
    results.append(compiled_path.run())
    assert results[0]["status"] == results[1]["status"] == "failed"
    assert "ZeroDivisionError" in results[0]["error"]
    assert results[0]["error"] == results[1]["error"]
    assert results[0]["trace_sha256"] == results[1]["trace_sha256"]


def test_a_radio_period_beyond_a_c_long_steps_in_python(monkeypatch):
    """comm.period may be any integer >= 1: one the C cannot hold steps in
    Python, with the trace of a period that never sends either (the probe
    found it raising instead)."""
    monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    huge = InProcessEngine(swarm_cfg(robots=10, max_time=20.0, comm={"period": 2 ** 63}))
    assert huge.native is None
    long_one = InProcessEngine(swarm_cfg(robots=10, max_time=20.0, comm={"period": 10 ** 9}))
    assert long_one.native is not None
    assert huge.run()["trace_sha256"] == long_one.run()["trace_sha256"]


def test_a_swarm_that_never_meets_steps_the_same(monkeypatch):
    """No neighbour pair in any tick (the radio's buffers never filled: the
    probe's UBSan report of a memcpy from NULL)."""
    compare(swarm_cfg(robots=3, arena={"size": 3.0}, comm={"range": 0.17}, max_time=10.0),
            monkeypatch, 100)
