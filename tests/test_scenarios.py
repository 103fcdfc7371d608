"""Scenarios change what they should and nothing else; faults are real and
deterministic; leader election replaces a silent leader; fixed-s holds s."""
from __future__ import annotations

import numpy as np
import pytest

from core.params import ROLE_DOWN, ROLE_LEADER
from core.config import build, load, to_dict
from orchestrator.running.emulator import Emulator
from orchestrator.running.inprocess import InProcessEngine
from orchestrator.experiments.scenarios import apply_scenario, builtin


def flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


EXPECTED_CHANGES = {
    "baseline": set(),
    "noise-5": {"noise.ground"}, "noise-10": {"noise.ground"}, "noise-20": {"noise.ground"},
    "comm-drop-50": {"comm.drop"}, "comm-period-10": {"comm.period"},
    "comm-reduced": {"comm.drop", "comm.period"},
    "faulty-robots": {"faults.malfunction_prob"},   # the rest states the defaults
    "crash": {"faults.crash_robots", "faults.respawn_after_s"},
    "leader-loss": {"strategy", "faults.leader_down_at_s"},
}


@pytest.mark.parametrize("name", sorted(builtin()))
def test_each_builtin_scenario_changes_only_its_keys(name):
    base = load(None, {"strategy": "distributed"})
    changed = {k for k, v in flat(to_dict(apply_scenario(base, name))).items()
               if flat(to_dict(base))[k] != v}
    assert changed == EXPECTED_CHANGES[name]


def test_scenario_by_path_and_unknown_name(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text("[comm]\ndrop = 0.25\n")
    assert apply_scenario(load(), str(f)).comm.drop == 0.25
    with pytest.raises(ValueError, match="unknown scenario"):
        apply_scenario(load(), "no-such-scenario")
    f.write_text("[comm]\ndorp = 0.25\n")
    with pytest.raises(ValueError, match="comm.dorp.*mine.toml"):
        apply_scenario(load(), str(f))


def test_frozen_robot_neither_moves_nor_communicates():
    cfg = build({"faults": {"malfunction_prob": 0.5, "malfunction_window_s": 10.0,
                            "malfunction_min_s": 5.0, "malfunction_max_s": 10.0}},
                base=load(None, {"strategy": "swarm", "robots": 30, "seed": 4, "max_time": 40.0,
                                 "decision": {"hold_s": 1000.0}}))
    eng = InProcessEngine(cfg)
    down = eng.schedule["down"]
    assert down, "the schedule must hit someone at p = 0.5"
    poses, sent, roles = [], [], []
    eng.observers.append(lambda tick, p, tel, mon: poses.append(p.copy()))
    while eng.tick < cfg.max_ticks:
        eng.step()
        sent.append({rid for rid, b in eng.gate.pending.items() if b is not None})
        roles.append([t.role for t in eng.monitor.last])
    checked = 0
    for rid, ivs in down.items():
        for a, b in ivs:
            b = min(b, cfg.max_ticks)
            seg = np.array([poses[t][rid] for t in range(a, b)])
            assert np.all(seg == seg[0]), f"robot {rid} moved while down"
            assert all(rid not in sent[t] for t in range(a, b)), f"robot {rid} broadcast while down"
            assert all(roles[t][rid] == ROLE_DOWN for t in range(a, b))
            if b < cfg.max_ticks:
                later = np.array([poses[t][rid] for t in range(b, min(b + 30, cfg.max_ticks))])
                assert np.any(later != seg[0]), f"robot {rid} did not resume"
            checked += 1
    assert checked >= 5
    # share of robots hit: about the set probability (binomial, 30 robots)
    assert 5 <= len(down) <= 25


def test_leader_freeze_leads_to_a_new_leader_and_the_old_one_steps_down():
    cfg = apply_scenario(load(None, {"strategy": "leader", "robots": 100, "seed": 1,
                                     "black": 0.34, "max_time": 240.0}), "leader-loss")
    eng = InProcessEngine(cfg)
    old = next(c.id for c in eng.controllers if c.is_leader)
    (a, b), = eng.schedule["down"][old]
    leaders_at = {}
    while eng.tick < cfg.max_ticks and not eng.step():
        if eng.tick in (a + 10, b - 1, b + 300):
            leaders_at[eng.tick] = [i for i, t in enumerate(eng.monitor.last)
                                    if t.role == ROLE_LEADER]
    assert leaders_at[a + 10] == []                      # silent leader, nobody else yet
    new = leaders_at[b - 1]
    assert len(new) == 1 and new[0] != old               # elected while the old one was down
    assert leaders_at[b + 300] == new                    # the returning one stepped down
    assert eng.controllers[new[0]].term > 0


def test_election_from_the_start_gives_one_leader():
    cfg = load(None, {"strategy": "leader", "robots": 100, "seed": 2, "max_time": 60.0,
                      "leader": {"election": "start"}})
    eng = InProcessEngine(cfg)
    assert not any(c.is_leader for c in eng.controllers)
    eng.run()
    leaders = [c.id for c in eng.controllers if c.is_leader]
    assert len(leaders) == 1


@pytest.mark.parametrize("strategy", ["leader", "distributed"])
def test_fixed_s_holds_s_constant(strategy):
    cfg = load(None, {"strategy": strategy, "robots": 50, "seed": 3, "max_time": 120.0,
                      strategy: {"fixed_s": 3}})
    eng = InProcessEngine(cfg)
    seen = set()
    while eng.tick < cfg.max_ticks and not eng.step():
        seen |= {t.s for t in eng.monitor.last if t.role != ROLE_DOWN}
    assert seen == {3}


@pytest.mark.parametrize("faults", [
    {"malfunction_prob": 0.3, "malfunction_window_s": 30.0},
    {"crash_robots": 3, "crash_at_s": 5.0, "respawn_after_s": 5.0},
])
def test_emulator_matches_in_process_engine_under_faults(faults):
    cfg = build({"faults": faults}, base=load(None, {"strategy": "swarm", "robots": 20, "seed": 3,
                                                     "max_time": 45.0, "black": 0.4}))
    a = InProcessEngine(cfg).run()
    em = Emulator(cfg)
    b = em.run()
    assert em.schedule["down"], "the scenario must schedule faults"
    assert b["status"] == "complete", b.get("error")
    assert b["trace_sha256"] == a["trace_sha256"]
    assert max(b["robots_down_per_s"]) > 0
    texts = " ".join(e["text"] for e in b["events"])
    assert ("SIGSTOP" in texts) if "malfunction_prob" in faults else ("SIGKILL" in texts)
