"""Uniform-grid neighbour search: all pairs within a radius in O(N) for a
bounded density, instead of comparing all N^2 pairs.

Performance notes (this runs twice per tick, for the proximity sensors and the
range gate, usually on ~100 points, where numpy's per-call overhead rather
than arithmetic dominates):
- the grid is a dense table of per-cell counts (``np.bincount``) over points
  sorted by cell, and the five half-neighbourhood cells of every point are
  looked up in one vectorised pass;
- candidates are generated in sorted-position space, where "same cell, later
  point" is simply the positions after one's own, so no candidate is made
  twice and none has to be filtered out afterwards;
- ``np.hypot`` is slow (~12 ns per element), so a squared-distance test with a
  generous margin discards far candidates first and the exact hypot test is
  applied to the few survivors only. The margin can only keep extra
  candidates, never lose one, so the result is exactly the plain definition.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

# Half of the 3x3 neighbourhood besides one's own cell, so each unordered pair
# of cells is visited once: (dx, dy) = (1, -1), (1, 0), (1, 1), (0, 1).
_HALF = ((1, -1), (1, 0), (1, 1), (0, 1))
_EMPTY = np.zeros(0, dtype=np.int64)
# hypot(dx, dy) <= r implies dx*dx + dy*dy <= r*r * (1 + 1e-9) in floating point
_MARGIN = 1.0 + 1e-9
_MAX_CELLS_PER_POINT = 16


@lru_cache(maxsize=16)
def _positions(n: int) -> np.ndarray:
    """0..n-1, once per lookup (own cell + 4 neighbours): 5 * n entries."""
    p = np.tile(np.arange(n, dtype=np.int64), 1 + len(_HALF))
    p.flags.writeable = False
    return p


def pairs_within(xy: np.ndarray, radius: float):
    """Index pairs (i, j), i < j, with ``np.hypot(xi - xj, yi - yj) <= radius``,
    sorted by (i, j), and those distances."""
    n = len(xy)
    if n < 2:
        return _EMPTY, _EMPTY, np.zeros(0)
    x, y = xy[:, 0], xy[:, 1]
    cell = radius
    xmin, ymin = x.min(), y.min()
    span = max(x.max() - xmin, y.max() - ymin) / radius + 3
    if span * span > _MAX_CELLS_PER_POINT * n + 4096:
        # Sparse points in a large area: coarser cells keep the dense table
        # small. Any cell size >= radius finds every pair within radius.
        cell = radius * span / np.sqrt(_MAX_CELLS_PER_POINT * n + 4096)
    cx = np.floor(x / cell).astype(np.int64)
    cy = np.floor(y / cell).astype(np.int64)
    cx -= cx.min()
    cy -= cy.min()
    # A spare row and column, so dy = +-1 and dx = +1 never wrap into a cell
    # that holds points.
    ny = int(cy.max()) + 2
    key = cx * ny + cy
    counts = np.bincount(key, minlength=(int(cx.max()) + 2) * ny)
    order = np.argsort(key, kind="stable")          # point at each sorted position
    skey = key[order]
    start = np.cumsum(counts) - counts              # first sorted position of each cell
    pos = np.arange(n, dtype=np.int64)
    # Candidate ranges of sorted positions for each (lookup, point): first the
    # rest of the point's own cell, then its four half-neighbourhood cells.
    nkey = skey + np.array([dx * ny + dy for dx, dy in _HALF], dtype=np.int64)[:, None]
    lo = np.concatenate((pos + 1, start[nkey].ravel()))
    cnt = np.concatenate((start[skey] + counts[skey] - pos - 1, counts[nkey].ravel()))
    total = int(cnt.sum())
    if total == 0:
        return _EMPTY, _EMPTY, np.zeros(0)
    p = np.repeat(_positions(n), cnt)
    q = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt) + np.arange(total)
    i, j = order[p], order[q]
    dx, dy = x[i] - x[j], y[i] - y[j]
    near = np.flatnonzero(dx * dx + dy * dy <= radius * radius * _MARGIN)
    i, j = i[near], j[near]
    a, b = np.minimum(i, j), np.maximum(i, j)
    d = np.hypot(x[a] - x[b], y[a] - y[b])
    keep = d <= radius
    a, b, d = a[keep], b[keep], d[keep]
    srt = np.argsort(a * n + b)                     # (a, b) is unique: one key suffices
    return a[srt], b[srt], d[srt]
