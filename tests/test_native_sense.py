"""The compiled sensing, neighbour pairs and radio (world/csrc/sense.c) against
the numpy code they replace, bit for bit: the same pairs and distances, ground
codes, proximity rows and near robots, inboxes, random draws, and traces.

Each comparison runs the same call twice, once with the compiled module and
once with SUBCDM_PURE_PYTHON=1 (world/fast.py reads it at call time)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from subcdm.core.config import build
from subcdm.core.messages import NOTHING_NEAR, Sense
from subcdm.core.params import CommParams, PROXIMITY_ANGLES
from subcdm.orchestrator.running.inprocess import InProcessEngine
from subcdm.world import fast, sensors
from subcdm.world.floor import Floor
from subcdm.world.rangegate import route
from subcdm.world.spatial import pairs_within
from subcdm.world.world import World

pytestmark = pytest.mark.skipif(not fast.built(), reason="subcdm.world._native is not built")

RADIUS, REACH, SIZE = 0.085, 0.1, 4.0
NEAR = 2 * RADIUS + REACH


@pytest.fixture
def both(monkeypatch):
    """both(f, *args) -> (f(*args) compiled, f(*args) pure Python)."""
    def run(f, *args, **kw):
        monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
        assert fast.native() is not None
        c = f(*args, **kw)
        monkeypatch.setenv("SUBCDM_PURE_PYTHON", "1")
        assert fast.native() is None
        p = f(*args, **kw)
        monkeypatch.delenv("SUBCDM_PURE_PYTHON")
        return c, p
    return run


def same_bits(x, y) -> bool:
    """Equal float64 arrays, bit for bit (signed zeros and NaNs included)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return x.shape == y.shape and np.array_equal(x.view(np.int64), y.view(np.int64))


def canonical(pairs, n):
    """Pairs (a, b, d) sorted by (a, b), whatever order they came in."""
    a, b, d = (np.asarray(v) for v in pairs)
    assert np.all(a < b)
    srt = np.argsort(a * max(n, 1) + b, kind="stable")
    return a[srt], b[srt], d[srt]


def assert_same_pairs(c, p, n):
    (ca, cb, cd), (pa, pb, pd) = canonical(c, n), canonical(p, n)
    assert np.array_equal(ca, pa) and np.array_equal(cb, pb)
    assert same_bits(cd, pd)


def brute_pairs(xy, radius):
    """The definition: every pair with np.hypot(dx, dy) <= radius."""
    n = len(xy)
    i, j = np.triu_indices(n, 1)
    d = np.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1])
    keep = d <= radius
    return i[keep], j[keep], d[keep]


def random_poses(n, size, seed, margin=0.0):
    g = np.random.default_rng(seed)
    xy = g.uniform(-margin, size + margin, (n, 2))
    th = g.uniform(-math.pi, math.pi, (n, 1))
    return np.ascontiguousarray(np.hstack((xy, th)))


def adversarial_poses(size=SIZE, radius=RADIUS, reach=REACH):
    """Touching, overlapping, duplicated and exactly-at-range robots, on, next
    to and beyond the walls, thetas at +-pi, 0 and +-pi/2."""
    pi = math.pi
    rows = [
        (1.0, 1.0, pi), (1.0 + 2 * radius, 1.0, -pi),         # touching
        (2.0, 2.0, 0.0), (2.0 + radius / 2, 2.0, pi / 2),     # overlapping
        (2.0, 2.0, -pi / 2),                                  # duplicated position
        (3.0, 1.0, 0.0), (3.0, 1.0 + NEAR, pi),               # exactly 2 r + reach apart
        (0.0, 2.0, pi), (size, 2.0, 0.0), (2.0, 0.0, -pi / 2), (2.0, size, pi / 2),  # on walls
        (-0.05, 3.0, 0.0), (size + 0.3, 3.0, pi), (1.5, -1.0, 1.0),                  # beyond
        (radius, 3.5, pi), (radius + reach, 0.7, -pi),        # just touching a wall's reach
        (radius + reach + 1e-6, 1.7, pi), (size - radius - reach - 1e-6, 1.2, 0.0),
        (0.0, 0.0, pi / 4), (size, size, -3 * pi / 4),        # corners
        (1.2, 3.0, 0.5), (1.2 + NEAR * 0.6, 3.0 + NEAR * 0.8, -0.5),
        (0.4, 0.4, 0.0), (0.4, 0.4 + 1.0, 0.0), (0.4 + 1.0, 0.4, pi),  # exactly 1 m apart
    ]
    return np.array(rows, dtype=np.float64)


# ------------------------------------------------------------------ pairs


@pytest.mark.parametrize("n,radius,seed", [(0, 1.0, 0), (1, 1.0, 0), (2, 1.0, 1), (2, 0.1, 1),
                                           (50, 0.5, 2), (300, 1.0, 3), (1000, 0.27, 4),
                                           (1000, 1.0, 5), (1000, 3.0, 6)])
def test_pairs_random(both, n, radius, seed):
    xy = random_poses(n, 8.0 * math.sqrt(max(n, 1) / 100), seed, margin=0.5)[:, :2]
    c, p = both(pairs_within, xy, radius)
    assert_same_pairs(c, p, n)
    # and ordered as pairs_within orders them
    for u, v in zip(c, p):
        assert same_bits(u, v)


def test_pairs_exact_distances_duplicates_and_sparse(both):
    grid = np.array([(0.25 * i, 0.25 * j) for i in range(-4, 9) for j in range(-3, 7)])
    cases = [
        (grid, 0.5), (grid, 0.25), (grid, 0.75),              # many pairs at exactly R
        (np.zeros((40, 2)), 1.0),                             # all in one place
        (np.array([[0.0, 0.0], [0.3, 0.4], [0.6, 0.8], [-0.3, -0.4]]), 0.5),  # 3-4-5
        (np.array([[1e4, -1e4], [-1e4, 1e4], [0.0, 0.0], [0.5, 0.0], [1e4, -1e4 + 1]]), 1.0),
        (np.repeat(random_poses(30, 2.0, 9)[:, :2], 3, axis=0), 0.3),  # each point 3 times
        (1e7 + 1e-3 * grid, 0.5e-3),                         # far out, cells of a few ulps
    ]
    for xy, radius in cases:
        c, p = both(pairs_within, xy, radius)
        assert_same_pairs(c, p, len(xy))
        assert_same_pairs(c, brute_pairs(xy, radius), len(xy))


def test_pairs_radius_zero_and_subnormal_gaps():
    nat = fast.native()
    xy = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0 + 5e-324], [2.0, 2.0], [2.0, 2.0]])
    for radius in (0.0, 5e-324, 1e-300):
        a, b, d = nat.pairs_within(np.ascontiguousarray(xy), radius)
        got = (np.frombuffer(a, np.int64), np.frombuffer(b, np.int64), np.frombuffer(d))
        assert_same_pairs(got, brute_pairs(xy, radius), len(xy))


def fresh_neighbours(world):
    """world.neighbours() computed again (not the tick's cached pairs)."""
    world._pairs_of = None
    return world.neighbours()


def test_pairs_of_extreme_and_non_finite_points():
    """Points spread over the whole float range, infinities and NaNs: every
    pair of finite points within the radius (NaN and infinite points pair with
    nothing), and no crash (the numpy search cannot take these)."""
    nat = fast.native()
    xy = np.array([[1e308, -1e308], [-1e308, 1e308], [0.0, 0.0], [0.5, 0.0], [np.inf, 0.0],
                   [np.nan, 0.0], [0.0, np.nan], [-np.inf, -np.inf], [1e308, -1e308], [0.2, 0.3]])
    for radius in (1.0, 1e300, np.inf):
        a, b, d = nat.pairs_within(np.ascontiguousarray(xy), radius)
        got = (np.frombuffer(a, np.int64), np.frombuffer(b, np.int64), np.frombuffer(d))
        with np.errstate(invalid="ignore", over="ignore"):
            want = brute_pairs(xy, radius)
        assert_same_pairs(got, want, len(xy))


def test_world_neighbours_match_the_verlet_list(both):
    cfg = build({"robots": 200, "seed": 4, "arena": {"size": 8.0}})
    world = World.of_run(cfg)
    g = np.random.default_rng(1)
    for _ in range(30):     # the Verlet list re-measures and rebuilds along the way
        assert_same_pairs(*both(fresh_neighbours, world), cfg.robots)
        world.step([tuple(g.uniform(-0.3, 0.3, 2)) for _ in world.ids])


# ------------------------------------------------------------------ ground


def test_proximity_angles_are_the_c_ones():
    # the C computes them as math.radians does: (7.5 + 15 k) * (pi / 180)
    assert all(a == (7.5 + 15.0 * k) * (math.pi / 180.0) for k, a in enumerate(PROXIMITY_ANGLES))


def floor_of(size=SIZE, tile=0.2, black=0.44, seed=3):
    return Floor(size, tile, black, np.random.default_rng(seed))


def pure_codes(poses, floor):
    return floor.white_bits(sensors._sensor_xy(poses)) @ sensors._CODE_WEIGHTS


def native_codes(poses, floor):
    out = fast.native().ground_codes(np.ascontiguousarray(poses), floor._white_bits,
                                     floor.tile, floor.cells)
    return np.frombuffer(out, dtype=np.int64)


@pytest.mark.parametrize("n,seed", [(0, 0), (1, 1), (2, 2), (1000, 3)])
def test_ground_codes_random(n, seed):
    floor = floor_of()
    poses = random_poses(n, SIZE, seed, margin=0.3)
    assert np.array_equal(native_codes(poses, floor), pure_codes(poses, floor))


def test_ground_codes_on_tile_edges_and_walls():
    floor = floor_of(size=2.0, tile=0.2)
    g = np.random.default_rng(7)
    # sensor centres land on tile boundaries, walls and beyond
    xs = np.concatenate((np.arange(-0.4, 2.41, 0.1), [0.063, 0.2 - 0.063, 2.0 - 0.063, 1e9, -1e9]))
    th = np.array([0.0, math.pi, -math.pi, math.pi / 2, -math.pi / 2, 1e-17, -0.0])
    poses = np.array([(x, y, t) for x in xs for y in xs[::3] for t in th]
                     + [tuple(v) for v in g.uniform(-0.5, 2.5, (500, 3))])
    assert np.array_equal(native_codes(poses, floor), pure_codes(poses, floor))


@pytest.mark.parametrize("p", [0.0, 0.1, 0.5])
def test_ground_readings_draws(both, p):
    floor = floor_of()
    poses = random_poses(500, SIZE, 11, margin=0.1)
    def readings():     # and the stream's next number: the same draws were taken
        rng = np.random.default_rng(5)
        return sensors.ground_readings(poses, floor, p, rng), rng.random()
    (c, after_c), (pure, after_p) = both(readings)
    assert c == pure and after_c == after_p
    assert all(x is y for x, y in zip(c, pure))          # the shared pattern tuples


# ------------------------------------------------------------------ proximity


def assert_same_rows(c, p):
    (cb, cn), (pb, pn) = c, p
    assert same_bits(cb, pb)
    assert np.array_equal(cn, pn) and cn.dtype.kind == pn.dtype.kind == "i"


@pytest.mark.parametrize("n,seed,size", [(0, 0, SIZE), (1, 1, 0.4), (2, 2, 0.6), (100, 3, 2.0),
                                         (1000, 4, 8.0), (1000, 5, 25.0)])
def test_proximity_random(both, n, seed, size):
    poses = random_poses(n, size, seed, margin=0.1)
    pairs = both(pairs_within, poses[:, :2], 1.0)[1]       # the World's, within some R >= near
    assert_same_rows(*both(sensors.proximity_rows, poses, RADIUS, REACH, size, pairs))
    assert_same_rows(*both(sensors.proximity_rows, poses, RADIUS, REACH, size))


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning",
                            "ignore:invalid value:RuntimeWarning")   # numpy's 0 / 0 at reach 0
def test_proximity_adversarial(both):
    poses = adversarial_poses()
    for R in (NEAR, 1.0):
        pairs = both(pairs_within, poses[:, :2], R)[1]
        c, p = both(sensors.proximity_rows, poses, RADIUS, REACH, SIZE, pairs)
        assert_same_rows(c, p)
        assert 0 < len(c[1]) < len(poses) and np.any(c[0] == 1.0)
    # a pile of duplicated, overlapping robots, and reach 0 (NaN rows: 0 / 0)
    pile = np.repeat(adversarial_poses()[:6], 4, axis=0)
    for reach in (REACH, 0.0):
        assert_same_rows(*both(sensors.proximity_rows, pile, RADIUS, reach, SIZE))


def readings_afresh(world):
    fresh_neighbours(world)
    return world._readings()


def test_proximity_rays_near_tangent_and_wall_reach(both):
    """The compiled code evaluates only the rays that may see something (an
    angular window with a margin): rays just inside and outside tangency to a
    disc, and just reaching or missing a wall, read the same."""
    g = np.random.default_rng(17)
    rows = []
    for k in range(48):
        phi = PROXIMITY_ANGLES[k % 24] + g.uniform(-0.5, 0.5)
        th = g.uniform(-math.pi, math.pi)
        p = np.array([2.0, 2.0])
        dist = g.uniform(1.01 * RADIUS, NEAR)
        for off in (-1e-7, -1e-12, 0.0, 1e-12, 1e-7):       # around tangency of ray k
            ang = th + phi + math.asin(min(1.0, RADIUS / dist)) + off
            q = p + dist * np.array([math.cos(ang), math.sin(ang)])
            rows += [(p[0], p[1], th + phi - PROXIMITY_ANGLES[k % 24]), (q[0], q[1], th)]
    L = RADIUS + REACH
    for k in range(48):                                      # rays just reaching a wall
        th = g.uniform(-math.pi, math.pi)
        ang = th + PROXIMITY_ANGLES[k % 24]
        for off in (-1e-9, 0.0, 1e-9):
            x = -L * math.cos(ang) + off if math.cos(ang) < 0 else SIZE - L * math.cos(ang) + off
            rows.append((x, 2.0 + 0.01 * k, th))
    poses = np.array(rows)
    pairs = both(pairs_within, poses[:, :2], NEAR)[1]
    c, p = both(sensors.proximity_rows, poses, RADIUS, REACH, SIZE, pairs)
    assert_same_rows(c, p)
    assert np.count_nonzero(c[0]) > 100
    # each pair alone (a pile above mixes many rays of many robots)
    for i in range(0, 48 * 5 * 2, 2):
        two = poses[i:i + 2]
        assert_same_rows(*both(sensors.proximity_rows, two, RADIUS, REACH, SIZE))


def test_proximity_lists_are_the_worlds(both):
    cfg = build({"robots": 100, "seed": 2, "arena": {"size": 3.0}})
    world = World.of_run(cfg)
    g = np.random.default_rng(1)
    for _ in range(20):
        (gc, rc, nc), (gp, rp, np_) = both(readings_afresh, world)
        assert gc == gp and rc == rp and nc == np_
        assert [k for k, _ in nc] == sorted(k for k, _ in nc)
        assert all(rc[k] is row for k, row in nc)
        assert all(r is NOTHING_NEAR for k, r in enumerate(rc) if k not in dict(nc))
        sc, sp = both(lambda: (fresh_neighbours(world), world.sense(7))[1])
        assert sc == sp and all(type(x) is type(y) is Sense for x, y in zip(sc, sp))
        world.step([tuple(g.uniform(-0.3, 0.3, 2)) for _ in world.ids])


# ------------------------------------------------------------------ radio


def inbox_bits(inboxes):
    """Inboxes with floats as their bits and payloads by identity: equal only
    if identical, key order included."""
    return [(r, [(s, d.hex(), math.copysign(1.0, b), b.hex(), id(p)) for s, d, b, p in box])
            for r, box in inboxes.items()]


def route_both(both, tick, ids, poses, out, comm, seed=0, muted=frozenset(), **kw):
    def routed():       # and the stream's next number: the same draws were taken
        rng = np.random.default_rng(seed)
        return route(tick, ids, poses, out, comm, rng, muted, **kw), rng.random()
    (c, after_c), (p, after_p) = both(routed)
    assert inbox_bits(c) == inbox_bits(p) and after_c == after_p
    return c


@pytest.mark.parametrize("n,seed", [(0, 0), (1, 1), (2, 2), (100, 3), (1000, 4)])
@pytest.mark.parametrize("drop", [0.0, 0.3])
def test_route_random(both, n, seed, drop):
    size = 8.0 * math.sqrt(max(n, 1) / 100)
    poses = random_poses(n, size, seed, margin=0.2)
    ids = list(range(n))
    out = {i: {"from": i} for i in ids if i % 5}
    comm = CommParams(drop=drop)
    route_both(both, 0, ids, poses, out, comm, seed)
    pairs = both(pairs_within, poses[:, :2], 1.27)[1]
    route_both(both, 0, ids, poses, out, comm, seed, pairs=pairs, pairs_range=1.27)
    route_both(both, 0, ids, poses, out, comm, seed, pairs=pairs, pairs_range=1.27,
               by_index=True)
    route_both(both, 0, ids, poses, out, comm, seed, muted=frozenset(ids[::7]))


def test_route_adversarial(both):
    poses = adversarial_poses()
    n = len(poses)
    ids = list(range(n))
    out = {i: {"from": i} for i in ids}
    # (not range 0: the numpy pairs_within cannot take a zero radius)
    for comm in (CommParams(), CommParams(range=NEAR), CommParams(range=0.01),
                 CommParams(drop=0.5), CommParams(drop=1.0), CommParams(period=3, drop=0.2)):
        for tick in (0, 1, 3):
            route_both(both, tick, ids, poses, out, comm, tick)
    # senders straight behind or ahead (atan2 at +-pi and 0, -0.0 offsets)
    line = np.array([(1.0, 1.0, math.pi), (0.5, 1.0, -math.pi), (1.5, 1.0, 0.0),
                     (1.0, 1.0, -0.0), (1.0, 1.5, math.pi / 2), (1.0, 0.5, -math.pi / 2)])
    route_both(both, 0, list(range(6)), line, {i: i for i in range(6)}, CommParams())
    # some silent (None), some muted, ids that are not indices
    odd = [int(v) for v in np.random.default_rng(3).permutation(200)[:n]]
    odd[:2] = [3, 42]
    out = {rid: (None if k % 4 == 0 else {"k": k}) for k, rid in enumerate(odd)}
    for drop in (0.0, 0.4):
        route_both(both, 0, odd, poses, out, CommParams(drop=drop), 1, muted=frozenset({3, 42}))
    # nobody sends; everyone muted
    route_both(both, 0, ids, poses, {}, CommParams())
    route_both(both, 0, ids, poses, {i: 1 for i in ids}, CommParams(), muted=frozenset(ids))


def test_route_bearings_wrap_as_numpy(both):
    """(atan2 - theta + pi) % (2 pi) - pi with numpy's remainder: exact
    multiples of pi, thetas far outside [-pi, pi], senders on the axes."""
    pi = math.pi
    thetas = [0.0, -0.0, pi, -pi, 2 * pi, -2 * pi, 3 * pi, -3 * pi, 20.0, -20.0, 1e3, pi / 2]
    g = np.random.default_rng(23)
    rows = []
    for th in thetas + list(g.uniform(-40.0, 40.0, 30)):
        rows.append((2.0, 2.0, th))
        for dx, dy in ((0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5), (0.3, -0.4)):
            rows.append((2.0 + dx, 2.0 + dy, g.uniform(-pi, pi)))
    poses = np.array(rows)
    ids = list(range(len(poses)))
    route_both(both, 0, ids, poses, {i: i for i in ids}, CommParams(range=0.6))


def test_route_pairs_range_too_short(both):
    poses = adversarial_poses()
    ids = list(range(len(poses)))
    pairs = pairs_within(poses[:, :2], 0.5)
    errors = []
    for mode in both(lambda: _error_of(route, 0, ids, poses, {0: 1}, CommParams(),
                                       np.random.default_rng(), pairs=pairs, pairs_range=0.5)):
        errors.append(mode)
    assert errors[0] == errors[1] and "cannot serve" in errors[0]


def _error_of(f, *args, **kw):
    try:
        f(*args, **kw)
    except ValueError as exc:
        return str(exc)
    return None


# ------------------------------------------------------------------ traces


def trace_of(cfg):
    return InProcessEngine(cfg).run()["trace_sha256"]


def _config(strategy, **extra):
    spec = {"strategy": strategy, "robots": 30, "seed": 3, "black": 0.44, "max_time": 30.0,
            "arena": {"size": 4.4}, "decision": {"hold_s": 1000.0}}
    spec.update(extra)
    return build(spec)


@pytest.mark.parametrize("strategy", ["swarm", "leader", "distributed"])
def test_trace_same_with_and_without_the_compiled_path(both, strategy):
    cfg = _config(strategy, noise={"ground": 0.1}, comm={"drop": 0.2})
    c, p = both(trace_of, cfg)
    assert c == p


@pytest.mark.parametrize("strategy,scenario", [("swarm", "crash"), ("leader", "faulty-robots"),
                                               ("distributed", "comm-reduced")])
def test_trace_same_with_muted_robots_and_period(both, strategy, scenario):
    from subcdm.orchestrator.experiments.scenarios import apply_scenario
    # 70 s: past the crash at 60 s and its respawns at 65 s
    cfg = apply_scenario(_config(strategy, max_time=70.0), scenario)
    c, p = both(trace_of, cfg)
    assert c == p


@pytest.mark.slow
@pytest.mark.parametrize("case", ["swarm/crash", "leader/faulty-robots",
                                  "distributed/comm-reduced"])
def test_trace_same_reference_scenarios(both, case):
    from test_reference_traces import reference_config
    c, p = both(trace_of, reference_config(case))
    assert c == p
