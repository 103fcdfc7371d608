"""Uniform-grid neighbour search: all pairs within a radius in O(N) for a
bounded density, instead of comparing all N^2 pairs; and ``NeighbourList``,
which reuses one search over several ticks (the World's per-tick pairs).

Performance notes. This runs every tick on ~100 points, where each numpy call
costs a few microseconds of overhead and the arithmetic almost nothing, so
the code is written to make few calls, each over all points at once:
- the grid is a dense table of per-cell counts (``np.bincount``) over points
  sorted by cell, and the five half-neighbourhood cells of every point are
  looked up in one vectorised pass;
- candidates are generated in sorted-position space, where "same cell, later
  point" is simply the positions after one's own, so no candidate is made
  twice and none has to be filtered out afterwards;
- ``np.hypot`` is slow (~12 ns per element), so for many candidates a
  squared-distance test with a generous margin discards far ones first; the
  margin can only keep extra candidates, never lose one, and the exact
  ``hypot`` test decides, so the result is exactly the plain definition.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from subcdm.world import fast

# Half of the 3x3 neighbourhood besides one's own cell, so each unordered pair
# of cells is visited once: (dx, dy) = (1, -1), (1, 0), (1, 1), (0, 1).
_HALF = ((1, -1), (1, 0), (1, 1), (0, 1))
_HALF_DX = np.array([[dx] for dx, _ in _HALF], dtype=np.int64)   # (4, 1)
_HALF_DY = np.array([[dy] for _, dy in _HALF], dtype=np.int64)
_EMPTY = np.zeros(0, dtype=np.int64)
# hypot(dx, dy) <= r implies dx*dx + dy*dy <= r*r * (1 + 1e-9) in floating point
_MARGIN = 1.0 + 1e-9
_PREFILTER_ABOVE = 2000     # candidates; below this one hypot over all is cheaper
_MAX_CELLS_PER_POINT = 16   # dense table size bound for sparse points
# Array methods and ufunc reductions rather than np.repeat / np.flatnonzero /
# arr.sum() etc.: those are Python-level wrappers, ~1 us each per call here.
_MIN, _MAX, _SUM = np.minimum.reduce, np.maximum.reduce, np.add.reduce


@lru_cache(maxsize=16)
def _positions(n: int) -> np.ndarray:
    """0..n-1, once per lookup (own cell + 4 neighbours): 5 * n entries."""
    p = np.tile(np.arange(n, dtype=np.int64), 1 + len(_HALF))
    p.flags.writeable = False
    return p


def pairs_within(xy: np.ndarray, radius: float, ordered: bool = True):
    """Index pairs (i, j), i < j, with ``np.hypot(xi - xj, yi - yj) <= radius``,
    and those distances; sorted by (i, j) unless ``ordered`` is False (then
    in an order that depends only on ``xy``)."""
    nat = fast.native()
    if nat is not None:
        return _native_pairs(nat, xy, radius, ordered)
    n = len(xy)
    if n < 2:
        return _EMPTY, _EMPTY, np.zeros(0)
    cell = radius
    c = np.floor(xy / cell)                         # (n, 2) cell coordinates
    cx, cy = c[:, 0], c[:, 1]
    cx0, cx1, cy0, cy1 = float(_MIN(cx)), float(_MAX(cx)), float(_MIN(cy)), float(_MAX(cy))
    if (cx1 - cx0 + 3) * (cy1 - cy0 + 3) > _MAX_CELLS_PER_POINT * n + 4096:
        # Sparse points in a large area: coarser cells keep the dense table
        # small. Any cell size >= radius finds every pair within radius.
        cell = radius * (max(cx1 - cx0, cy1 - cy0) + 3) / math.sqrt(_MAX_CELLS_PER_POINT * n + 4096)
        c = np.floor(xy / cell)
        cx, cy = c[:, 0], c[:, 1]
        cx0, cx1, cy0, cy1 = float(_MIN(cx)), float(_MAX(cx)), float(_MIN(cy)), float(_MAX(cy))
    # Cells shifted to start at 0, with a spare row and column so dy = +-1 and
    # dx = +1 never wrap into a cell that holds points; key = cx * ny + cy
    # (small integers are exact in float64).
    ny = int(cy1 - cy0) + 2
    cells = (int(cx1 - cx0) + 2) * ny
    key = ((cx - cx0) * ny + (cy - cy0)).astype(np.int64)
    counts = np.bincount(key, minlength=cells)
    order = key.argsort(kind="stable")              # point at each sorted position
    skey = key[order]
    end = counts.cumsum()                           # one past the last sorted position of a cell
    start = end - counts
    pos = _positions(n)[:n]
    # Candidate ranges of sorted positions for each (lookup, point): first the
    # rest of the point's own cell, then its four half-neighbourhood cells.
    nkey = skey + (_HALF_DX * ny + _HALF_DY)
    lo = np.concatenate((pos + 1, start[nkey].ravel()))
    cnt = np.concatenate((end[skey] - pos - 1, counts[nkey].ravel()))
    total = int(_SUM(cnt))
    if total == 0:
        return _EMPTY, _EMPTY, np.zeros(0)
    p = _positions(n).repeat(cnt)
    q = (lo - (cnt.cumsum() - cnt)).repeat(cnt) + np.arange(total)
    i, j = order[p], order[q]
    x, y = xy[:, 0], xy[:, 1]
    dx, dy = x[i] - x[j], y[i] - y[j]
    if total > _PREFILTER_ABOVE:
        near = (dx * dx + dy * dy <= radius * radius * _MARGIN).nonzero()[0]
        i, j, dx, dy = i[near], j[near], dx[near], dy[near]
    # hypot(xi - xj, yi - yj) == hypot(xj - xi, yj - yi) exactly (negation is
    # exact and hypot takes magnitudes), so the order within a pair is free
    d = np.hypot(dx, dy)
    keep = (d <= radius).nonzero()[0]
    i, j, d = i[keep], j[keep], d[keep]
    a, b = np.minimum(i, j), np.maximum(i, j)
    if not ordered:
        return a, b, d
    srt = (a * n + b).argsort()                     # (a, b) is unique: one key suffices
    return a[srt], b[srt], d[srt]


def native_pairs(nat, points: np.ndarray, radius: float):
    """(a, b, d) of the compiled search (world/csrc/sense.c): the pairs of
    ``pairs_within(points[:, :2], radius)`` in the C grid's order. ``points``
    is a C-contiguous float64 (N, >= 2) array (the World's poses)."""
    a, b, d = nat.pairs_within(points, radius)
    return (np.frombuffer(a, dtype=np.int64), np.frombuffer(b, dtype=np.int64),
            np.frombuffer(d, dtype=np.float64))


def _native_pairs(nat, xy: np.ndarray, radius: float, ordered: bool):
    a, b, d = native_pairs(nat, np.ascontiguousarray(xy, dtype=np.float64), radius)
    if not ordered or len(a) < 2:
        return a, b, d
    srt = (a * len(xy) + b).argsort()
    return a[srt], b[srt], d[srt]


class NeighbourList:
    """``pairs_within(xy, radius, ordered=False)`` for positions that move a
    little between calls (a Verlet neighbour list).

    The grid search runs for ``radius + skin`` and its pairs are kept as
    candidates; later calls only re-measure the candidates, until some point
    has moved more than skin / 2 since that search (then it runs again). Any
    pair within ``radius`` now was within radius + 2 * (skin / 2) then, so it
    is a candidate, and each candidate's distance is computed exactly as
    ``pairs_within`` computes it: the result is the same set of pairs with the
    same distances (in candidate order). With robots moving <= 3.2 cm per tick
    and a 0.4 m skin the search runs about every sixth tick, and a tick's
    re-measurement costs a third of a search.
    """

    def __init__(self, radius: float, skin: float):
        self.radius, self.skin = radius, skin
        # the rebuild threshold on squared displacement, a hair below
        # (skin / 2)^2 so rounding can never let a pair slip through
        self._limit = (skin / 2) ** 2 * (1.0 - 1e-9)
        self._x0 = self._y0 = None
        self._a = self._b = _EMPTY
        self.searches = 0

    def pairs(self, xy: np.ndarray):
        x, y = xy[:, 0], xy[:, 1]
        if self._x0 is None or len(x) != len(self._x0) or self._moved(x, y):
            self._a, self._b, _ = pairs_within(xy, self.radius + self.skin, ordered=False)
            self._x0, self._y0 = x.copy(), y.copy()
            self.searches += 1
        a, b = self._a, self._b
        d = np.hypot(x[a] - x[b], y[a] - y[b])
        keep = (d <= self.radius).nonzero()[0]
        return a[keep], b[keep], d[keep]

    def _moved(self, x: np.ndarray, y: np.ndarray) -> bool:
        dx, dy = x - self._x0, y - self._y0
        return bool(_MAX(dx * dx + dy * dy) > self._limit)
