"""``World``: floor, bodies and sensors, stepped tick by tick. No Zenoh.

The in-process engine and the world process both drive this class with the
same calls in the same order, which is what makes their traces equal.
"""
from __future__ import annotations

import math
from functools import partial
from itertools import repeat

import numpy as np

from agent.messages import Sense
from agent.seeding import derive_seed
from world import sensors
from world.floor import Floor
from world.physics import Physics


_new_sense = partial(tuple.__new__, Sense)   # Sense from one (tick, ground, proximity) tuple


def _rng(root_seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng(derive_seed(root_seed, name))


def place_robots(n: int, size: float, radius: float, rng: np.random.Generator,
                 gap: float = 0.01) -> list:
    """Uniform, non-overlapping initial poses (rejection sampling on a grid)."""
    lo, hi = radius + gap, size - radius - gap
    cell = 2 * radius + gap
    grid = {}
    poses = []
    attempts = 0
    while len(poses) < n:
        attempts += 1
        if attempts > 1000 * n:
            raise ValueError(f"cannot place {n} robots without overlap in a {size} m arena")
        x, y = rng.uniform(lo, hi, 2)
        cx, cy = int(x // cell), int(y // cell)
        clash = False
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for (px, py) in grid.get((gx, gy), ()):
                    if (px - x) ** 2 + (py - y) ** 2 < cell * cell:
                        clash = True
        if clash:
            continue
        grid.setdefault((cx, cy), []).append((x, y))
        poses.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return poses


class World:
    def __init__(self, cfg, root_seed: int):
        """``cfg`` is an orchestrator Config (arena, body, noise, black, robots)."""
        self.cfg = cfg
        self.dt = 1.0 / cfg.controller.tick_rate
        a, body = cfg.arena, cfg.body
        self.floor = Floor(a.size, a.tile, cfg.black, _rng(root_seed, "tiles"))
        self.radius = body.diameter / 2
        self.physics = Physics(a.size, self.radius, body.mass,
                               cfg.controller.walk.wheel_base, cfg.controller.walk.max_speed)
        for x, y, th in place_robots(cfg.robots, a.size, self.radius, _rng(root_seed, "placement")):
            self.physics.add_robot(x, y, th)
        self.noise_rng = _rng(root_seed, "noise")
        self.ids = list(range(cfg.robots))
        self.noise = cfg.noise.ground
        self._poses = self.physics.poses()

    def poses(self) -> np.ndarray:
        """(N, 3) x, y, theta at the start of the current tick."""
        return self._poses

    def set_down(self, robot_id: int, down: bool):
        self.physics.set_down(robot_id, down)

    def true_ground(self) -> np.ndarray:
        return sensors.ground(self._poses, self.floor)

    def sense(self, tick: int) -> list:
        """Senses of every robot at ``tick`` (perception noise drawn here)."""
        poses = self._poses
        g = sensors.apply_noise(sensors.ground(poses, self.floor), self.noise, self.noise_rng)
        prox = sensors.proximity(poses, self.radius, self.cfg.body.proximity_range,
                                 self.cfg.arena.size)
        # Most robots see nothing: converting only the rows that see something
        # (and a fresh list of zeros for the others) beats ``prox.tolist()``.
        width = prox.shape[1]
        rows = [[0.0] * width for _ in range(len(prox))]
        seen = np.flatnonzero(prox.any(axis=1))
        for k, row in zip(seen.tolist(), prox[seen].tolist()):
            rows[k] = row
        # tuple.__new__ builds the NamedTuples without a Python-level call each
        return list(map(_new_sense, zip(repeat(tick), g.tolist(), rows)))

    def step(self, wheels) -> None:
        """Apply ``wheels[k]`` (tuple or None) for robot k and advance one tick."""
        self.physics.step(wheels, self.dt)
        self._poses = self.physics.poses()
