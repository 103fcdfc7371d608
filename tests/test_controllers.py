"""Controller unit tests with scripted senses and inboxes (issue 2).

Everything here drives the real controllers of ``agent/controllers`` with
hand-made ``Sense`` values and inbox tuples ``(sender, range, bearing, payload)``;
statistical checks use a 4-sigma (or wider) band so they fail only when the
behaviour is wrong, not by bad luck.
"""
from __future__ import annotations

import math
import random
import subprocess
import sys

import pytest

from agent.controllers import STRATEGIES, make_controller
from agent.controllers.base import disseminated
from agent.controllers.distributed import Confidence, DistributedController, RelayTable
from agent.controllers.dmvd import DISSEMINATE, EXPLORE, Dmvd, ground_colour
from agent.controllers.leader import LeaderController, LeaderEvaluation
from agent.controllers.swarm import SwarmController
from agent.controllers.walk import RandomWalk, exp_ticks
from core.messages import Received, Sense
from core.params import (PROXIMITY_ANGLES, ROLE_DM, ROLE_IDLE, ROLE_LEADER, ROLE_RELAY,
                          ControllerParams, DistributedParams, DmvdParams, LeaderParams,
                          BodyParams, WalkParams)
from core.initial import initial_leader, initial_opinions

TR = 10  # ticks per second
WHITE = (1.0, 1.0, 1.0, 1.0)
BLACK = (0.0, 0.0, 0.0, 0.0)
NO_OBSTACLE = (0.0,) * 24


def sense(tick=0, ground=WHITE, proximity=NO_OBSTACLE):
    return Sense(tick, ground, proximity)


def within(observed, expected, sigma, k=4.0):
    return abs(observed - expected) <= k * sigma


# --------------------------------------------------------------------------- purity


def test_controllers_import_no_heavy_dependencies():
    code = ("import agent.controllers, core.messages, core.params, core.initial, sys; "
            "print(sorted(m for m in sys.modules "
            "if m.split('.')[0] in {'zenoh', 'pymunk', 'rerun', 'numpy'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]", out.stdout


# --------------------------------------------------------------------------- plan


def test_initial_opinions_exactly_half_and_seeded():
    for n in (2, 20, 100, 101):
        ops = initial_opinions(7, n)
        assert len(ops) == n
        assert ops.count(0) == n // 2 and ops.count(1) == n - n // 2
    assert initial_opinions(7, 100) == initial_opinions(7, 100)
    assert initial_opinions(7, 100) != initial_opinions(8, 100)
    assert 0 <= initial_leader(7, 100) < 100


def test_make_controller_builds_every_strategy_with_own_stream():
    p = ControllerParams()
    for strategy in STRATEGIES:
        a = make_controller(strategy, 3, p, 11, 1, leader_id=0)
        b = make_controller(strategy, 4, p, 11, 1, leader_id=0)
        assert a.id == 3 and a.opinion == 1
        assert a.rng.random() != b.rng.random()   # one stream per robot
    with pytest.raises(ValueError, match="unknown strategy"):
        make_controller("nope", 0, p, 1, 0)


# --------------------------------------------------------------------------- ground sensing


def test_ground_colour_majority_and_tie():
    rng = random.Random(1)
    assert ground_colour(BLACK, rng) == 0
    assert ground_colour((0.0, 0.0, 0.0, 1.0), rng) == 0
    assert ground_colour(WHITE, rng) == 1
    assert ground_colour((0.0, 1.0, 1.0, 1.0), rng) == 1
    n = 4000
    black = sum(ground_colour((0.0, 0.0, 1.0, 1.0), rng) == 0 for _ in range(n))
    assert within(black, n / 2, math.sqrt(n / 4))


# --------------------------------------------------------------------------- DMVD


def test_exp_ticks_mean_and_floor():
    rng = random.Random(2)
    n = 5000
    mean = sum(exp_ticks(rng, 100.0) for _ in range(n)) / n
    assert within(mean, 100.0, 100.0 / math.sqrt(n))
    assert exp_ticks(rng, 0.0) == 1
    assert min(exp_ticks(rng, 0.5) for _ in range(200)) >= 1


def test_dmvd_exploration_quality_is_time_share_of_own_colour():
    d = Dmvd(DmvdParams(), random.Random(3), TR, opinion=1)
    assert d.state == EXPLORE and not d.disseminating
    d.remaining = 20
    colours = [1] * 15 + [0] * 5
    results = [d.step(c, [(9, 0)]) for c in colours]
    assert results[:-1] == [False] * 19          # silent while exploring
    assert results[-1] is True                    # starts disseminating
    assert d.state == DISSEMINATE
    assert d.quality == pytest.approx(0.75)
    assert d.opinion == 1                         # exploring never votes


def test_dmvd_quality_floor_of_reference_code():
    d = Dmvd(DmvdParams(quality_floor=True), random.Random(3), TR, opinion=1)
    d.remaining = 10
    for _ in range(10):
        d.step(0, [])
    assert d.quality == pytest.approx(1 / 10)
    d = Dmvd(DmvdParams(), random.Random(3), TR, opinion=1)
    d.remaining = 10
    for _ in range(10):
        d.step(0, [])
    assert d.quality == 0.0


def test_dmvd_exploration_lasts_exp_sigma():
    rng = random.Random(4)
    n = 3000
    total = 0
    for _ in range(n):
        d = Dmvd(DmvdParams(), rng, TR, opinion=0)
        ticks = 0
        while True:
            ticks += 1
            if d.step(0, []):
                break
        total += ticks
    assert within(total / n, 10.0 * TR, 10.0 * TR / math.sqrt(n))


def test_dmvd_dissemination_lasts_exp_quality_times_g():
    rng = random.Random(5)
    n = 3000
    total = 0
    for _ in range(n):
        d = Dmvd(DmvdParams(), rng, TR, opinion=1)
        d.remaining = 10
        for c in [1] * 5 + [0] * 5:              # quality 0.5
            d.step(c, [])
        assert d.disseminating
        ticks = 1                                 # the switching tick broadcasts already
        while d.step(1, []):
            ticks += 1
        total += ticks
    # Exp(0.5 * 10 s) = 50 ticks, counted from the switching tick
    assert within(total / n, 50.0, 50.0 / math.sqrt(n))


def _into_dissemination(d: Dmvd, ticks: int):
    d.remaining = 1
    assert d.step(d.opinion, [])
    d.remaining = ticks


def _vote_share(params: DmvdParams, own: int, script, trials=3000, seed=6):
    """Share of trials ending with opinion 1 after hearing ``script`` (a list
    of per-tick neighbour lists) while disseminating."""
    rng = random.Random(seed)
    white = 0
    for _ in range(trials):
        d = Dmvd(params, rng, TR, opinion=own)
        _into_dissemination(d, len(script))
        for heard in script:
            d.step(1, heard)
        assert d.state == EXPLORE                 # voted and restarted
        white += d.opinion
    return white / trials


def test_vote_random_neighbour_adopts_the_only_neighbour():
    p = DmvdParams(voter_rule="random-neighbour")
    assert _vote_share(p, 0, [[(5, 1)], [], [(5, 1)]], trials=200) == 1.0
    assert _vote_share(p, 1, [[(5, 0)]], trials=200) == 0.0


def test_vote_without_neighbours_keeps_opinion():
    for rule in ("random-neighbour", "two-neighbours"):
        p = DmvdParams(voter_rule=rule)
        assert _vote_share(p, 0, [[], [], []], trials=200) == 0.0
        assert _vote_share(p, 1, [[]], trials=200) == 1.0


def test_vote_random_neighbour_is_uniform_over_distinct_neighbours():
    p = DmvdParams(voter_rule="random-neighbour")
    n = 3000
    # three white neighbours, one black: P(white) = 3/4, whatever the own opinion
    share = _vote_share(p, 0, [[(1, 1), (2, 1)], [(3, 1), (4, 0)]], trials=n)
    assert within(share, 0.75, math.sqrt(0.75 * 0.25 / n))
    # one neighbour heard ten times counts once: P(white) = 1/2
    script = [[(7, 1)]] * 10 + [[(8, 0)]]
    share = _vote_share(p, 0, script, trials=n)
    assert within(share, 0.5, math.sqrt(0.25 / n))


def test_vote_two_neighbours_rule_of_reference_code():
    p = DmvdParams(voter_rule="two-neighbours")
    n = 3000
    # two white neighbours and self black: uniform over {n1, n2, self} -> 2/3 white
    share = _vote_share(p, 0, [[(5, 1)], [(6, 1)]], trials=n)
    assert within(share, 2 / 3, math.sqrt(2 / 9 / n))
    # only the last two distinct neighbours count: 5 is forgotten -> {6:1, 7:0, self:0}
    share = _vote_share(p, 0, [[(5, 1)], [(6, 1)], [(7, 0)]], trials=n)
    assert within(share, 1 / 3, math.sqrt(2 / 9 / n))
    # repeating a neighbour does not make it two neighbours
    share = _vote_share(p, 0, [[(5, 1)], [(5, 1)], [(5, 1)]], trials=n)
    assert within(share, 0.5, math.sqrt(0.25 / n))           # one disagreeing: coin flip
    assert _vote_share(p, 1, [[(5, 1)], [(5, 1)]], trials=200) == 1.0   # one agreeing: keep


def test_swarm_controller_broadcasts_id_opinion_only_while_disseminating():
    ctrl = SwarmController(4, ControllerParams(), random.Random(8), 1)
    seen_diss = seen_expl = 0
    for t in range(20000):
        out = ctrl.step(sense(t), [])
        assert out.telemetry.role == ROLE_DM and out.telemetry.opinion == 1
        assert abs(out.command[0]) <= 0.32 and abs(out.command[1]) <= 0.32
        if out.broadcast is None:
            seen_expl += 1
            assert not ctrl.dmvd.disseminating
        else:
            seen_diss += 1
            assert out.broadcast == {"o": 1, "d": 1}
            assert ctrl.dmvd.disseminating
    # white floor, white opinion: quality 1, so Exp(10 s) each way
    assert 0.35 < seen_diss / 20000 < 0.65


def test_swarm_controller_adopts_heard_opinion():
    ctrl = SwarmController(4, ControllerParams(), random.Random(9), 0)
    msg = (17, 0.5, 0.1, {"o": 1, "d": 1})
    not_diss = (18, 0.5, 0.1, {"o": 0})       # not disseminating: not a vote
    assert disseminated([msg, not_diss]) == [(17, 1)]
    for t in range(2000):
        ctrl.step(sense(t, BLACK), [msg, not_diss])
        if ctrl.opinion == 1:
            break
    assert ctrl.opinion == 1
    # the same with a Received named tuple
    assert disseminated([Received(3, 0.2, 0.0, {"o": 0, "d": 1})]) == [(3, 0)]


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
    p = DistributedParams()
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
    c = Confidence(DistributedParams(), TR)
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
        _into_dissemination(m.dmvd, 3)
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
    c = dist_ctrl(rid=3, opinion=opinion, seed=seed,
                  params=ControllerParams(distributed=DistributedParams(alpha_update=update)))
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


# --------------------------------------------------------------------------- random walk


def proximity_with(readings: dict):
    prox = [0.0] * 24
    for i, v in readings.items():
        prox[i] = v
    return tuple(prox)


def sensor_towards(angle_deg):
    """Index of the proximity sensor closest to ``angle_deg`` (body frame)."""
    target = math.radians(angle_deg)
    return min(range(24), key=lambda i: abs(math.remainder(PROXIMITY_ANGLES[i] - target,
                                                           2 * math.pi)))


def test_walk_never_exceeds_max_speed():
    rng = random.Random(10)
    w = RandomWalk(WalkParams(), rng, TR)
    for _ in range(20000):
        prox = tuple(rng.random() if rng.random() < 0.2 else 0.0 for _ in range(24))
        left, right = w.step(prox)
        assert abs(left) <= 0.32 + 1e-12 and abs(right) <= 0.32 + 1e-12


def test_walk_free_is_straight_at_full_speed_or_rotating_in_place():
    w = RandomWalk(WalkParams(), random.Random(11), TR)
    for _ in range(5000):
        left, right = w.step(NO_OBSTACLE)
        assert (left, right) in ((0.32, 0.32), (-0.32, 0.32), (0.32, -0.32))


def test_walk_durations_straight_exp40_rotate_u45():
    w = RandomWalk(WalkParams(), random.Random(12), TR)
    segments = []
    kind, length = None, 0
    for _ in range(400000):
        left, right = w.step(NO_OBSTACLE)
        k = "straight" if left == right else "rotate"
        if k == kind:
            length += 1
        else:
            if kind is not None:
                segments.append((kind, length))
            kind, length = k, 1
    segments = segments[1:]                        # the first one is cut
    straight = [n for k, n in segments if k == "straight"]
    rotate = [n for k, n in segments if k == "rotate"]
    assert max(rotate) <= 45 and min(rotate) >= 1
    # int(U(0, 45)) ticks given > 0: mean 22.5
    assert within(sum(rotate) / len(rotate), 22.5, 13.0 / math.sqrt(len(rotate)))
    # Exp(400 ticks); a zero-length rotation (1 in 45) merges two straights
    mean_straight = sum(straight) / len(straight)
    assert within(mean_straight, 400 * 45 / 44, 420 / math.sqrt(len(straight)))


def test_walk_rotates_both_ways():
    w = RandomWalk(WalkParams(), random.Random(13), TR)
    seen = set()
    for _ in range(50000):
        seen.add(w.step(NO_OBSTACLE))
    assert (-0.32, 0.32) in seen and (0.32, -0.32) in seen


def straight_walk(seed=14):
    w = RandomWalk(WalkParams(), random.Random(seed), TR)
    w.remaining = 10**6                            # stay in the straight state
    return w


@pytest.mark.parametrize("obstacle_deg", [-60, -30, -10, 10, 30, 60, 90, -90])
def test_avoidance_turns_away_from_obstacle(obstacle_deg):
    w = straight_walk()
    i = sensor_towards(obstacle_deg)
    left, right = w.step(proximity_with({i: 0.8}))
    if obstacle_deg > 0:                            # obstacle on the left: turn right
        assert left > right
    else:                                           # on the right: turn left
        assert right > left


def test_avoidance_turn_away_rotates_heading_off_the_obstacle():
    # integrate the wheel commands: the heading must move away from the obstacle
    for obstacle_deg in (20, -20, 50, -50):
        w = straight_walk()
        heading = 0.0
        base = BodyParams().wheel_base
        for _ in range(5):
            rel = obstacle_deg - math.degrees(heading)
            left, right = w.step(proximity_with({sensor_towards(rel): 0.7}))
            heading += (right - left) / base * 0.1
        assert abs(obstacle_deg - math.degrees(heading)) > abs(obstacle_deg) + 20


def test_avoidance_ignores_obstacle_behind_and_weak_echo_ahead():
    w = straight_walk()
    assert w.step(proximity_with({sensor_towards(180): 0.9})) == (0.32, 0.32)
    w = straight_walk()
    # symmetric weak echo straight ahead: sum within +-5 deg and shorter than 0.1
    assert w.step(proximity_with({0: 0.04, 23: 0.04})) == (0.32, 0.32)
    w = straight_walk()
    assert w.step(proximity_with({0: 0.4, 23: 0.4})) != (0.32, 0.32)
