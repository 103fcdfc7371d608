"""Moran's I of a grid (numpy only): spatial autocorrelation of a coverage map.

    I = (n / S0) * sum_ij w_ij z_i z_j / sum_i z_i^2,   z = x - mean(x),  S0 = sum_ij w_ij

Weights are lattice contiguity over the grid's cells: ``rook`` (the 4 cells
sharing an edge) or ``queen`` (the 8 sharing an edge or a corner); no wrap-around
at the border. ``transform="r"`` row-standardises them (each cell's weights sum
to 1, so S0 = n; the report uses this: rook contiguity, row-standardised, the
same as ``esda.Moran(y, libpysal.weights.lat2W(rows, cols), transformation="r")``);
``transform="b"`` keeps binary weights.

I is +1 for perfect clustering, about E[I] = -1/(n-1) for spatial randomness,
and -1 for a checkerboard under rook weights. A constant grid has no variance:
its I is NaN.
"""
from __future__ import annotations

import math

import numpy as np

WEIGHTS = ("rook", "queen")
TRANSFORMS = ("r", "b")


def _offsets(weights: str):
    if weights == "rook":
        return ((-1, 0), (1, 0), (0, -1), (0, 1))
    if weights == "queen":
        return tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0))
    raise ValueError(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")


def _shifted(a: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """out[r, c] = a[r + dr, c + dc] where that cell exists, else 0."""
    out = np.zeros_like(a)
    rows, cols = a.shape
    r0, r1 = max(0, -dr), rows - max(0, dr)
    c0, c1 = max(0, -dc), cols - max(0, dc)
    if r0 < r1 and c0 < c1:
        out[r0:r1, c0:c1] = a[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
    return out


def lattice_lag(grid, weights: str = "rook", transform: str = "r"):
    """(spatial lag sum_j w_ij x_j per cell, S0) for a 2-D grid."""
    x = np.asarray(grid, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"expected a 2-D grid, got shape {x.shape}")
    if transform not in TRANSFORMS:
        raise ValueError(f"transform must be one of {', '.join(TRANSFORMS)}, got {transform!r}")
    ones = np.ones_like(x)
    lag = np.zeros_like(x)
    degree = np.zeros_like(x)
    for dr, dc in _offsets(weights):
        lag += _shifted(x, dr, dc)
        degree += _shifted(ones, dr, dc)
    if transform == "r":
        has = degree > 0
        lag = np.where(has, lag / np.where(has, degree, 1.0), 0.0)
        s0 = float(np.count_nonzero(has))
    else:
        s0 = float(degree.sum())
    return lag, s0


def moran_i(grid, weights: str = "rook", transform: str = "r") -> float:
    """Moran's I of a 2-D grid of values (e.g. DM-robot presence per cell)."""
    x = np.asarray(grid, dtype=np.float64)
    z = x - x.mean()
    denom = float((z * z).sum())
    lag, s0 = lattice_lag(z, weights, transform)
    if denom <= 1e-12 * max(1.0, float(np.abs(x).max(initial=0.0))) ** 2 or s0 == 0:
        return math.nan
    return float(x.size / s0 * (z * lag).sum() / denom)


def expected_i(n: int) -> float:
    """E[I] under spatial randomness."""
    return -1.0 / (n - 1)


def moran_test(grid, weights: str = "rook", transform: str = "r",
               permutations: int = 999, seed: int = 0) -> dict:
    """I, E[I] and a pseudo p-value from random permutations of the cells, as
    esda's ``p_sim``: (m + 1) / (permutations + 1), m the smaller of the counts
    of permuted I >= I and permuted I < I."""
    x = np.asarray(grid, dtype=np.float64)
    observed = moran_i(x, weights, transform)
    out = {"I": observed, "EI": expected_i(x.size), "weights": weights,
           "transform": transform, "permutations": permutations, "p_sim": None}
    if permutations and not math.isnan(observed):
        rng = np.random.default_rng(seed)
        flat = x.ravel()
        sims = np.array([moran_i(rng.permutation(flat).reshape(x.shape), weights, transform)
                         for _ in range(permutations)])
        above = int((sims >= observed).sum())
        extreme = min(above, permutations - above)
        out["p_sim"] = (extreme + 1) / (permutations + 1)
        out["mean_perm"] = float(sims.mean())
    return out
