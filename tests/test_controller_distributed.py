"""The distributed controller: confidence alpha and s_i, the relay table,
membership and the virtual opinion (issue 2)."""

from __future__ import annotations

import math
import random

import pytest

from subcdm.agent.controllers.distributed import Confidence, DistributedController, RelayTable
from subcdm.agent.controllers.dmvd import EXPLORE
from subcdm.agent.controllers.distributed import DistributedParams
from subcdm.core.params import ROLE_DM, ROLE_RELAY, ControllerParams

from conftest import BLACK, TR, into_dissemination, sense, within


# --------------------------------------------------------------------------- distributed: confidence


def test_confidence_update_rule_with_gamma():
    c = Confidence(DistributedParams(), TR)
    assert c.alpha == 1.0 and c.s == 1
    c.update(1, [1])
    assert c.alpha == 1.0
    c.update(1, [0])
    assert c.alpha == pytest.approx(0.99)
    c.update(1, [1])
    assert c.alpha == pytest.approx(0.99 + 0.01 * 0.01)
    a = c.alpha
    c.update(1, [0, 1, 0])                         # one update per opinion heard
    for op in (0, 1, 0):
        a = a + 0.01 * (1 - a) if op == 1 else a - 0.01 * a
    assert c.alpha == pytest.approx(a)
    c.update(1, [])
    assert c.alpha == pytest.approx(a)


def test_confidence_s_rises_by_one_every_alpha_step_drop():
    p = DistributedParams(alpha_hold_s=0.0)          # no hold: s_i rises at once
    c = Confidence(p, TR)
    history = []
    while c.alpha > 0.3:
        c.update(0, [1])
        history.append((c.alpha, c.s))
        expected = min(p.s_max, 1 + int((1.0 - c.alpha) / p.alpha_step))
        assert c.s == expected, (c.alpha, c.s)
    assert c.s == p.s_max
    # first time each s value appears, alpha has just crossed 1 - 0.05 (s - 1)
    for s in range(2, p.s_max + 1):
        alpha_at = next(a for a, si in history if si == s)
        assert 1.0 - p.alpha_step * (s - 1) - 0.0101 < alpha_at < 1.0 - p.alpha_step * (s - 1)
    # s never falls when alpha recovers
    for _ in range(500):
        c.update(0, [0])
    assert c.alpha > 0.95 and c.s == p.s_max


def test_confidence_big_drop_raises_s_several_steps_at_once():
    c = Confidence(DistributedParams(alpha_hold_s=0.0), TR)
    c.update(1, [0] * 16)                          # 0.99^16 = 0.851
    assert c.s == 3 and c.alpha == pytest.approx(0.99 ** 16)


def test_confidence_hold_time_variant():
    p = DistributedParams(alpha_hold_s=50.0)       # reference code: 500 ticks below
    c = Confidence(p, TR)
    c.update(1, [0] * 6)                           # 0.941 < 0.95: first tick below
    assert c.s == 1
    for _ in range(499):
        c.update(1, [])
    assert c.s == 1                                # 500 ticks below
    c.update(1, [])
    assert c.s == 2                                # the 501st
    for _ in range(2000):
        c.update(1, [])
    assert c.s == 2                                # 0.941 > 0.90: no further rise


def test_confidence_hold_counter_resets_when_alpha_recovers():
    c = Confidence(DistributedParams(alpha_hold_s=50.0), TR)
    c.update(1, [0] * 6)
    for _ in range(300):
        c.update(1, [])
    c.update(1, [1] * 30)                          # back above 0.95
    assert c.alpha > 0.95
    c.update(1, [0] * 8)                           # below again
    for _ in range(400):
        c.update(1, [])
    assert c.s == 1                                # 401 consecutive ticks only


# --------------------------------------------------------------------------- distributed: relay table


def test_relay_table_keeps_at_most_slots_freshest():
    t = RelayTable(3, 50)
    t.update(0, [(1, 1), (2, 0), (3, 1), (4, 0)], [])
    assert len(t.entries) == 3
    assert all(age == 0 for _, age in t.entries.values())
    t.update(0, [], [])
    t.update(0, [(9, 1)], [])                       # a fresh one pushes out an old one
    assert len(t.entries) == 3 and t.entries[9] == (1, 0)
    t2 = RelayTable(5, 50)
    t2.update(0, [(i, 1) for i in range(1, 9)], [])
    assert len(t2.entries) == 5


def test_relay_table_drops_entries_older_than_max_age():
    t = RelayTable(3, 50)
    t.update(0, [(1, 1)], [])
    for _ in range(50):
        t.update(0, [], [])
    assert t.entries == {1: (1, 50)}
    t.update(0, [], [])
    assert t.entries == {}
    t.update(0, [], [[2, 0, 50]])                   # arrives already too old
    assert t.entries == {}


def test_relay_table_keeps_the_fresher_entry():
    t = RelayTable(3, 50)
    t.update(0, [], [[7, 1, 10]])
    assert t.entries[7] == (1, 11)
    t.update(0, [], [[7, 0, 20]])                   # older news: ignored
    assert t.entries[7] == (1, 12)
    t.update(0, [], [[7, 0, 3]])                    # fresher news: replaces
    assert t.entries[7] == (0, 4)
    t.update(0, [(7, 1)], [[7, 0, 0]])              # heard directly: age 0 wins
    assert t.entries[7] == (1, 0)


def test_relay_table_excludes_own_id():
    t = RelayTable(3, 50)
    t.update(5, [], [[5, 1, 0], [6, 0, 0]])
    assert 5 not in t.entries and 6 in t.entries
    assert t.payload() == [[6, 0, 1]]


def dist_ctrl(rid=3, opinion=0, params=None, seed=1):
    return DistributedController(rid, params or ControllerParams(), random.Random(seed),
                                 opinion)


def test_membership_probability_is_p_step_times_s():
    n = 4000
    members = 0
    for seed in range(n):
        c = dist_ctrl(seed=seed)
        members += c.step(sense(), []).telemetry.role == ROLE_DM
    assert within(members, 0.1 * n, math.sqrt(n * 0.1 * 0.9))
    members = 0
    for seed in range(n):
        c = dist_ctrl(seed=seed)
        c.confidence.s = 4
        members += c.step(sense(), []).telemetry.role == ROLE_DM
    assert within(members, 0.4 * n, math.sqrt(n * 0.4 * 0.6))


def test_membership_redrawn_every_role_period():
    c = dist_ctrl(seed=3)
    c.confidence.s = 5                              # p = 0.5
    roles = [c.step(sense(t), []).telemetry.role for t in range(20000)]
    changes = sum(1 for a, b in zip(roles, roles[1:]) if a != b)
    share = roles.count(ROLE_DM) / len(roles)
    assert 0.3 < share < 0.7
    # re-drawn every Exp(20 s) ~ 100 draws, about half of them change the role
    assert 20 < changes < 90


def test_relay_broadcasts_table_and_member_broadcasts_opinion():
    c = dist_ctrl(rid=3, opinion=0)
    c.member, c.role_remaining = False, 10**6
    inbox = [(8, 0.4, 0.0, {"m": 1, "o": 1, "d": 1}),
             (9, 0.4, 0.0, {"m": 0, "r": [[11, 0, 2], [3, 1, 0]]})]
    out = c.step(sense(), inbox)
    assert out.telemetry.role == ROLE_RELAY
    assert out.broadcast["m"] == 0
    assert sorted(out.broadcast["r"]) == [[8, 1, 0], [11, 0, 3]]   # own id 3 not relayed
    assert out.telemetry.alpha == pytest.approx(0.99)              # one disagreeing member
    m = dist_ctrl(rid=4, opinion=1, seed=2)
    m.member, m.role_remaining = True, 10**6
    m.dmvd.start()
    m.dmvd.remaining = 1
    out = m.step(sense(), [])
    assert out.telemetry.role == ROLE_DM and out.broadcast == {"m": 1, "o": 1, "d": 1}
    m.dmvd.start()
    m.dmvd.remaining = 5
    assert m.step(sense(), []).broadcast == {"m": 1}


def test_member_votes_with_relayed_opinions_but_not_its_own():
    def run(relay_table, own_id=4):
        m = dist_ctrl(rid=own_id, opinion=0, seed=5)
        m.member, m.role_remaining = True, 10**6
        m.dmvd.start()
        into_dissemination(m.dmvd, 3)
        for t in range(3):
            m.step(sense(t, BLACK), [(9, 0.5, 0.0, {"m": 0, "r": relay_table})])
        assert m.dmvd.state == EXPLORE
        return m.opinion
    assert run([[12, 1, 4]]) == 1                   # heard through a relay
    assert run([[4, 1, 0]]) == 0                    # its own id: ignored


def test_virtual_opinion_of_reference_code():
    """Authors' code: a non-member compares each member's opinion with its
    virtual opinion, then takes it as the new virtual opinion."""
    params = ControllerParams(distributed=DistributedParams(virtual_opinion=True))
    c = dist_ctrl(rid=3, opinion=0, params=params)
    c.member, c.role_remaining = False, 10**6
    out = c.step(sense(), [(8, 0.4, 0.0, {"m": 1, "o": 1, "d": 1})])
    assert c.virtual == 1 and out.telemetry.alpha == pytest.approx(0.99)   # 1 != virtual 0
    out = c.step(sense(), [(9, 0.4, 0.0, {"m": 1, "o": 1, "d": 1})])
    assert out.telemetry.alpha == pytest.approx(0.99 + 0.01 * 0.01)       # 1 == virtual 1
    out = c.step(sense(), [(8, 0.4, 0.0, {"m": 1, "o": 0, "d": 2}),
                           (9, 0.4, 0.0, {"m": 1, "o": 1, "d": 2})])
    assert c.virtual == 1                                                  # 0 then 1
    a = (0.99 + 0.0001) * 0.99
    assert out.telemetry.alpha == pytest.approx(a * 0.99)                 # both disagreed
    # a member compares with its own opinion
    plain = dist_ctrl(rid=3, opinion=0)
    plain.member, plain.role_remaining = False, 10**6
    out = plain.step(sense(), [(8, 0.4, 0.0, {"m": 1, "o": 1, "d": 1})])
    assert out.telemetry.alpha == pytest.approx(0.99)


def bout_inbox(bouts):
    """Inbox of members disseminating: {member id: (bout, opinion)}."""
    return [(rid, 0.5, 0.0, {"m": 1, "o": op, "d": bout}) for rid, (bout, op) in bouts.items()]


def listener(update, opinion=1, seed=1):
    # no hold: these tests follow s_i as alpha_i moves
    c = dist_ctrl(rid=3, opinion=opinion, seed=seed,
                  params=ControllerParams(distributed=DistributedParams(alpha_update=update,
                                                                        alpha_hold_s=0.0)))
    c.member, c.role_remaining = False, 10**6     # a relay: alpha only, no DMVD
    return c


def test_alpha_moves_once_per_observed_bout_not_per_tick():
    c = listener("per-observation")
    for t in range(20):                            # one bout heard for 20 ticks
        out = c.step(sense(t), bout_inbox({8: (1, 0)}))
    assert out.telemetry.alpha == pytest.approx(0.99)
    for t in range(20, 40):                        # the same member's next bout
        out = c.step(sense(t), bout_inbox({8: (2, 0)}))
    assert out.telemetry.alpha == pytest.approx(0.99 ** 2)
    out = c.step(sense(40), bout_inbox({8: (2, 0), 9: (1, 1)}))   # a second member
    assert out.telemetry.alpha == pytest.approx(0.99 ** 2 + 0.01 * (1 - 0.99 ** 2))
    # the literal reading: one update per message, i.e. per tick
    c = listener("per-tick")
    for t in range(20):
        out = c.step(sense(t), bout_inbox({8: (1, 0)}))
    assert out.telemetry.alpha == pytest.approx(0.99 ** 20)


def test_alpha_counts_a_changed_opinion_within_a_bout_key():
    c = listener("per-observation")
    c.step(sense(0), bout_inbox({8: (1, 0)}))
    c.step(sense(1), bout_inbox({8: (1, 1)}))      # same bout number, other opinion
    assert c.confidence.alpha == pytest.approx(0.99 + 0.01 * 0.01)


def disagreement(update, seconds, bout_s=2.0, members=4):
    """s_i of a listener (opinion white) next to ``members`` disseminating
    robots, half of them black, each bout ``bout_s`` long, for ``seconds``."""
    c = listener(update)
    n = int(bout_s * TR)
    for t in range(int(seconds * TR)):
        bout = 1 + t // n
        c.step(sense(t), bout_inbox({10 + k: (bout, k % 2) for k in range(members)}))
    return c.confidence.s, c.confidence.alpha


def test_s_i_does_not_saturate_before_disagreement_is_sustained():
    p = DistributedParams()
    # one 2 s bout of four neighbours, two of them disagreeing: per tick that
    # is 80 updates, alpha heads for 0.5 at once (0.73 after 2 s: s_i = 6) ...
    s_tick, a_tick = disagreement("per-tick", 2.0)
    assert a_tick < 0.75 and s_tick >= 6
    # ... per observation, 2 disagreements and 2 agreements: s_i stays 1
    s_obs, a_obs = disagreement("per-observation", 2.0)
    assert a_obs > 0.97 and s_obs == 1
    # sustained 50:50 disagreement for a minute (120 observations): alpha
    # tends to 0.5 at ~gamma per observation, s_i grows but is short of s_max
    s_min, a_min = disagreement("per-observation", 60.0)
    assert 2 <= s_min < p.s_max and 0.6 < a_min < 0.9
    # ... and reaches it only when it goes on (alpha below 0.55 takes
    # hundreds of observations)
    s_long, a_long = disagreement("per-observation", 600.0)
    assert s_long == p.s_max and a_long < 0.55
