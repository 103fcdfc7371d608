"""DMVD (exploration, dissemination, the voter rules), ground sensing and the swarm
controller, with scripted senses and inboxes (issue 2)."""

from __future__ import annotations

import math
import random

import pytest

from subcdm.agent.controllers.base import disseminated
from subcdm.agent.controllers.dmvd import DISSEMINATE, EXPLORE, Dmvd, ground_colour
from subcdm.agent.controllers.swarm import SwarmController
from subcdm.agent.controllers.walk import exp_ticks
from subcdm.core.messages import Received
from subcdm.core.params import ROLE_DM, ControllerParams, DmvdParams

from conftest import BLACK, TR, WHITE, into_dissemination, sense, within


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


def _vote_share(params: DmvdParams, own: int, script, trials=3000, seed=6):
    """Share of trials ending with opinion 1 after hearing ``script`` (a list
    of per-tick neighbour lists) while disseminating."""
    rng = random.Random(seed)
    white = 0
    for _ in range(trials):
        d = Dmvd(params, rng, TR, opinion=own)
        into_dissemination(d, len(script))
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


def test_dmmd_takes_the_majority_of_the_neighbours_heard_and_itself():
    p = DmvdParams(method="dmmd")
    # two white neighbours against its own black: white, always
    assert _vote_share(p, 0, [[(5, 1)], [(6, 1)]], trials=200) == 1.0
    # one neighbour heard ten times counts once: {7: 1, self: 1, 8: 0} -> white
    assert _vote_share(p, 1, [[(7, 1)]] * 10 + [[(8, 0)]], trials=200) == 1.0
    # the latest opinion of a neighbour counts: 5 said 1, then 0 -> {5: 0, self: 0}
    assert _vote_share(p, 0, [[(5, 1)], [(5, 0)]], trials=200) == 0.0
    # nobody heard: it keeps its opinion (no draw)
    assert _vote_share(p, 1, [[]], trials=200) == 1.0
    # a tie (one disagreeing neighbour and itself): a coin flip
    n = 3000
    share = _vote_share(p, 0, [[(5, 1)]], trials=n)
    assert within(share, 0.5, math.sqrt(0.25 / n))
    # under the reference code's voter rule too (DMMD counts every neighbour)
    q = DmvdParams(method="dmmd", voter_rule="two-neighbours")
    assert _vote_share(q, 0, [[(5, 1)], [(6, 1)], [(7, 1)]], trials=200) == 1.0
