"""Scenarios change what they should and nothing else; faults are real and
deterministic; leader election replaces a silent leader; fixed-s holds s."""
from __future__ import annotations

import numpy as np
import pytest

from subcdm.core.params import ROLE_DOWN, ROLE_LEADER
from subcdm.core.config import build, load, to_dict
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.inprocess import InProcessEngine
from subcdm.orchestrator.experiments.scenarios import apply_scenario, builtin
from subcdm.orchestrator.experiments.sweep_spec import flatten as flat
from subcdm.core.faults import down_fraction, fault_schedule
from subcdm.orchestrator.running.fault_injection import RESUME_EARLY_TICKS


ELECTION = "controller.leader.election"   # every robustness scenario elects a lost leader
EXPECTED_CHANGES = {
    "baseline": set(),
    "noise-5": {"noise.ground", ELECTION}, "noise-10": {"noise.ground", ELECTION},
    "noise-20": {"noise.ground", ELECTION}, "noise-30": {"noise.ground", ELECTION},
    "noise-40": {"noise.ground", ELECTION},
    "comm-drop-50": {"comm.drop", ELECTION}, "comm-period-10": {"comm.period", ELECTION},
    "comm-reduced": {"comm.drop", "comm.period", ELECTION},
    "faulty-robots": {"faults.malfunction_up_mean_s", "faults.malfunction_down_mean_s",
                      ELECTION},
    "crash": {"faults.crash_robots", "faults.respawn_after_s", ELECTION},
    "leader-loss": {"strategy", "faults.leader_down_at_s", ELECTION},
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


@pytest.mark.parametrize("path", ["python", "compiled"])
def test_frozen_robot_neither_moves_nor_communicates(path, monkeypatch):
    """On both paths of the in-process engine (issue 27): the Python one's
    range gate sees the outboxes, the compiled one's radio says who sent."""
    if path == "python":
        monkeypatch.setenv("SUBCDM_PURE_PYTHON", "1")
    else:
        monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    cfg = build({"faults": {"malfunction_prob": 0.5, "malfunction_window_s": 10.0,
                            "malfunction_min_s": 5.0, "malfunction_max_s": 10.0}},
                base=load(None, {"strategy": "swarm", "robots": 30, "seed": 4, "max_time": 40.0,
                                 "decision": {"hold_s": 1000.0}}))
    eng = InProcessEngine(cfg)
    if path == "compiled" and eng.native is None:
        pytest.skip("the compiled tick is not built here")
    down = eng.schedule["down"]
    assert down, "the schedule must hit someone at p = 0.5"
    poses, sent, roles = [], [], []
    eng.observers.append(lambda tick, p, tel, mon: poses.append(p.copy()))
    if eng.native is None:
        send = eng.gate.send

        def recording_send(tick, at, outboxes, *rest):      # who broadcast at each tick
            sent.append({rid for rid, b in outboxes.items() if b is not None})
            return send(tick, at, outboxes, *rest)
        eng.gate.send = recording_send
    while eng.tick < cfg.max_ticks:
        eng.step()
        if eng.native is not None:
            sent.append(eng.native.sent())
        roles.append([t.role for t in eng.monitor.last])
    assert sum(map(len, sent)) > 100          # the control: robots that are up do broadcast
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


def faulty(seed, robots=100, max_time=1500.0, strategy="leader", **extra):
    return apply_scenario(load(None, {"strategy": strategy, "robots": robots, "seed": seed,
                                      "max_time": max_time, **extra}), "faulty-robots")


def window_fraction(schedule, robots, a0, b0):
    down = sum(max(0, min(b, b0) - max(a, a0)) for ivs in schedule["down"].values()
               for a, b in ivs)
    return down / (robots * (b0 - a0))


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_faulty_robots_schedule_is_stationary_ten_percent_in_brief_spells(seed):
    """Issue 9: ~10 % of robot-time down over 100 robots x 1500 s, within +-2
    points (the sd over seeds is ~0.3 points), in brief spells, every robot
    (the leader too) hit, and as much at the end of the run as at its start."""
    cfg = faulty(seed)
    ticks = cfg.max_ticks
    schedule = fault_schedule(cfg, leader_id=17)
    assert abs(down_fraction(schedule, 100, ticks) - 0.10) <= 0.02
    spells = [(b - a) / cfg.tick_rate for ivs in schedule["down"].values() for a, b in ivs]
    assert len(spells) > 1000                      # ~15 spells per robot
    assert 8.0 <= sum(spells) / len(spells) <= 12.0   # Exp(10 s) on average
    assert len(schedule["down"]) == 100 and 17 in schedule["down"]
    # stationary: the first and the last 150 s (sd ~1 point each) as the whole
    for a0 in (0, ticks - 1500):
        assert abs(window_fraction(schedule, 100, a0, a0 + 1500) - 0.10) <= 0.04
    for ivs in schedule["down"].values():          # sorted, apart, inside the run
        assert all(a < b for a, b in ivs)
        assert all(b1 < a2 for (_, b1), (a2, _) in zip(ivs, ivs[1:]))
        assert ivs[0][0] >= 0 and ivs[-1][0] < ticks


@pytest.mark.slow          # 30 robots, 300 s
def test_faulty_robots_result_reports_the_measured_down_share():
    cfg = faulty(6, robots=30, max_time=300.0, strategy="leader")
    eng = InProcessEngine(cfg)
    leader = next(c.id for c in eng.controllers if c.is_leader)
    assert leader in eng.schedule["down"]          # the leader is not spared
    result = eng.run()
    ticks = result["ticks"]
    expected = down_fraction(eng.schedule, 30, ticks)
    assert result["robot_time_down_fraction"] == pytest.approx(expected, abs=1e-5)
    assert result["robots_down_mean"] == pytest.approx(30 * expected, abs=1e-4)
    assert 0.03 < result["robot_time_down_fraction"] < 0.2
    assert max(result["robots_down_per_s"]) >= 1


def test_intermittent_faults_need_an_up_time():
    with pytest.raises(ValueError, match="malfunction_up_mean_s"):
        build({"faults": {"malfunction_down_mean_s": 10.0}})


@pytest.mark.slow          # 100 robots, 200 s (the election itself: test_controller_leader.py)
@pytest.mark.parametrize("leader_id", [None, 99])
def test_leader_freeze_leads_to_a_new_leader_and_the_higher_one_leads_after(leader_id):
    """leader-loss, 100 robots: the leader is down 100-160 s. The others wait
    out the election timeout, elect the highest id among them, and when the
    old leader is back the higher-valued of the two leads: the seed's leader
    (3) steps down; robot 99, the highest id, takes the lead back."""
    over = {"strategy": "leader", "robots": 100, "seed": 1, "black": 0.34, "max_time": 240.0,
            "decision": {"hold_s": 1000.0}}
    if leader_id is not None:
        over["leader_id"] = leader_id
    cfg = apply_scenario(load(None, over), "leader-loss")
    eng = InProcessEngine(cfg)
    old = next(c.id for c in eng.controllers if c.is_leader)
    assert old == (3 if leader_id is None else 99)
    (a, b), = eng.schedule["down"][old]
    leaders_at = {}
    while eng.tick < cfg.max_ticks and not eng.step():
        if eng.tick in (a + 10, a + 150, b - 1, b + 300):
            leaders_at[eng.tick] = [i for i, t in enumerate(eng.monitor.last)
                                    if t.role == ROLE_LEADER]
    assert leaders_at[a + 10] == leaders_at[a + 150] == []   # silent leader, election timeout
    new = leaders_at[b - 1]
    assert len(new) == 1 and new[0] != old               # elected while the old one was down
    assert leaders_at[b + 300] == [max(old, new[0])]     # then the higher-valued one leads


def test_election_from_the_start_gives_one_leader():
    cfg = load(None, {"strategy": "leader", "robots": 100, "seed": 2, "max_time": 60.0,
                      "leader": {"election": "start"}})
    eng = InProcessEngine(cfg)
    assert not any(c.is_leader for c in eng.controllers)
    eng.run()
    leaders = [c.id for c in eng.controllers if c.is_leader]
    assert len(leaders) == 1


@pytest.mark.slow          # 50 robots, statistical
@pytest.mark.parametrize("seed", [1, 2])
def test_no_leader_change_in_a_connected_swarm_under_comm_reduced(seed):
    """50 robots in a 4 m arena (one connected component ~98 % of the time)
    under comm-reduced (half the deliveries lost, broadcasts every 5th tick):
    routes come and go, but the leader's heartbeat reaches everyone within the
    election timeout, so nobody stands and the leader never changes."""
    cfg = apply_scenario(load(None, {"strategy": "leader", "robots": 50, "seed": seed,
                                     "max_time": 400.0, "arena": {"size": 4.0},
                                     "decision": {"hold_s": 1000.0}}), "comm-reduced")
    assert cfg.controller.leader.election == "fixed"
    eng = InProcessEngine(cfg)
    leader = next(c.id for c in eng.controllers if c.is_leader)
    routeless = 0
    while eng.tick < cfg.max_ticks and not eng.step():
        assert [i for i, t in enumerate(eng.monitor.last) if t.role == ROLE_LEADER] == [leader]
        if eng.tick % 10 == 0:
            assert not any(c.candidate is not None for c in eng.controllers)
            routeless += sum(1 for c in eng.controllers if c.hop is None)
    assert eng.tick == cfg.max_ticks
    assert routeless > 50          # robots did lose their routes on the way
    assert all(c.leader_id == leader for c in eng.controllers)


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
    pytest.param({"malfunction_prob": 0.3, "malfunction_window_s": 30.0}, marks=pytest.mark.slow),
    {"crash_robots": 3, "crash_at_s": 5.0, "respawn_after_s": 5.0},
    # intermittent: every robot, ~12 spells each (many SIGSTOP/SIGCONT pairs,
    # spells down to one tick, robots down at tick 0)
    pytest.param({"malfunction_up_mean_s": 2.5, "malfunction_down_mean_s": 1.0},
                 marks=pytest.mark.slow),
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
    assert ("SIGKILL" in texts) if "crash_robots" in faults else ("SIGSTOP" in texts)
    if "malfunction_down_mean_s" in faults:
        ivs = [iv for v in em.schedule["down"].values() for iv in v]
        # a spell's robot is resumed RESUME_EARLY_TICKS before its end, if the run gets there
        ended = sum(1 for a, e in ivs if max(a, e - RESUME_EARLY_TICKS) - 1 < b["ticks"])
        assert len(ivs) > 150 and texts.count("SIGSTOP") == len(ivs)
        assert texts.count("SIGCONT") == ended > 150
        assert b["robot_time_down_fraction"] == a["robot_time_down_fraction"] > 0.1
        assert b["lost_robots"] == [] and b["late_robot_ticks"] == {"world": 0, "gate": 0}
