"""World tests: floor, placement, pymunk physics (walls, contacts, speed cap)
and sensors (ground, perception noise, proximity), with real components."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from subcdm.core.params import GROUND_OFFSETS, PROXIMITY_ANGLES
from subcdm.core.config import build
from subcdm.orchestrator.running.inprocess import InProcessEngine
from subcdm.world import sensors
from subcdm.world.world import World, place_robots
from subcdm.world.floor import Floor
from subcdm.world.physics import Physics
from subcdm.world.spatial import pairs_within

SIZE = 8.0
R = 0.085          # robot radius
DT = 0.1
VMAX = 0.32


def physics():
    return Physics(SIZE, R, 1.6, 0.14, VMAX)


def min_pair_distance(poses):
    a, b, d = pairs_within(poses[:, :2], 4 * R)
    return float(d.min()) if len(d) else math.inf


def wall_excess(poses, radius=R, size=SIZE):
    """How far any robot's body reaches beyond the inner wall surface (m)."""
    xy = poses[:, :2]
    return float(max((radius - xy).max(), (xy - (size - radius)).max()))


# --------------------------------------------------------------------------- floor


@pytest.mark.parametrize("fraction", [0.0, 0.34, 0.3333, 0.44, 0.48, 0.5, 0.7, 1.0])
def test_black_tile_count_is_rounded_fraction(fraction):
    floor = Floor(SIZE, 0.2, fraction, np.random.default_rng(3))
    assert floor.black.shape == (40, 40)
    assert int(floor.black.sum()) == round(fraction * 1600)


def test_world_floor_uses_config_fraction_and_seed():
    w1 = World.of_run(build({"black": 0.34, "robots": 4, "seed": 1}))
    w2 = World.of_run(build({"black": 0.34, "robots": 4, "seed": 2}))
    w1b = World.of_run(build({"black": 0.34, "robots": 4, "seed": 1}))
    assert int(w1.floor.black.sum()) == int(w2.floor.black.sum()) == 544
    assert w1.floor.black_fraction == pytest.approx(0.34)
    assert (w1.floor.black == w1b.floor.black).all()
    assert (w1.floor.black != w2.floor.black).any()      # shuffled by the seed


def test_floor_rejects_bad_fraction():
    with pytest.raises(ValueError):
        Floor(SIZE, 0.2, 1.2, np.random.default_rng(0))


def test_floor_lookup_matches_tiles():
    floor = Floor(SIZE, 0.2, 0.5, np.random.default_rng(5))
    r = np.random.default_rng(6)
    ix, iy = r.integers(0, 40, 500), r.integers(0, 40, 500)
    fx, fy = r.uniform(0.01, 0.19, 500), r.uniform(0.01, 0.19, 500)
    white = floor.is_white(ix * 0.2 + fx, iy * 0.2 + fy)
    assert (white == ~floor.black[ix, iy]).all()


def test_ground_sensors_read_the_tiles_under_them():
    cfg = build({"black": 0.44, "robots": 60, "seed": 4})
    w = World.of_run(cfg, 4)
    g = w.true_ground()
    assert g.shape == (60, 4)
    for k, (x, y, th) in enumerate(w.poses()):
        for s, (ox, oy) in enumerate(GROUND_OFFSETS):
            gx = x + math.cos(th) * ox - math.sin(th) * oy
            gy = y + math.sin(th) * ox + math.cos(th) * oy
            black = w.floor.black[int(gx / 0.2), int(gy / 0.2)]
            assert g[k, s] == (0.0 if black else 1.0)


# --------------------------------------------------------------------------- placement


def test_initial_placement_is_inside_and_non_overlapping():
    for n in (100, 400):
        poses = np.array(place_robots(n, SIZE, R, np.random.default_rng(n)))
        assert poses.shape == (n, 3)
        assert min_pair_distance(poses) >= 2 * R
        assert wall_excess(poses) < 0
    with pytest.raises(ValueError, match="cannot place"):
        place_robots(30, 0.5, R, np.random.default_rng(0))


# --------------------------------------------------------------------------- motion


@pytest.mark.parametrize("wheels", [(0.32, 0.32), (1.0, 1.0), (5.0, 4.0), (-2.0, -2.0),
                                    (0.32, 0.1), (0.4, -0.1)])
def test_free_motion_respects_max_speed(wheels):
    ph = physics()
    ph.add_robot(4.0, 4.0, 0.7)
    prev = ph.poses()[0].copy()
    for _ in range(30):
        ph.step([wheels], DT)
        p = ph.poses()[0]
        step = math.hypot(p[0] - prev[0], p[1] - prev[1])
        assert step <= VMAX * DT + 1e-9
        prev = p.copy()
    if wheels[0] == wheels[1] and abs(wheels[0]) >= VMAX:
        assert step == pytest.approx(VMAX * DT, rel=1e-6)      # the cap, not less


def test_differential_drive_kinematics():
    ph = physics()
    ph.add_robot(4.0, 4.0, 0.5)
    ph.step([(0.2, 0.2)], DT)
    x, y, th = ph.poses()[0]
    assert (x - 4.0, y - 4.0) == pytest.approx((0.02 * math.cos(0.5), 0.02 * math.sin(0.5)))
    assert th == pytest.approx(0.5)
    ph.step([(-0.32, 0.32)], DT)                 # rotate in place, counter-clockwise
    x2, y2, th2 = ph.poses()[0]
    assert (x2, y2) == pytest.approx((x, y), abs=1e-9)
    assert th2 - th == pytest.approx(0.64 / 0.14 * DT)
    ph.step([None], DT)                          # no command: stand still
    assert tuple(ph.poses()[0]) == pytest.approx((x2, y2, th2), abs=1e-12)


@pytest.mark.slow          # a long run checked every tick
def test_realistic_run_stays_in_arena_without_overlap_or_speeding():
    # 100 robots, random walk with avoidance, 200 s; no decision ends it early
    cfg = build({"strategy": "swarm", "robots": 100, "seed": 21, "black": 0.5,
                 "max_time": 200.0, "decision": {"hold_s": 1e6}})
    eng = InProcessEngine(cfg)
    stats = {"excess": -1.0, "min_d": math.inf, "free_step": 0.0, "ticks": 0}
    prev = {}

    def observe(tick, poses, telemetry, monitor):
        stats["ticks"] += 1
        stats["excess"] = max(stats["excess"], wall_excess(poses))
        a, b, d = pairs_within(poses[:, :2], 2 * R + 0.04)
        if len(d):
            stats["min_d"] = min(stats["min_d"], float(d.min()))
        near = np.zeros(len(poses), bool)
        near[a] = near[b] = True
        if "p" in prev:
            step = np.hypot(*(poses[:, :2] - prev["p"]).T)
            free = ~near & ~prev["near"]
            stats["free_step"] = max(stats["free_step"], float(step[free].max()))
        prev["p"], prev["near"] = poses[:, :2].copy(), near

    eng.observers.append(observe)
    eng.run()
    assert stats["ticks"] == eng.tick == 2000
    assert stats["excess"] <= 0.002               # body inside the walls (2 mm slack)
    assert stats["min_d"] >= 2 * R - 0.002        # no robot overlaps another
    assert stats["free_step"] <= VMAX * DT + 1e-6


def test_crowd_pushing_into_walls_and_each_other_stays_contained():
    """Adversarial: 200 robots drive at full speed, mostly straight, for 150 s,
    so they pile up against walls, in corners and on each other."""
    cfg = build({"robots": 200, "seed": 3})
    w = World.of_run(cfg, 3)
    n = cfg.robots
    worst_excess, worst_overlap = -1.0, 0.0
    for tick in range(1500):
        wheels = [(VMAX, VMAX) if (k + tick // 200) % 3 else (VMAX, 0.1) for k in range(n)]
        w.step(wheels)
        p = w.poses()
        worst_excess = max(worst_excess, wall_excess(p))
        worst_overlap = max(worst_overlap, 2 * R - min_pair_distance(p))
    assert np.isfinite(p).all()
    # bodies never leave: the centre stays well inside, at most a few cm of a
    # body reaches into a wall under the pressure of a pile-up
    assert worst_excess < 0.05, worst_excess
    assert worst_overlap < 0.06, worst_overlap
    # once they stop pushing, contacts resolve
    for _ in range(30):
        w.step([None] * n)
    p = w.poses()
    assert wall_excess(p) < 0.002
    assert min_pair_distance(p) > 2 * R - 0.002


def test_single_robot_cannot_drive_through_a_wall():
    for theta, start in ((0.0, (7.5, 4.0)), (math.pi, (0.5, 4.0)), (math.pi / 2, (4.0, 7.5)),
                         (-math.pi / 2, (4.0, 0.5)), (math.pi / 4, (7.6, 7.6))):
        ph = physics()
        ph.add_robot(*start, theta)
        worst = -1.0
        for _ in range(300):
            ph.step([(VMAX, VMAX)], DT)
            worst = max(worst, wall_excess(ph.poses()))
        assert worst < 0.02, (theta, worst)        # at most 2 cm into the wall, ever


def test_head_on_robots_do_not_pass_through_each_other():
    ph = physics()
    ph.add_robot(3.5, 4.0, 0.0)
    ph.add_robot(4.5, 4.0, math.pi)
    closest = math.inf
    for _ in range(200):
        ph.step([(VMAX, VMAX), (VMAX, VMAX)], DT)
        p = ph.poses()
        closest = min(closest, math.hypot(*(p[0, :2] - p[1, :2])))
    assert p[0, 0] < p[1, 0]                       # still on their own sides
    assert closest > 2 * R - 0.03                  # overlap bounded while pushing
    for _ in range(20):
        ph.step([None, None], DT)
    p = ph.poses()
    assert math.hypot(*(p[0, :2] - p[1, :2])) > 2 * R - 0.002


def test_overlapping_robots_are_separated():
    ph = physics()
    ph.add_robot(4.0, 4.0, 0.0)
    ph.add_robot(4.1, 4.0, 1.0)                    # 7 cm overlap
    for _ in range(20):
        ph.step([None, None], DT)
    p = ph.poses()
    assert math.hypot(*(p[0, :2] - p[1, :2])) > 2 * R - 0.002


def test_down_robot_is_immovable():
    ph = physics()
    ph.add_robot(4.0, 4.0, 0.0)
    ph.add_robot(3.7, 4.0, 0.0)                    # drives into robot 0
    ph.set_down(0, True)
    for _ in range(100):
        ph.step([(VMAX, VMAX), (VMAX, VMAX)], DT)
    p = ph.poses()
    assert tuple(p[0]) == pytest.approx((4.0, 4.0, 0.0), abs=1e-9)
    assert p[1, 0] < 4.0 - 2 * R + 0.03
    ph.set_down(0, False)
    for _ in range(10):
        ph.step([(VMAX, VMAX), None], DT)
    assert ph.poses()[0, 0] > 4.0 + 0.25           # moves again


# --------------------------------------------------------------------------- perception noise


@pytest.mark.parametrize("noise", [0.0, 0.1, 0.3])
def test_perception_noise_flips_the_set_share(noise):
    cfg = build({"robots": 100, "seed": 8, "black": 0.44, "noise": {"ground": noise}})
    w = World.of_run(cfg, 8)
    rng = random.Random(0)
    flipped = total = 0
    for t in range(100):
        senses = w.sense(t)
        truth = w.true_ground()
        for s, g in zip(senses, truth):
            got = np.array(s.ground)
            assert len(s.ground) == 4 and len(s.proximity) == 24 and s.tick == t
            if (got == 1.0 - g).all():
                flipped += 1
            else:
                assert (got == g).all()            # a robot's reading is right or inverted
            total += 1
        w.step([(VMAX, VMAX * rng.random()) for _ in range(100)])
    sigma = math.sqrt(total * noise * (1 - noise))
    assert abs(flipped - noise * total) <= max(4 * sigma, 0), (flipped, noise * total)


def test_perception_noise_is_seeded_by_the_world():
    cfg = build({"robots": 50, "seed": 8, "noise": {"ground": 0.25}})
    random.seed(1)
    np.random.seed(1)
    a = [s.ground for t in range(20) for s in World.of_run(cfg, 8).sense(t)]
    random.seed(2)
    np.random.seed(2)
    b = [s.ground for t in range(20) for s in World.of_run(cfg, 8).sense(t)]
    assert a == b


# --------------------------------------------------------------------------- proximity


def prox(poses, size=SIZE):
    return sensors.proximity(np.array(poses, dtype=np.float64).reshape(-1, 3), R, 0.1, size)


def test_proximity_sees_a_wall_at_the_right_distance():
    facing = -PROXIMITY_ANGLES[0]                  # sensor 0 looks along +x
    for gap in (0.01, 0.05, 0.09):
        p = prox([(SIZE - R - gap, 4.0, facing)])
        assert p[0, 0] == pytest.approx(1.0 - gap / 0.1, abs=1e-9)
        # the neighbouring ray leaves the rim at -15 deg from +x, R (1 - cos 15)
        # further from the wall, and travels at a slant
        c15 = math.cos(math.radians(15))
        assert p[0, 23] == pytest.approx(1.0 - (gap + R * (1 - c15)) / c15 / 0.1, abs=1e-9)
        assert (p[0, 6:18] == 0).all()             # rays pointing away see nothing
    assert (prox([(SIZE - R - 0.11, 4.0, facing)]) == 0).all()    # beyond 10 cm
    assert (prox([(4.0, 4.0, 0.3)]) == 0).all()                   # open floor


def test_proximity_sees_another_robot_at_the_right_distance():
    facing = -PROXIMITY_ANGLES[0]
    for gap in (0.02, 0.04, 0.08):
        p = prox([(4.0, 4.0, facing), (4.0 + 2 * R + gap, 4.0, math.pi + facing)])
        assert p[0, 0] == pytest.approx(1.0 - gap / 0.1, abs=1e-9)
        assert p[1, 0] == pytest.approx(1.0 - gap / 0.1, abs=1e-9)
        assert (p[0, 6:18] == 0).all()
    p = prox([(4.0, 4.0, facing), (4.0 + 2 * R + 0.105, 4.0, 0.0)])
    assert (p == 0).all()


def _ray_march(poses, k, angle, size, reach=0.1, step=2e-4):
    """Walk along the ray in small steps; the first point in a wall or in
    another robot's disc gives the reading."""
    x, y, th = poses[k]
    dx, dy = math.cos(th + angle), math.sin(th + angle)
    t = np.arange(0.0, reach + step / 2, step)
    px, py = x + (R + t) * dx, y + (R + t) * dy
    blocked = (px < 0) | (px > size) | (py < 0) | (py > size)
    others = np.delete(poses[:, :2], k, axis=0)
    inside = ((px[:, None] - others[:, 0]) ** 2 + (py[:, None] - others[:, 1]) ** 2) <= R * R
    blocked |= inside.any(axis=1)
    if not blocked.any():
        return 0.0
    return 1.0 - t[int(np.argmax(blocked))] / reach


def test_proximity_matches_brute_force_ray_marching():
    size = 1.6                                     # a small, crowded arena
    poses = np.array(place_robots(25, size, R, np.random.default_rng(12), gap=0.005))
    got = prox(poses, size)
    hits = 0
    for k in range(len(poses)):
        for i, a in enumerate(PROXIMITY_ANGLES):
            exp = _ray_march(poses, k, a, size)
            assert got[k, i] == pytest.approx(exp, abs=0.005), (k, i)
            hits += exp > 0
    assert hits > 50                               # the check saw many obstacles


def test_world_sense_proximity_and_ground_shapes():
    cfg = build({"robots": 30, "seed": 2})
    w = World.of_run(cfg, 2)
    senses = w.sense(5)
    assert len(senses) == 30
    for s in senses:
        assert s.tick == 5
        assert all(0.0 <= v <= 1.0 for v in s.proximity)
        assert set(s.ground) <= {0.0, 1.0}
