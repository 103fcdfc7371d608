"""Vectorised foot-bot sensors: 4 ground sensors and 24 proximity rays.

Performance notes: with ~100 robots each numpy call costs more in overhead
than in arithmetic, and cos/sin over all N x 24 rays (~20 us each) dominated
the proximity model although most robots see nothing. So rays are only
evaluated for the robots that can see something: those near a wall and those
with another robot within 2 * radius + reach. Every value is computed with
the same formula as for the full array, so the readings are bit-identical.
"""
from __future__ import annotations

import numpy as np

from agent.params import GROUND_OFFSETS, PROXIMITY_ANGLES
from world.spatial import pairs_within

_GROUND = np.array(GROUND_OFFSETS)          # (4, 2) body frame
_GROUND_X = np.ascontiguousarray(_GROUND[:, 0])
_GROUND_Y = np.ascontiguousarray(_GROUND[:, 1])
_ANGLES = np.array(PROXIMITY_ANGLES)        # (24,)
# A robot whose centre is farther than radius + reach (+ this slack, far above
# rounding error) from every wall cannot see a wall with any ray.
_WALL_SLACK = 1e-6


def ground(poses: np.ndarray, floor) -> np.ndarray:
    """(N, 4) readings: 1.0 white, 0.0 black, no noise."""
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    gx = poses[:, 0:1] + c * _GROUND_X - s * _GROUND_Y
    gy = poses[:, 1:2] + s * _GROUND_X + c * _GROUND_Y
    return floor.white_values(gx, gy)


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
    best = np.zeros((n, len(_ANGLES)))
    x, y = poses[:, 0], poses[:, 1]
    edge = radius + reach + _WALL_SLACK
    walled = np.flatnonzero((x < edge) | (x > size - edge) | (y < edge) | (y > size - edge))
    a, b, _ = pairs_within(poses[:, :2], 2 * radius + reach)
    if len(walled) == 0 and len(a) == 0:
        return best
    # Rays of the robots that can see something: row k of dx/dy/ox/oy belongs
    # to robot rows[k]; slot[robot] is that k.
    rows = np.unique(np.concatenate((walled, a, b)))
    slot = np.empty(n, dtype=np.int64)
    slot[rows] = np.arange(len(rows))
    ang = poses[rows, 2:3] + _ANGLES
    dx, dy = np.cos(ang), np.sin(ang)
    ox = poses[rows, 0:1] + radius * dx
    oy = poses[rows, 1:2] + radius * dy
    if len(walled):
        w = slot[walled]
        wdx, wdy, wox, woy = dx[w], dy[w], ox[w], oy[w]
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(wdx > 0, (size - wox) / wdx, np.where(wdx < 0, -wox / wdx, np.inf))
            ty = np.where(wdy > 0, (size - woy) / wdy, np.where(wdy < 0, -woy / wdy, np.inf))
        t = np.maximum(np.minimum(tx, ty), 0.0)
        best[walled] = np.where(t <= reach, 1.0 - t / reach, 0.0)
    if len(a):
        src = np.concatenate((a, b))
        dst = np.concatenate((b, a))
        s = slot[src]
        # ray o + t d against the disc of radius ``radius`` around c
        cx = poses[dst, 0:1] - ox[s]
        cy = poses[dst, 1:2] - oy[s]
        proj = cx * dx[s] + cy * dy[s]
        disc = proj * proj - (cx * cx + cy * cy - radius * radius)
        with np.errstate(invalid="ignore"):
            hit_t = proj - np.sqrt(disc)
        inside = (cx * cx + cy * cy) <= radius * radius
        hit_t = np.where(inside, 0.0, hit_t)
        hit = (disc >= 0) & (hit_t >= 0) & (hit_t <= reach) | inside
        val = np.where(hit, 1.0 - np.clip(hit_t, 0.0, reach) / reach, 0.0)
        np.maximum.at(best, src, val)
    return best
