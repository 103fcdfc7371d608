"""Decision detectors and run metrics (orchestrator/observing/detectors.py) fed with
scripted telemetry: the paper's rule (>= 80 % holding one opinion for >= 30 s)
over the whole swarm, over the current S_DM, and the leader's final decision."""
from __future__ import annotations

from subcdm.core.messages import Telemetry
from subcdm.core.params import ROLE_DM, ROLE_DOWN, ROLE_IDLE, ROLE_LEADER, ROLE_RELAY
from subcdm.core.config import build
from subcdm.orchestrator.observing.detectors import HoldDetector, RunMonitor
from subcdm.orchestrator.observing.results import REQUIRED_KEYS, build_result


def test_hold_detector_needs_threshold_for_hold_ticks():
    d = HoldDetector(0.8, 300)
    ops = [1] * 8 + [0] * 2                       # exactly 80 %: counts
    for t in range(299):
        assert d.observe(t, ops) is False
    assert d.observe(299, ops) is True
    assert d.decision == 1 and d.onset_tick == 0 and d.tick == 299
    assert d.summary(10) == {"decision": 1, "time_s": 30.0, "onset_s": 0.0}
    assert d.observe(300, [0] * 10) is True and d.decision == 1    # decided for good


def test_hold_detector_restarts_when_share_breaks_or_flips():
    d = HoldDetector(0.8, 100)
    for t in range(90):
        d.observe(t, [0] * 9 + [1])
    d.observe(90, [0] * 7 + [1] * 3)              # 70 %: broken
    for t in range(91, 190):
        assert not d.observe(t, [0] * 10)
    assert d.observe(190, [0] * 10) and d.decision == 0 and d.onset_tick == 91
    d = HoldDetector(0.8, 100)
    for t in range(50):
        d.observe(t, [1] * 10)
    for t in range(50, 149):                      # flips to black: a new hold
        assert not d.observe(t, [0] * 10)
    assert d.observe(149, [0] * 10) and d.decision == 0


def test_hold_detector_min_size_and_empty():
    d = HoldDetector(0.8, 1, min_size=3)
    assert not d.observe(0, [])
    assert not d.observe(1, [1, 1])
    assert d.observe(2, [1, 1, 1])


def tel(opinion, role, s=0, alpha=None, final=None):
    return Telemetry(opinion, role, s, alpha, final)


def test_subset_detector_judges_only_decision_makers():
    cfg = build({"strategy": "distributed", "robots": 10, "black": 0.34,
                 "decision": {"hold_s": 1.0, "min_subset": 1}})
    m = RunMonitor(cfg)
    # 3 members all white, 7 relays all black: the subset decided white
    t = [tel(1, ROLE_DM, 2, 0.9)] * 3 + [tel(0, ROLE_RELAY, 4, 0.7)] * 7
    done = [m.observe(k, t) for k in range(10)]
    assert done == [False] * 9 + [True]
    assert m.decision == 1 and m.swarm.decision is None
    s = m.summary()
    assert s["correct"] is True and s["decision_time_s"] == 1.0
    assert s["dm_robots_per_s"] == [3] and s["s_distribution"] == {"2": 3, "4": 7}
    assert s["final_s"] == round((3 * 2 + 7 * 4) / 10, 3)
    assert s["detectors"]["primary"] == "subset"


def test_swarm_detector_and_correctness():
    cfg = build({"strategy": "swarm", "robots": 10, "black": 0.34,
                 "decision": {"hold_s": 2.0}})
    m = RunMonitor(cfg)
    for k in range(20):
        m.observe(k, [tel(0, ROLE_DM)] * 9 + [tel(1, ROLE_DM)])
    s = m.summary()
    assert s["decision"] == 0 and s["correct"] is False and s["decision_time_s"] == 2.0
    cfg = build({"strategy": "swarm", "robots": 10, "black": 0.5})
    m = RunMonitor(cfg)
    for k in range(400):
        m.observe(k, [tel(1, ROLE_DM)] * 10)
    assert m.decision == 1 and m.summary()["correct"] is None     # no right answer at 50 %


def test_every_strategy_ends_on_the_subset_rule_and_records_the_leaders_decision():
    """Issue 9: >= 80 % of the DM robots for >= 30 s is the final decision for
    all three strategies; the leader's own k = 2 decision is recorded."""
    cfg = build({"strategy": "leader", "robots": 5, "black": 0.34,
                 "decision": {"hold_s": 1.0, "min_subset": 1, "steady": "decision"}})
    m = RunMonitor(cfg)
    members = [tel(1, ROLE_DM, 3)] * 2 + [tel(0, ROLE_IDLE, 3)] * 2
    assert not m.observe(0, [tel(1, ROLE_LEADER, 3)] + members)
    assert not m.observe(1, [tel(1, ROLE_LEADER, 3, final=1)] + members)   # leader: recorded
    assert m.leader_decision == 1 and not m.done
    assert (1, "leader decided 1") in m.events
    done = [m.observe(k, [tel(1, ROLE_LEADER, 3, final=1)] + members) for k in range(2, 10)]
    assert done == [False] * 7 + [True]          # 10 ticks = hold 1 s of the 3 DM robots
    s = m.summary()
    assert s["detectors"]["primary"] == "subset"
    assert s["decision"] == 1 and s["correct"] is True and s["decision_time_s"] == 1.0
    assert s["detectors"]["leader"] == {"decision": 1, "time_s": 0.2}
    assert s["final_s"] == 3 and s["leader_changes"] == 0
    # a leader's decision without the subset rule does not end the run ...
    m = RunMonitor(cfg)
    split = [tel(1, ROLE_DM, 3), tel(0, ROLE_DM, 3), tel(0, ROLE_IDLE, 3), tel(0, ROLE_IDLE, 3)]
    assert not any(m.observe(k, [tel(1, ROLE_LEADER, 3, final=1)] + split) for k in range(50))
    assert m.leader_decision == 1 and m.decision is None
    # ... and a down robot's stale telemetry is no decision at all
    m = RunMonitor(cfg)
    assert not m.observe(0, [tel(1, ROLE_DOWN, 3, final=1)] + split)
    assert m.leader_decision is None
    # the whole swarm: S_DM is every robot that is up
    cfg = build({"strategy": "swarm", "robots": 10, "black": 0.34,
                 "decision": {"hold_s": 1.0, "min_subset": 1}})
    m = RunMonitor(cfg)
    t = [tel(1, ROLE_DM)] * 7 + [tel(0, ROLE_DOWN)] * 3      # 70 % of all, 100 % of S_DM
    assert [m.observe(k, t) for k in range(10)] == [False] * 9 + [True]
    assert m.decision == 1 and m.swarm.decision is None


def test_subset_rule_judges_ten_robots_or_more_by_default():
    """A leader and its first members agree by chance on their initial
    opinions: that is no decision (decision.min_subset = 10)."""
    cfg = build({"strategy": "leader", "robots": 20, "black": 0.34,
                 "decision": {"steady": "decision"}})
    assert cfg.decision.min_subset == 10
    few = [tel(1, ROLE_LEADER, 1)] + [tel(1, ROLE_DM, 1)] * 8 + [tel(0, ROLE_IDLE, 1)] * 11
    m = RunMonitor(cfg)
    assert not any(m.observe(k, few) for k in range(600))       # 9 unanimous for 60 s
    ten = [tel(1, ROLE_LEADER, 2)] + [tel(1, ROLE_DM, 2)] * 8 + [tel(0, ROLE_DM, 2)] \
        + [tel(0, ROLE_IDLE, 2)] * 10                             # 9 of 10: 90 %
    m = RunMonitor(cfg)
    assert [m.observe(k, ten) for k in range(300)] == [False] * 299 + [True]
    assert m.decision == 1 and m.summary()["decision_time_s"] == 30.0


def test_leader_changes_count_robots_taking_the_lead_after_the_start():
    cfg = build({"strategy": "leader", "robots": 3, "black": 0.34})
    m = RunMonitor(cfg)
    seq = [(ROLE_LEADER, ROLE_IDLE, ROLE_IDLE), (ROLE_DOWN, ROLE_IDLE, ROLE_IDLE),   # down: still
           (ROLE_LEADER, ROLE_IDLE, ROLE_IDLE), (ROLE_IDLE, ROLE_IDLE, ROLE_LEADER),  # 2 takes over
           (ROLE_LEADER, ROLE_IDLE, ROLE_LEADER), (ROLE_IDLE, ROLE_IDLE, ROLE_LEADER)]
    for k, roles in enumerate(seq):
        m.observe(k, [tel(k % 2, r) for r in roles])
    assert m.summary()["leader_changes"] == 2     # robot 2, then robot 0 again


def test_an_initial_leader_down_at_the_start_is_no_leader_change():
    """Issue 17: the initial leader down at tick 0 (faulty-robots starts from
    the stationary state) and up at tick 2 was counted as a new leader."""
    cfg = build({"strategy": "leader", "robots": 3, "black": 0.34, "leader_id": 1})
    m = RunMonitor(cfg)
    for k, roles in enumerate([(ROLE_IDLE, ROLE_DOWN, ROLE_IDLE)] * 2
                              + [(ROLE_IDLE, ROLE_LEADER, ROLE_IDLE)] * 2):
        m.observe(k, [tel(0, r) for r in roles])
    assert m.summary()["leader_changes"] == 0
    m.observe(4, [tel(0, r) for r in (ROLE_LEADER, ROLE_IDLE, ROLE_IDLE)])
    assert m.summary()["leader_changes"] == 1


def test_per_second_series_and_steady_state():
    cfg = build({"strategy": "distributed", "robots": 4, "black": 0.34,
                 "decision": {"steady_window_s": 3.0}})
    m = RunMonitor(cfg)
    counts = [0, 1, 2, 4, 3, 2]                   # DM robots during seconds 0..5
    for sec, c in enumerate(counts):
        for k in range(10):
            t = [tel(1, ROLE_DM)] * c + [tel(0, ROLE_RELAY)] * (4 - c)
            m.observe(sec * 10 + k, t)
    s = m.summary()
    assert s["dm_robots_per_s"] == counts
    assert s["dm_robots_steady"] == 3             # median of the last 3 s: 4, 3, 2
    assert s["white_share_dm_per_s"][0] is None and s["white_share_dm_per_s"][1] == 1.0
    assert s["white_share_all_per_s"] == [c / 4 for c in counts]
    res = build_result(cfg, m, engine="in-process", ticks=60, wall_time_s=0.5,
                       trace_sha256="0" * 64)
    assert all(k in res for k in REQUIRED_KEYS)
    assert res["sim_time_s"] == 6.0 and res["real_time_factor"] == 12.0


def test_a_leader_based_run_ends_a_steady_window_after_its_leaders_final_decision():
    """Issue 17: decision.steady = "leader-final" (default): the subset rule
    fires while the leader is still raising s; the run goes on until the
    leader's evaluation is final and one steady window (30 s) after it, so
    dm_robots_steady is the final s's subset. dm_robots_at_decision keeps the
    window that ends at the subset decision."""
    cfg = build({"strategy": "leader", "robots": 20, "black": 0.34,
                 "decision": {"hold_s": 1.0, "min_subset": 1}})
    assert cfg.decision.steady == "leader-final"
    m = RunMonitor(cfg)
    small = [tel(1, ROLE_LEADER, 2)] + [tel(1, ROLE_DM, 2)] * 4 + [tel(0, ROLE_IDLE, 2)] * 15
    done = [m.observe(k, small) for k in range(100)]
    assert m.decision_tick == 9 and not any(done)      # decided, but the leader has not
    big = [tel(1, ROLE_LEADER, 4, final=1)] + [tel(1, ROLE_DM, 4)] * 14 + [tel(0, ROLE_IDLE, 4)] * 5
    done = [m.observe(k, big) for k in range(100, 500)]
    assert m.leader_tick == 100
    assert done.index(True) == 299                     # tick 399: 30 s after the leader's
    out = m.summary()
    assert out["decision_time_s"] == 1.0 and out["dm_robots_steady"] == 15
    assert out["dm_robots_at_decision"] == 5
    # fixed s: no evaluation, so nothing to wait for
    fixed = build({"strategy": "leader", "robots": 20, "black": 0.34, "leader": {"fixed_s": 2},
                   "decision": {"hold_s": 1.0, "min_subset": 1}})
    m = RunMonitor(fixed)
    assert [m.observe(k, small) for k in range(10)][-1] is True
    # and no run ends before decision.min_time_s
    late = build({"strategy": "swarm", "robots": 20, "black": 0.34,
                  "decision": {"hold_s": 1.0, "min_time_s": 5.0}})
    m = RunMonitor(late)
    everyone = [tel(1, ROLE_DM, None)] * 20
    assert [m.observe(k, everyone) for k in range(50)].index(True) == 49
