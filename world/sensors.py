"""Vectorised foot-bot sensors: 4 ground sensors and 24 proximity rays."""
from __future__ import annotations

import numpy as np

from agent.params import GROUND_OFFSETS, PROXIMITY_ANGLES
from world.spatial import pairs_within

_GROUND = np.array(GROUND_OFFSETS)          # (4, 2) body frame
_ANGLES = np.array(PROXIMITY_ANGLES)        # (24,)


def ground(poses: np.ndarray, floor) -> np.ndarray:
    """(N, 4) readings: 1.0 white, 0.0 black, no noise."""
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    gx = poses[:, 0:1] + c * _GROUND[:, 0] - s * _GROUND[:, 1]
    gy = poses[:, 1:2] + s * _GROUND[:, 0] + c * _GROUND[:, 1]
    return floor.is_white(gx, gy).astype(np.float64)


def apply_noise(readings: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
    """With probability p per robot and tick the robot perceives the wrong
    colour: all its ground readings are inverted. Draws one number per robot."""
    if p <= 0.0:
        return readings
    flip = rng.random(len(readings)) < p
    readings[flip] = 1.0 - readings[flip]
    return readings


def proximity(poses: np.ndarray, radius: float, reach: float, size: float) -> np.ndarray:
    """(N, 24) readings in [0, 1]: 1 - d / reach for the nearest obstacle (wall
    or robot) along each ray from the body's rim, 0 if none within reach."""
    n = len(poses)
    ang = poses[:, 2:3] + _ANGLES                     # (N, 24)
    dx, dy = np.cos(ang), np.sin(ang)
    ox = poses[:, 0:1] + radius * dx
    oy = poses[:, 1:2] + radius * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (size - ox) / dx, np.where(dx < 0, -ox / dx, np.inf))
        ty = np.where(dy > 0, (size - oy) / dy, np.where(dy < 0, -oy / dy, np.inf))
    t = np.maximum(np.minimum(tx, ty), 0.0)
    best = np.where(t <= reach, 1.0 - t / reach, 0.0)
    a, b, _ = pairs_within(poses[:, :2], 2 * radius + reach)
    if len(a):
        src = np.concatenate((a, b))
        dst = np.concatenate((b, a))
        # ray o + t d against the disc of radius ``radius`` around c
        cx = poses[dst, 0:1] - ox[src]
        cy = poses[dst, 1:2] - oy[src]
        proj = cx * dx[src] + cy * dy[src]
        disc = proj * proj - (cx * cx + cy * cy - radius * radius)
        with np.errstate(invalid="ignore"):
            hit_t = proj - np.sqrt(disc)
        inside = (cx * cx + cy * cy) <= radius * radius
        hit_t = np.where(inside, 0.0, hit_t)
        hit = (disc >= 0) & (hit_t >= 0) & (hit_t <= reach) | inside
        val = np.where(hit, 1.0 - np.clip(hit_t, 0.0, reach) / reach, 0.0)
        np.maximum.at(best, src, val)
    return best
