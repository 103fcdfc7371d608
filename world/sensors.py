"""Vectorised foot-bot sensors: 4 ground sensors and 24 proximity rays.

Performance notes: with ~100 robots each numpy call costs more in overhead
than in arithmetic, and cos/sin over all N x 24 rays (~20 us each) dominated
the proximity model although most robots see nothing. So rays are only
evaluated for the robots that can see something: those near a wall and those
with another robot within 2 * radius + reach (from the World's one neighbour
search per tick). Every value is computed with the same formula as for the
full array, so the readings are bit-identical to evaluating every ray.
"""
from __future__ import annotations

import numpy as np

from subcdm.core.params import GROUND_OFFSETS, PROXIMITY_ANGLES
from subcdm.world import fast
from subcdm.world.spatial import native_pairs, pairs_within

_GROUND = np.array(GROUND_OFFSETS)          # (4, 2) body frame
_GROUND_OX = _GROUND[:, 0:1].copy()                            # (4, 1): ox_k for x and y
_GROUND_OY = np.stack((-_GROUND[:, 1], _GROUND[:, 1]), axis=1)  # (4, 2): -oy_k for x, +oy_k for y
_ANGLES = np.array(PROXIMITY_ANGLES)        # (24,)
# A robot whose centre is farther than radius + reach (+ this slack, far above
# rounding error) from every wall cannot see a wall with any ray.
_WALL_SLACK = 1e-6
_NONE = np.zeros(0, dtype=np.int64)


def ground(poses: np.ndarray, floor) -> np.ndarray:
    """(N, 4) readings: 1.0 white, 0.0 black, no noise."""
    # Sensor k of a robot at (x, y, th) is at
    #   gx = x + cos(th) * ox_k - sin(th) * oy_k,  gy = y + sin(th) * ox_k + cos(th) * oy_k
    # computed for x and y at once on (N, 4, 2) arrays (x, y in the last axis):
    # (p + cs * ox) + sc * (-oy, +oy), which is the same IEEE arithmetic as the
    # two formulas (a - b == a + (-b) and -(s * o) == s * (-o) exactly).
    return floor.white_values(_sensor_xy(poses))


def _sensor_xy(poses: np.ndarray) -> np.ndarray:
    """(N, 4, 2) positions of the ground sensors (the formulas in ``ground``)."""
    cs = np.concatenate((np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])), axis=1)[:, None, :]
    sc = cs[..., ::-1]
    return (poses[:, None, 0:2] + cs * _GROUND_OX) + sc * _GROUND_OY


# Every ground reading is 0.0 or 1.0, so a robot's four readings are one of 16
# patterns: code = 8 w0 + 4 w1 + 2 w2 + w3 (w_k = 1 for white). The robots'
# readings are shared tuples of this table, found by code: converting an
# (N, 4) array to lists element by element costs more than the whole lookup.
GROUND_PATTERNS = tuple(tuple(float((c >> (3 - k)) & 1) for k in range(4)) for c in range(16))
_CODE_WEIGHTS = np.array([8, 4, 2, 1], dtype=np.intp)


def ground_readings(poses: np.ndarray, floor, p: float, rng: np.random.Generator) -> list:
    """``apply_noise(ground(poses, floor), p, rng)`` as a list of one tuple of
    4 readings per robot: the same values and the same draws."""
    nat = fast.native()
    if nat is not None:
        # the same one draw per robot, before the C lookup (which inverts where flip)
        flip = rng.random(len(poses)) < p if p > 0.0 else None
        return nat.ground_readings(np.ascontiguousarray(poses, dtype=np.float64),
                                   floor._white_bits, floor.tile, floor.cells, GROUND_PATTERNS,
                                   flip)
    codes = floor.white_bits(_sensor_xy(poses)) @ _CODE_WEIGHTS
    if p > 0.0:
        # inverting all four readings (1.0 - x) is code 15 - code
        flip = rng.random(len(codes)) < p
        codes[flip] = 15 - codes[flip]
    return list(map(GROUND_PATTERNS.__getitem__, codes.tolist()))


def apply_noise(readings: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
    """With probability p per robot and tick the robot perceives the wrong
    colour: all its ground readings are inverted. Draws one number per robot."""
    if p <= 0.0:
        return readings
    flip = rng.random(len(readings)) < p
    readings[flip] = 1.0 - readings[flip]
    return readings


def proximity(poses: np.ndarray, radius: float, reach: float, size: float,
              pairs=None) -> np.ndarray:
    """(N, 24) readings in [0, 1]: 1 - d / reach for the nearest obstacle (wall
    or robot) along each ray from the body's rim, 0 if none within reach.
    ``pairs``: (a, b, d) from ``pairs_within(poses[:, :2], R)`` for some
    R >= 2 * radius + reach, if already known (the World shares them)."""
    return proximity_rows(poses, radius, reach, size, pairs)[0]


def proximity_rows(poses: np.ndarray, radius: float, reach: float, size: float, pairs=None):
    """``proximity`` and the sorted indices of the robots that may see
    something (all other rows are zero)."""
    nat = fast.native()
    if nat is not None:
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        a, b, d = native_pairs(nat, poses, 2 * radius + reach) if pairs is None else pairs
        best, near = nat.proximity_rows(poses, radius, reach, size, a, b, d)
        return (np.frombuffer(best, dtype=np.float64).reshape(len(poses), len(_ANGLES)),
                np.frombuffer(near, dtype=np.int64))
    n = len(poses)
    best = np.zeros((n, len(_ANGLES)))
    x, y = poses[:, 0], poses[:, 1]
    edge = radius + reach + _WALL_SLACK
    walled = ((x < edge) | (x > size - edge) | (y < edge) | (y > size - edge)).nonzero()[0]
    near = 2 * radius + reach
    if pairs is None:
        a, b, _ = pairs_within(poses[:, :2], near)
    else:
        a, b, dist = pairs
        keep = (dist <= near).nonzero()[0]
        a, b = a[keep], b[keep]
    if len(walled) == 0 and len(a) == 0:
        return best, _NONE
    if len(walled):
        # Rays from the rim of each robot near a wall, against the four walls:
        # the x components (rows 0..w-1) and the y components (rows w..2w-1)
        # are stacked so each step below is one numpy call for both axes.
        w = len(walled)
        ang = poses[walled, 2:3] + _ANGLES
        d = np.concatenate((np.cos(ang), np.sin(ang)))              # directions
        o = poses[walled, 0:2].T.reshape(2 * w, 1) + radius * d     # ray origins on the rim
        # distance to the wall ahead on each axis: (size - o) / d going up,
        # -o / d going down, inf along it (masked divisions: no errstate needed)
        t = np.full_like(d, np.inf)
        np.divide(size - o, d, out=t, where=d > 0)
        np.divide(-o, d, out=t, where=d < 0)
        t = np.maximum(np.minimum(t[:w], t[w:]), 0.0)                # nearest wall, x or y
        best[walled] = np.where(t <= reach, 1.0 - t / reach, 0.0)
    if len(a):
        # rays of robot src against the disc of robot dst, for every close pair
        # both ways (a robot in several pairs has its rays computed once per
        # pair: cheaper than gathering them from a per-robot table)
        src = np.concatenate((a, b))
        dst = np.concatenate((b, a))
        m = len(src)
        ang = poses[src, 2:3] + _ANGLES
        # ray o + t d against the disc of radius ``radius`` around c, with the
        # x components (rows 0..m-1) and y components (rows m..2m-1) stacked:
        # c - o = (cx, cy), then proj = cx dx + cy dy and c2 = cx^2 + cy^2
        d = np.concatenate((np.cos(ang), np.sin(ang)))
        c = poses[dst, 0:2].T.reshape(2 * m, 1) - (poses[src, 0:2].T.reshape(2 * m, 1) + radius * d)
        cd, cc = c * d, c * c
        proj = cd[:m] + cd[m:]
        c2 = cc[:m] + cc[m:]
        r2 = radius * radius
        disc = proj * proj - (c2 - r2)
        # NaN where disc < 0 (a miss: the square root is masked, so no warning)
        hit_t = proj - np.sqrt(disc, out=np.full_like(disc, np.nan), where=disc >= 0)
        # a ray starting inside the disc hits at 0; a miss's NaN fails both
        # comparisons below
        hit_t = np.where(c2 <= r2, 0.0, hit_t)
        hit = (hit_t >= 0) & (hit_t <= reach)
        # where hit, 0 <= hit_t <= reach already: no clipping needed
        val = np.where(hit, 1.0 - hit_t / reach, 0.0)
        np.maximum.at(best, src, val)
        seen = np.zeros(n, dtype=bool)      # (a mask is several times cheaper than np.unique)
        seen[walled] = seen[src] = True
        return best, seen.nonzero()[0]
    return best, walled
