"""The random walk and obstacle avoidance (issue 2)."""

from __future__ import annotations

import math
import random

import pytest

from subcdm.agent.controllers.walk import RandomWalk
from subcdm.core.params import PROXIMITY_ANGLES, BodyParams, WalkParams

from conftest import NO_OBSTACLE, TR, within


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
