"""``World``: floor, bodies and sensors, stepped tick by tick. No Zenoh.

The in-process engine and the world process both drive this class with the
same calls in the same order, which is what makes their traces equal.
"""
from __future__ import annotations

import math
from functools import partial
from itertools import repeat

import numpy as np

from subcdm.core.geometry import PLACEMENT_GAP, placement_capacity  # noqa: F401  (re-exported)
from subcdm.core.messages import NOTHING_NEAR, Sense
from subcdm.core.params import ArenaParams, BodyParams, NoiseParams
from subcdm.core.run_plan import floor_plan
from subcdm.core.seeding import derive_seed
from subcdm.world import fast, sensors
from subcdm.world.floor import Floor
from subcdm.world.physics import Physics
from subcdm.world.spatial import NeighbourList, native_pairs

# Verlet skin of the World's neighbour list (m): robots move <= 3.2 cm per tick
NEIGHBOUR_SKIN = 0.4


_new_sense = partial(tuple.__new__, Sense)   # Sense from one (tick, ground, proximity) tuple


def _rng(root_seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng(derive_seed(root_seed, name))


def place_robots(n: int, size: float, radius: float, rng: np.random.Generator,
                 gap: float = PLACEMENT_GAP) -> list:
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
    """The arena, the floor, the bodies and their sensors of one run."""

    def __init__(self, arena: ArenaParams, body: BodyParams, noise: NoiseParams, robots: int,
                 black: float, tick_rate: int, radio_range: float, root_seed: int):
        self.arena, self.body = arena, body
        self.dt = 1.0 / tick_rate
        a = arena
        self.floor = Floor.of_plan(floor_plan(a, black, root_seed))
        self.radius = body.diameter / 2
        self.physics = Physics(a.size, self.radius, body.mass, body.wheel_base,
                               body.max_wheel_speed)
        for x, y, th in place_robots(robots, a.size, self.radius, _rng(root_seed, "placement")):
            self.physics.add_robot(x, y, th)
        self.noise_rng = _rng(root_seed, "noise")
        self.ids = list(range(robots))
        self.noise = noise.ground
        self._poses = self.physics.poses()
        # one neighbour search per tick serves the proximity sensors and the radio
        self.neighbour_range = max(radio_range, 2 * self.radius + body.proximity_range)
        self._neighbours = NeighbourList(self.neighbour_range, NEIGHBOUR_SKIN)
        self._pairs_of = self._pairs = None

    @classmethod
    def of_run(cls, cfg, root_seed=None) -> "World":
        """The World of a run's config (subcdm.core.config.Config); its seed by default."""
        return cls(cfg.arena, cfg.body, cfg.noise, cfg.robots, cfg.black, cfg.tick_rate,
                   cfg.comm.range, cfg.seed if root_seed is None else root_seed)

    def poses(self) -> np.ndarray:
        """(N, 3) x, y, theta at the start of the current tick."""
        return self._poses

    def set_down(self, robot_id: int, down: bool):
        self.physics.set_down(robot_id, down)

    def true_ground(self) -> np.ndarray:
        return sensors.ground(self._poses, self.floor)

    def neighbours(self):
        """(a, b, d): pairs of robot indices within ``neighbour_range`` at the
        current poses, with distances: exactly ``subcdm.world.spatial.pairs_within``'s
        pairs, unsorted (neither user needs an order). Computed once per tick
        (with a Verlet list, so the grid search itself runs only every few
        ticks): the proximity sensors use the near ones and the in-process
        engine hands them to the range gate for the next tick."""
        poses = self._poses
        if self._pairs_of is not poses:
            nat = fast.native()
            if nat is not None:     # a C grid search each tick beats the Verlet re-measurement
                self._pairs = native_pairs(nat, poses, self.neighbour_range)
            else:
                self._pairs = self._neighbours.pairs(poses[:, :2])
            self._pairs_of = poses
        return self._pairs

    def _readings(self):
        """Ground readings (one tuple of 4 per robot, noise drawn here), all
        proximity rows (one sequence of 24 per robot) and the (robot, row)
        pairs of the robots that may see something. Readings are read, never
        written: robots that see nothing share one tuple of zeros, and robots
        with the same ground readings one tuple of them."""
        poses = self._poses
        g = sensors.ground_readings(poses, self.floor, self.noise, self.noise_rng)
        nat = fast.native()
        if nat is not None:     # the same lists, built in C
            a, b, d = self.neighbours()
            rows, near = nat.proximity_lists(poses, self.radius, self.body.proximity_range,
                                             self.arena.size, a, b, d, NOTHING_NEAR)
            return g, rows, near
        prox, candidates = sensors.proximity_rows(poses, self.radius, self.body.proximity_range,
                                                  self.arena.size, self.neighbours())
        # Most robots see nothing: converting only the rows that may see
        # something beats ``prox.tolist()``.
        rows = [NOTHING_NEAR] * len(prox)
        near = list(zip(candidates.tolist(), prox[candidates].tolist()))
        for k, row in near:
            rows[k] = row
        return g, rows, near

    def sense_arrays(self):
        """The readings of ``sense`` as arrays, for the compiled controllers
        (orchestrator/running/native_tick.py), with the same noise draws:
        (ground codes (N,) int64, code = 8 w0 + 4 w1 + 2 w2 + w3 with w_k = 1
        for white, after the noise; proximity (N, 24); the sorted indices of
        the robots whose proximity rows may see something, the others' rows
        being zero)."""
        poses = self._poses
        codes = sensors.ground_codes(poses, self.floor, self.noise, self.noise_rng)
        prox, near = sensors.proximity_rows(poses, self.radius, self.body.proximity_range,
                                            self.arena.size, self.neighbours())
        return codes, prox, near

    def sense(self, tick: int) -> list:
        """Senses of every robot at ``tick`` (perception noise drawn here)."""
        g, rows, _ = self._readings()
        nat = fast.native()
        if nat is not None:     # the same tuples, allocated in C
            return nat.senses(tick, g, rows, Sense)
        # tuple.__new__ builds the NamedTuples without a Python-level call each
        return list(map(_new_sense, zip(repeat(tick), g, rows)))

    def readings(self, tick: int):
        """``sense(tick)`` as the world process sends it (the same draws):
        every robot's ground readings, and [robot, row] for the proximity rows
        that see something (a robot not listed sees nothing)."""
        g, _, near = self._readings()
        return g, [[k, row] for k, row in near if any(row)]

    def step(self, wheels) -> None:
        """Apply ``wheels[k]`` (tuple or None) for robot k and advance one tick."""
        self.physics.step(wheels, self.dt)
        self._poses = self.physics.poses()
