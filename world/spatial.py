"""Uniform-grid neighbour search: all pairs within a radius in O(N) for a
bounded density, instead of comparing all N^2 pairs."""
from __future__ import annotations

import numpy as np

# Half of the 3x3 neighbourhood, so each unordered pair is visited once.
_HALF = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))
_EMPTY = np.zeros(0, dtype=np.int64)


def pairs_within(xy: np.ndarray, radius: float):
    """Index pairs (i, j), i < j, with |xy[i] - xy[j]| <= radius, sorted by
    (i, j), and their distances."""
    n = len(xy)
    if n < 2:
        return _EMPTY, _EMPTY, np.zeros(0)
    cell = np.floor(xy / radius).astype(np.int64)
    cell -= cell.min(axis=0)
    ny = int(cell[:, 1].max()) + 2          # a spare row so dy = +-1 never wraps
    key = cell[:, 0] * ny + cell[:, 1]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    ii, jj = [], []
    arange_n = np.arange(n)
    for dx, dy in _HALF:
        nkey = key + dx * ny + dy
        lo = np.searchsorted(skey, nkey, "left")
        counts = np.searchsorted(skey, nkey, "right") - lo
        total = int(counts.sum())
        if total == 0:
            continue
        i = np.repeat(arange_n, counts)
        offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
        j = order[np.repeat(lo, counts) + offsets]
        if dx == 0 and dy == 0:
            keep = i < j
            i, j = i[keep], j[keep]
        ii.append(i)
        jj.append(j)
    if not ii:
        return _EMPTY, _EMPTY, np.zeros(0)
    i = np.concatenate(ii)
    j = np.concatenate(jj)
    a, b = np.minimum(i, j), np.maximum(i, j)
    d = np.hypot(xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1])
    keep = d <= radius
    a, b, d = a[keep], b[keep], d[keep]
    srt = np.lexsort((b, a))
    return a[srt], b[srt], d[srt]
