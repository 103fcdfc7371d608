"""The leader-based controller: hop counts and routes, leader election, the
leader's evaluation of s (issue 2, issue 11)."""

from __future__ import annotations

import math
import random

import pytest

from subcdm.agent.controllers.dmvd import DISSEMINATE, EXPLORE
from subcdm.agent.controllers.leader import LeaderController, LeaderEvaluation
from subcdm.agent.controllers.leader import LeaderParams
from subcdm.core.params import ROLE_DM, ROLE_IDLE, ROLE_LEADER, ControllerParams

from conftest import TR, sense, within


# --------------------------------------------------------------------------- leader: hop counts


def hop_msg(sender, h, leader=0, a=0, s=1, b=None, **extra):
    """A route message; its heartbeat is at most as old as its route (b <= a)."""
    payload = {"L": leader, "h": h, "a": a, "s": s, "b": a if b is None else b}
    payload.update(extra)
    return (sender, 0.5, 0.0, payload)


def follower(rid=5, params=None, opinion=0):
    return LeaderController(rid, params or ControllerParams(), random.Random(rid), opinion,
                            False)


def test_leader_starts_at_hop_zero_and_broadcasts_structure():
    ld = LeaderController(0, ControllerParams(), random.Random(1), 1, True)
    out = ld.step(sense(), [])
    assert ld.hop == 0
    assert out.broadcast["L"] == 0 and out.broadcast["h"] == 0
    assert out.broadcast["a"] == 0 and out.broadcast["s"] == 1
    assert out.telemetry.role == ROLE_LEADER and out.telemetry.s == 1


def test_hop_count_is_min_of_neighbours_plus_one():
    f = follower()
    assert f.hop is None
    out = f.step(sense(0), [])
    assert out.broadcast is None                  # no route: nothing to say
    f.step(sense(1), [hop_msg(2, 3), hop_msg(3, 5)])
    assert f.hop == 4
    f.step(sense(2), [hop_msg(2, 1)])
    assert f.hop == 2                             # min(h, h_j + 1)
    out = f.step(sense(3), [hop_msg(7, 6)])
    assert f.hop == 2                             # a worse route never raises it
    assert out.broadcast["h"] == 2 and out.broadcast["L"] == 0
    assert set(out.broadcast) >= {"L", "h", "a", "s"}


def test_hop_count_cleared_after_five_seconds_without_support():
    f = follower()
    f.step(sense(0), [hop_msg(2, 0)])
    assert f.hop == 1
    t = 1
    for _ in range(49):                           # 4.9 s unsupported
        out = f.step(sense(t), [])
        t += 1
    # "a" is the age of the leader's information behind the route: one hop
    # from a fresh leader message, then one more per tick without support
    assert f.hop == 1 and out.broadcast["a"] == 50
    for _ in range(3):                            # past 5 s
        out = f.step(sense(t), [])
        t += 1
    assert f.hop is None
    assert out.broadcast is None or "h" not in out.broadcast
    # a fresh route brings it back
    f.step(sense(t), [hop_msg(2, 0)])
    assert f.hop == 1


def test_routes_that_only_support_each_other_age_out():
    """Without the leader, two followers that refresh each other must not keep
    their routes alive (no count to infinity): the age grows along the loop."""
    a, b = follower(5), follower(6)
    out_a = a.step(sense(0), [hop_msg(0, 0)])    # a hears the leader once
    out_b = b.step(sense(0), [])
    for t in range(1, 200):
        ia = [(a.id, 0.5, 0.0, out_a.broadcast)] if out_a.broadcast else []
        ib = [(b.id, 0.5, 0.0, out_b.broadcast)] if out_b.broadcast else []
        out_a, out_b = a.step(sense(t), ib), b.step(sense(t), ia)
        if t == 20:
            assert a.hop == 1 and b.hop == 2     # b learnt its route from a
    assert a.hop is None and b.hop is None


def test_support_inside_the_timeout_keeps_the_route():
    f = follower()
    for t in range(300):
        msgs = [hop_msg(2, 0)] if t % 40 == 0 else []    # every 4 s
        f.step(sense(t), msgs)
        assert f.hop == 1


def test_stale_routes_are_ignored():
    f = follower()
    f.step(sense(0), [hop_msg(2, 0, a=50)])           # its route is 5 s old
    assert f.hop is None
    f.step(sense(1), [hop_msg(2, 0, a=49)])
    assert f.hop == 1


def test_higher_leader_id_wins_and_s_propagates():
    f = follower()
    f.step(sense(0), [hop_msg(2, 0, leader=3)])
    assert f.leader_id == 3 and f.hop == 1
    f.step(sense(1), [hop_msg(4, 0, leader=1)])       # lower id: ignored
    assert f.leader_id == 3 and f.hop == 1
    f.step(sense(2), [hop_msg(6, 2, leader=9)])       # higher id: switch, new route
    assert f.leader_id == 9 and f.hop == 3
    out = f.step(sense(3), [hop_msg(6, 2, leader=9, s=4)])
    assert f.s == 4 and out.broadcast["s"] == 4


def test_s_comes_with_the_route_so_a_restarted_leader_resets_it():
    """A leader that restarts its evaluation (a crashed leader respawned with
    a fresh controller) is at s = 1 again: its followers take the s of the
    route they hold, not the largest s they ever heard."""
    f = follower()
    f.step(sense(0), [hop_msg(0, 0, s=4)])
    assert f.s == 4
    for t in range(1, 60):                        # the route ages out (5 s)
        f.step(sense(t), [])
    assert f.hop is None
    f.step(sense(60), [hop_msg(0, 0, s=1)])
    assert f.hop == 1 and f.s == 1
    f.step(sense(61), [hop_msg(0, 0, s=2), hop_msg(3, 1, s=1)])   # the best route's s
    assert f.s == 2


def test_a_switch_of_leader_drops_the_old_leaders_routes_of_the_same_tick():
    f = follower()
    f.step(sense(0), [hop_msg(2, 0, leader=3)])
    f.step(sense(1), [hop_msg(2, 0, leader=3), hop_msg(4, 3, leader=9)])
    assert f.leader_id == 9 and f.hop == 4        # not the old leader's hop 1


def test_subset_membership_is_hop_at_most_s():
    near = follower(5)
    out = near.step(sense(0), [hop_msg(0, 0)])
    assert near.hop == 1 and out.telemetry.role == ROLE_DM
    far = follower(6)
    out = far.step(sense(0), [hop_msg(1, 1)])
    assert far.hop == 2 and out.telemetry.role == ROLE_IDLE
    lost = follower(7)
    assert lost.step(sense(0), []).telemetry.role == ROLE_IDLE
    # s = 2 makes hop 2 a member, at the next role evaluation (role held Exp(20 s))
    roles = []
    for t in range(1, 3000):
        roles.append(far.step(sense(t), [hop_msg(1, 1, s=2)]).telemetry.role)
    assert roles[0] == ROLE_IDLE                   # held, not re-evaluated at once
    assert ROLE_DM in roles
    first = roles.index(ROLE_DM)
    assert all(r == ROLE_DM for r in roles[first:])


def test_role_period_mean_is_tau_role():
    # Measure how long a follower keeps a role it no longer deserves: with
    # hop 1 <= s it joins, then the route is dropped (hop None) and it stays a
    # member until the next evaluation, Exp(20 s) after the first one.
    rng_seeds = range(400)
    total = 0
    for seed in rng_seeds:
        # no election: a lone follower would elect itself after 20 s
        params = ControllerParams(leader=LeaderParams(election_timeout_s=1e9))
        f = LeaderController(5, params, random.Random(seed), 0, False)
        f.step(sense(0), [hop_msg(0, 0, a=0)])
        f.hop = None                               # no longer deserves the role
        ticks = 1
        while f.step(sense(ticks), []).telemetry.role == ROLE_DM:
            ticks += 1
        total += ticks
    n = len(rng_seeds)
    assert within(total / n, 20.0 * TR, 20.0 * TR / math.sqrt(n))


def test_reference_profile_counts_the_leader_as_hop_one_and_its_neighbours_too():
    """Authors' code: the leader stores hop 1 and so do its direct neighbours
    (they store what the leader sends); at s = 1 S_DM is the leader and its
    neighbours, as in the paper."""
    params = ControllerParams(leader=LeaderParams(leader_hop=1))
    ld = LeaderController(0, params, random.Random(1), 1, True)
    out = ld.step(sense(), [])
    assert ld.hop == 1 and out.telemetry.role == ROLE_LEADER
    near = LeaderController(5, params, random.Random(5), 0, False)
    out_near = near.step(sense(0), [(0, 0.5, 0.0, out.broadcast)])
    assert near.hop == 1 and out_near.telemetry.role == ROLE_DM      # s = 1
    far = LeaderController(6, params, random.Random(6), 0, False)
    out_far = far.step(sense(0), [(5, 0.5, 0.0, out_near.broadcast)])
    assert far.hop == 2 and out_far.telemetry.role == ROLE_IDLE


def test_reference_profile_leader_collects_only_while_it_disseminates():
    def collected(while_disseminating, state):
        params = ControllerParams(leader=LeaderParams(
            collect_while_disseminating=while_disseminating))
        ld = LeaderController(0, params, random.Random(1), 1, True)
        ld.role_remaining = 10**6
        ld.dmvd.state, ld.dmvd.remaining = state, 10**6
        ld.step(sense(), [(100 + i, 0.5, 0.0, {"o": 1, "d": 1}) for i in range(3)])
        return len(ld.evaluation.opinions)
    assert collected(False, EXPLORE) == collected(False, DISSEMINATE) == 3   # paper
    assert collected(True, EXPLORE) == 0 and collected(True, DISSEMINATE) == 3


# --------------------------------------------------------------------------- leader election


class Radio:
    """Leader controllers on a scripted radio: what a robot broadcast at tick
    t-1 reaches, at tick t, the robots ``links(t, i, j)`` connects it to; a
    frozen robot neither steps nor sends (as a malfunction in the engines)."""

    def __init__(self, ids, leader, **params):
        p = ControllerParams(leader=LeaderParams(election="fixed", **params))
        self.c = {i: LeaderController(i, p, random.Random(i), i % 2, i == leader) for i in ids}
        self.out, self.t = {}, 0

    def run(self, seconds, links, frozen=()):
        for _ in range(int(seconds * TR)):
            inbox = {i: [] for i in self.c}
            for i, b in self.out.items():
                for j in self.c:
                    if j != i and links(self.t, i, j):
                        inbox[j].append((i, 0.5, 0.0, b))
            self.out = {}
            for i, c in self.c.items():
                if i not in frozen:
                    b = c.step(sense(self.t), inbox[i]).broadcast
                    if b:
                        self.out[i] = b
            self.t += 1

    def leaders(self):
        return sorted(i for i, c in self.c.items() if c.is_leader)

    def following(self):
        return {i: c.leader_id for i, c in self.c.items()}


def line(cut=None):
    """Robots in a line, neighbours linked, without the link ``cut``."""
    return lambda t, i, j: abs(i - j) == 1 and {i, j} != cut


def everyone(t, i, j):
    return True


@pytest.mark.parametrize("cut, side, elected, merged", [
    ({2, 3}, {3, 4, 5}, 5, 5),   # the cut-off side elects 5; on merging 5 > 2 takes over
    ({1, 2}, {0, 1}, 1, 2),      # the cut-off side elects 1; on merging the sitting 2 stays
])
def test_election_in_a_partition_and_the_higher_leader_wins_the_merge(cut, side, elected,
                                                                      merged):
    net = Radio(range(6), leader=2)
    net.run(30, line())
    assert net.leaders() == [2] and set(net.following().values()) == {2}
    net.run(19, line(cut))                        # the cut side has not given up yet
    assert net.leaders() == [2]
    net.run(41, line(cut))                        # 20 s without heartbeat + 5 s settle
    assert net.leaders() == sorted({2, elected})
    assert all(net.c[i].leader_id == elected for i in side)
    assert all(net.c[i].leader_id == 2 for i in set(range(6)) - side)
    net.run(30, line())                           # the components meet
    assert net.leaders() == [merged] and set(net.following().values()) == {merged}


@pytest.mark.parametrize("old, interim", [(2, 5), (5, 4)])
def test_leader_frozen_and_returning(old, interim):
    """The others elect the highest of themselves; the returning leader and
    the interim one meet as two components: the higher-valued one leads."""
    net = Radio(range(6), leader=old)
    net.run(20, everyone)
    net.run(19, everyone, frozen={old})           # silent, but not yet given up
    assert net.leaders() == [old]                 # (it does not know it is frozen)
    net.run(21, everyone, frozen={old})
    assert net.leaders() == sorted({old, interim})
    assert all(net.c[i].leader_id == interim for i in range(6) if i != old)
    net.run(30, everyone)                         # back
    winner = max(old, interim)
    assert net.leaders() == [winner] and set(net.following().values()) == {winner}


def test_a_robot_back_from_a_spell_counts_the_spell_in_its_ages():
    """Issue 17: a robot that was down (not stepped) holds a heartbeat and a
    route that aged while it was away. Before, it came back with them as
    young as when it stopped and handed them on: while the leader was down,
    robots returning from their own spells kept its heartbeat alive, and no
    election took over in 10 runs of faulty-robots."""
    net = Radio(range(4), leader=0)
    net.run(10, everyone)
    follower = net.c[3]
    beat, age = follower.beat, follower.age
    net.run(15, everyone, frozen={0, 3})          # the leader and robot 3 down for 15 s
    assert (follower.beat, follower.age) == (beat, age)   # frozen, not stepped
    net.run(0.1, everyone, frozen={0})            # robot 3 is back: one step
    assert follower.beat >= beat + 15 * TR and follower.age > TR * 5
    assert follower.hop is None                   # its route is past the 5 s timeout
    # the others lose the leader 20 s after its last heartbeat, and elect
    # (robot 0, frozen, does not know it is no longer followed)
    net.run(11, everyone, frozen={0})
    assert net.leaders() == [0, 3] and all(net.c[i].leader_id == 3 for i in (1, 2, 3))


def test_a_robot_that_only_lost_its_route_displaces_nobody():
    """Robot 5 hears robot 4 (and so the leader's heartbeat) only one tick in
    150: its route (5 s) dies between, the heartbeat (20 s) does not; it
    never stands as a candidate. One tick in 240 (> 20 s, < 25 s): it
    stands, and on hearing the heartbeat again it rejoins the leader, which
    stays the only one."""
    for period, stands in ((150, False), (240, True)):
        net = Radio(range(6), leader=0)
        links = lambda t, i, j: abs(i - j) == 1 and ({i, j} != {4, 5} or t % period == 0)
        routeless, candidate = 0, False
        for _ in range(300):                      # 120 s in steps of 0.4 s
            net.run(0.4, links)
            routeless += net.c[5].hop is None
            candidate |= "E" in (net.out.get(5) or {})
            assert net.leaders() == [0]
        assert routeless > 150                    # it was without a route most of the time
        assert candidate is stands
        assert net.c[5].leader_id == 0 or stands and net.c[5].lost


def test_candidates_that_find_a_leader_stop_standing():
    """In an election the highest candidate's news reaches everyone; news of
    a candidate that went quiet ages out and the next one stands."""
    net = Radio(range(4), leader=None)            # no leader ever existed
    net.run(24, everyone)                         # 20 s silence, then candidates
    assert net.leaders() == [] and all(c.candidate == 3 for c in net.c.values())
    net.run(5, everyone, frozen={3})              # 3 goes quiet before it settles
    net.run(6, everyone, frozen={3})
    assert net.leaders() == [2]


def test_election_off_keeps_the_silent_leader():
    p = ControllerParams(leader=LeaderParams(election="off"))
    f = LeaderController(5, p, random.Random(1), 0, False)
    for t in range(2000):                         # 200 s without a word
        out = f.step(sense(t), [])
    assert not f.is_leader and f.candidate is None and out.broadcast is None


# --------------------------------------------------------------------------- leader evaluation


def white_ops(n, first=100, op=1):
    return [(first + i, op) for i in range(n)]


def feed(ev, ticks, heard, own=1):
    for _ in range(ticks):
        ev.step(own, heard)


def test_evaluation_needs_more_than_tau_op_of_majority():
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 100, white_ops(10))                   # 100 ticks = tau_op: not yet
    assert ev.decisions == [] and ev.s == 1
    feed(ev, 1, white_ops(10))
    assert ev.decisions == [1]


def test_evaluation_increments_s_after_first_and_stops_after_k_consistent():
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 101, white_ops(10))
    assert ev.decisions == [1] and ev.s == 2 and ev.final is None
    assert ev.opinions == {}                       # the list is cleared when s changes
    feed(ev, 101, white_ops(10, first=200))
    assert ev.decisions == [1, 1] and ev.final == 1 and ev.s == 2
    assert ("final", 1) in ev.events
    # final: nothing changes any more
    feed(ev, 3000, white_ops(10, op=0), own=0)
    assert ev.final == 1 and ev.s == 2 and ev.decisions == [1, 1]


def test_evaluation_increments_s_after_inconsistent_decision():
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 101, white_ops(10, op=1), own=1)
    assert ev.s == 2
    feed(ev, 101, white_ops(10, op=0), own=0)       # disagrees with the previous one
    assert ev.decisions == [1, 0] and ev.s == 3 and ev.final is None
    assert ("inconsistent", 3) in ev.events
    feed(ev, 101, white_ops(10, op=0), own=0)       # k = 2 consistent ones now
    assert ev.final == 0 and ev.s == 3


def test_evaluation_k_three():
    ev = LeaderEvaluation(LeaderParams(k=3), TR)
    for i in range(2):
        feed(ev, 101, white_ops(10, first=100 * (i + 1)))
        assert ev.final is None and ev.s == 2 + i
    feed(ev, 101, white_ops(10, first=900))
    assert ev.final == 1 and ev.s == 3


def test_evaluation_needs_n_op_opinions():
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 1000, white_ops(9))                   # 9 < n_op: never a decision
    assert ev.decisions == [] and ev.s == 1


def test_evaluation_ratio_must_exceed_r_op():
    # 14 heard + own = 15 opinions, 12 white: share exactly 0.8 is not > 0.8
    heard = white_ops(11, op=1) + white_ops(3, first=300, op=0)
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 1000, heard, own=1)
    assert ev.decisions == []
    # 13 of 15: 0.867 > 0.8
    heard = white_ops(12, op=1) + white_ops(2, first=300, op=0)
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 101, heard, own=1)
    assert ev.decisions == [1]


def test_evaluation_counts_own_opinion_and_each_robot_once():
    # 10 heard black and the leader white: 10/11 black > 0.8 -> black
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 101, white_ops(10, op=0), own=1)
    assert ev.decisions == [0]
    # the same robot heard again with a new opinion replaces its old one
    ev = LeaderEvaluation(LeaderParams(), TR)
    ev.step(1, white_ops(10, op=1))
    ev.step(1, white_ops(10, op=0))
    assert len(ev.opinions) == 10 and set(ev.opinions.values()) == {0}


def test_evaluation_keeps_at_most_max_opinions():
    ev = LeaderEvaluation(LeaderParams(), TR)
    ev.step(1, white_ops(50))
    assert len(ev.opinions) == 20


def test_evaluation_hold_restarts_when_majority_breaks():
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 60, white_ops(10))
    ev.step(1, white_ops(5, op=0))                 # 6 of 11 white: no majority
    feed(ev, 1, white_ops(5, op=1))                # back to 11 of 11
    feed(ev, 99, white_ops(10))
    assert ev.decisions == []                      # 100 ticks since the break
    feed(ev, 1, white_ops(10))
    assert ev.decisions == [1]


def test_evaluation_time_limit_raises_s_every_150_s():
    ev = LeaderEvaluation(LeaderParams(), TR)
    feed(ev, 1500, [])
    assert ev.s == 1
    feed(ev, 1, [])
    assert ev.s == 2 and ("time-limit", 2) in ev.events
    feed(ev, 1500, [])
    assert ev.s == 2
    feed(ev, 1, [])
    assert ev.s == 3
    # a collected-but-undecided list is cleared at the time limit too
    ev = LeaderEvaluation(LeaderParams(), TR)
    heard = white_ops(5, op=1) + white_ops(5, first=300, op=0)   # never a majority
    feed(ev, 1501, heard)
    assert ev.s == 2 and ev.decisions == []


def test_evaluation_s_is_capped():
    ev = LeaderEvaluation(LeaderParams(s_max=3, s_time_limit_s=1.0), TR)
    feed(ev, 500, [])
    assert ev.s == 3


def test_leader_controller_reports_final_decision():
    ld = LeaderController(0, ControllerParams(), random.Random(2), 1, True)
    finals = []
    for t in range(5000):
        inbox = [(100 + i, 0.5, 0.0, {"o": 1, "d": 1}) for i in range(12)]
        out = ld.step(sense(t), inbox)
        finals.append(out.telemetry.final)
        if out.telemetry.final is not None:
            break
    assert finals[-1] == 1 and ld.evaluation.s == 2 and out.telemetry.s == 2
