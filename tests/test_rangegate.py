"""The 1 m range-and-bearing medium (world/rangegate.route) and the grid
neighbour search it stands on (world/spatial.pairs_within)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from subcdm.core.params import CommParams
from subcdm.world.rangegate import route
from subcdm.world.spatial import pairs_within

COMM = CommParams()


def rng(seed=0):
    return np.random.default_rng(seed)


def poses_of(*xyt):
    return np.array(xyt, dtype=np.float64).reshape(-1, 3)


def everyone_sends(ids):
    return {rid: {"from": rid} for rid in ids}


def deliveries(inboxes):
    """Set of (sender, receiver) pairs."""
    return {(m[0], r) for r, msgs in inboxes.items() for m in msgs}


# --------------------------------------------------------------------------- range


@pytest.mark.parametrize("dist,delivered", [(0.999, True), (1.0, True), (1.001, False),
                                            (0.5, True), (2.5, False)])
def test_range_boundary(dist, delivered):
    ids = [0, 1]
    poses = poses_of((3.0, 3.0, 0.0), (3.0 + dist, 3.0, 0.0))
    inb = route(0, ids, poses, everyone_sends(ids), COMM, rng())
    assert set(inb) == {0, 1}
    if delivered:
        assert deliveries(inb) == {(0, 1), (1, 0)}
        assert inb[1][0][1] == pytest.approx(dist)
    else:
        assert deliveries(inb) == set()


def test_range_boundary_diagonal_and_other_range():
    d = 0.999 / math.sqrt(2)
    ids = [0, 1, 2]
    poses = poses_of((1.0, 1.0, 0.0), (1.0 + d, 1.0 + d, 0.0), (1.0 - 0.708, 1.0 - 0.708, 0.0))
    inb = route(0, ids, poses, everyone_sends(ids), COMM, rng())
    assert (0, 1) in deliveries(inb) and (0, 2) not in deliveries(inb)   # 1.0013 m
    short = CommParams(range=0.3)
    poses = poses_of((1.0, 1.0, 0.0), (1.299, 1.0, 0.0), (1.0, 0.699, 0.0))
    assert deliveries(route(0, ids, poses, everyone_sends(ids), short, rng())) == {(0, 1), (1, 0)}


def test_never_to_self_and_silent_robots_send_nothing():
    ids = [0, 1, 2]
    poses = poses_of((1.0, 1.0, 0.0), (1.2, 1.0, 0.0), (1.0, 1.3, 0.0))
    inb = route(0, ids, poses, {0: {"x": 1}, 1: None}, COMM, rng())
    assert deliveries(inb) == {(0, 1), (0, 2)}
    assert inb[0] == []
    alone = route(0, [5], poses_of((1.0, 1.0, 0.0)), {5: {"x": 1}}, COMM, rng())
    assert alone == {5: []}


def test_payload_range_bearing_and_order():
    ids = [10, 3, 7, 42]
    poses = poses_of((4.0, 4.0, 0.0), (4.3, 4.0, 0.0), (4.0, 4.6, 0.0), (4.1, 4.1, 0.0))
    out = {rid: {"id": rid, "o": rid % 2} for rid in ids}
    inb = route(0, ids, poses, out, COMM, rng())
    for r, msgs in inb.items():
        senders = [m[0] for m in msgs]
        assert senders == sorted(senders)                  # sorted by sender id
        assert r not in senders
        assert len(msgs) == 3
        for sender, rng_, bearing, payload in msgs:
            assert payload is out[sender]                  # passed through unchanged
            a, b = poses[ids.index(sender)], poses[ids.index(r)]
            assert rng_ == pytest.approx(math.hypot(a[0] - b[0], a[1] - b[1]))


@pytest.mark.parametrize("theta", [0.0, math.pi / 2, -2.0, math.pi, 3.0])
def test_bearing_is_in_the_receivers_frame(theta):
    ids = [0, 1, 2, 3]
    rx = (4.0, 4.0, theta)
    poses = poses_of(rx, (4.5, 4.0, 1.0), (4.0, 4.5, -1.0), (3.6, 3.6, 0.3))
    inb = route(0, ids, poses, {1: {}, 2: {}, 3: {}}, COMM, rng())
    by_sender = {m[0]: m for m in inb[0]}
    for sender, world_angle in ((1, 0.0), (2, math.pi / 2), (3, -3 * math.pi / 4)):
        bearing = by_sender[sender][2]
        assert -math.pi <= bearing < math.pi
        expected = math.remainder(world_angle - theta, 2 * math.pi)
        assert math.isclose(math.cos(bearing), math.cos(expected), abs_tol=1e-9)
        assert math.isclose(math.sin(bearing), math.sin(expected), abs_tol=1e-9)
        # the receiver can point at the sender with its own heading + bearing
        direction = theta + bearing
        dx, dy = poses[sender, 0] - rx[0], poses[sender, 1] - rx[1]
        assert math.hypot(dx, dy) * math.cos(direction) == pytest.approx(dx)
        assert math.hypot(dx, dy) * math.sin(direction) == pytest.approx(dy)


def test_symmetry_on_random_swarm():
    r = rng(4)
    n = 150
    ids = list(range(n))
    poses = np.column_stack([r.uniform(0, 8, n), r.uniform(0, 8, n), r.uniform(-3, 3, n)])
    inb = route(0, ids, poses, everyone_sends(ids), COMM, rng())
    pairs = deliveries(inb)
    assert pairs
    for s, t in pairs:
        assert (t, s) in pairs
    ranges = {(m[0], rcv): m[1] for rcv, msgs in inb.items() for m in msgs}
    for (s, t), d in ranges.items():
        assert ranges[(t, s)] == pytest.approx(d)
    # and exactly the brute-force neighbours
    expected = {(i, j) for i in ids for j in ids if i != j
                and math.hypot(*(poses[i, :2] - poses[j, :2])) <= 1.0}
    assert pairs == expected


# --------------------------------------------------------------------------- reduced communication


def cluster(n, seed=1, spread=0.6):
    r = rng(seed)
    ids = list(range(n))
    poses = np.column_stack([4 + r.uniform(0, spread, n), 4 + r.uniform(0, spread, n),
                             r.uniform(-3, 3, n)])
    return ids, poses


def test_drop_probability_statistics():
    ids, poses = cluster(20)                 # all within 0.85 m: 380 deliveries per tick
    full = len(deliveries(route(0, ids, poses, everyone_sends(ids), COMM, rng())))
    assert full == 20 * 19
    comm = CommParams(drop=0.3)
    gen = rng(7)
    got = 0
    ticks = 200
    for t in range(ticks):
        got += len(deliveries(route(t, ids, poses, everyone_sends(ids), comm, gen)))
    n = full * ticks
    sigma = math.sqrt(n * 0.3 * 0.7)
    assert abs(got - 0.7 * n) <= 4 * sigma, (got, 0.7 * n, sigma)
    # each delivery is its own draw: a sender reaches some receivers, not all or none
    inb = route(0, ids, poses, everyone_sends(ids), comm, rng(8))
    per_sender = [sum(1 for msgs in inb.values() for m in msgs if m[0] == s) for s in ids]
    assert any(0 < k < 19 for k in per_sender)


def test_drop_extremes():
    ids, poses = cluster(10)
    assert deliveries(route(0, ids, poses, everyone_sends(ids), CommParams(drop=1.0), rng())) == set()
    assert len(deliveries(route(0, ids, poses, everyone_sends(ids), CommParams(drop=0.0),
                                rng()))) == 90


def test_drops_are_seeded():
    ids, poses = cluster(15)
    comm = CommParams(drop=0.5)
    a = route(3, ids, poses, everyone_sends(ids), comm, rng(11))
    b = route(3, ids, poses, everyone_sends(ids), comm, rng(11))
    c = route(3, ids, poses, everyone_sends(ids), comm, rng(12))
    assert deliveries(a) == deliveries(b)
    assert deliveries(a) != deliveries(c)


def test_broadcast_period():
    ids, poses = cluster(5)
    comm = CommParams(period=3)
    for t in range(12):
        inb = route(t, ids, poses, everyone_sends(ids), comm, rng())
        n = len(deliveries(inb))
        assert set(inb) == set(ids)
        assert n == (20 if t % 3 == 0 else 0), t


def test_mute_set_neither_sends_nor_receives():
    ids, poses = cluster(6)
    muted = frozenset({2, 4})
    inb = route(0, ids, poses, everyone_sends(ids), COMM, rng(), muted)
    assert set(inb) == {0, 1, 3, 5}                 # muted robots get no inbox
    pairs = deliveries(inb)
    assert all(s not in muted and r not in muted for s, r in pairs)
    assert pairs == {(s, r) for s in (0, 1, 3, 5) for r in (0, 1, 3, 5) if s != r}
    # muting everyone but one: it hears nothing
    inb = route(0, ids, poses, everyone_sends(ids), COMM, rng(), frozenset({1, 2, 3, 4, 5}))
    assert inb == {0: []}


# --------------------------------------------------------------------------- spatial index


def brute_pairs(xy, radius):
    out = {}
    for i in range(len(xy)):
        for j in range(i + 1, len(xy)):
            d = math.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1])
            if d <= radius:
                out[(i, j)] = d
    return out


@pytest.mark.parametrize("n,radius,seed", [(200, 1.0, 1), (300, 0.37, 2), (50, 3.0, 3),
                                           (400, 0.1, 4), (2, 1.0, 5), (120, 0.95, 6)])
def test_pairs_within_matches_brute_force(n, radius, seed):
    r = rng(seed)
    xy = np.column_stack([r.uniform(0, 8, n), r.uniform(0, 8, n)])
    a, b, d = pairs_within(xy, radius)
    got = dict(zip(zip(a.tolist(), b.tolist()), d.tolist()))
    exp = brute_pairs(xy, radius)
    assert set(got) == set(exp)
    for k, v in exp.items():
        assert got[k] == pytest.approx(v)
    assert all(i < j for i, j in got)
    assert list(got) == sorted(got)                 # sorted by (i, j)


def test_pairs_within_clustered_negative_and_on_grid_lines():
    r = rng(9)
    xy = np.vstack([r.normal(0.0, 0.3, (150, 2)),               # around the origin
                    np.array([[k * 1.0, 2.0] for k in range(-3, 4)]),  # exactly on cell edges
                    np.array([[5.0, 5.0], [5.0, 5.0], [6.0, 5.0]])])  # duplicates, d == r
    for radius in (1.0, 0.25):
        a, b, d = pairs_within(xy, radius)
        got = set(zip(a.tolist(), b.tolist()))
        assert got == set(brute_pairs(xy, radius))


def test_pairs_within_small_inputs():
    for xy in (np.zeros((0, 2)), np.zeros((1, 2))):
        a, b, d = pairs_within(xy, 1.0)
        assert len(a) == len(b) == len(d) == 0
    a, b, d = pairs_within(np.array([[0.0, 0.0], [5.0, 5.0]]), 1.0)
    assert len(a) == 0
