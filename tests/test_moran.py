"""Moran's I (orchestrator/observing/moran.py) against closed-form cases, a brute-force
double sum written here from the definition, and esda/libpysal."""
import math
import warnings

import numpy as np
import pytest

from subcdm.orchestrator.observing.moran import expected_i, moran_i, moran_test


def brute_force(grid, queen=False, row_standardise=True):
    """I = n/S0 * sum_ij w_ij z_i z_j / sum_i z_i^2 with an explicit n x n weight matrix."""
    g = np.asarray(grid, float)
    rows, cols = g.shape
    n = rows * cols
    w = np.zeros((n, n))
    for r in range(rows):
        for c in range(cols):
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    if (dr, dc) == (0, 0) or (not queen and dr and dc):
                        continue
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < rows and 0 <= cc < cols:
                        w[r * cols + c, rr * cols + cc] = 1.0
    if row_standardise:
        w = w / w.sum(axis=1, keepdims=True)
    z = g.ravel() - g.mean()
    return n / w.sum() * (z @ w @ z) / (z @ z)


def checkerboard(rows, cols):
    return np.indices((rows, cols)).sum(axis=0) % 2


@pytest.mark.parametrize("shape", [(2, 2), (6, 6), (5, 8), (40, 40)])
@pytest.mark.parametrize("transform", ["r", "b"])
def test_checkerboard_is_minus_one_with_rook_weights(shape, transform):
    # every rook neighbour has the opposite sign: sum_j w_ij z_j = -z_i (binary, r: both)
    assert moran_i(checkerboard(*shape), "rook", transform) == pytest.approx(-1.0, abs=1e-12)


def test_half_split_closed_form_binary_rook():
    # left half 1, right half 0 on r x c (c even): z = +-1/2, S0 = 2(r(c-1) + c(r-1)) ordered
    # joins, 2r of them cross the boundary: I = 1 - 4r/S0
    for r, c in [(4, 4), (6, 10), (40, 40)]:
        g = np.zeros((r, c))
        g[:, : c // 2] = 1
        s0 = 2 * (r * (c - 1) + c * (r - 1))
        assert moran_i(g, "rook", "b") == pytest.approx(1 - 4 * r / s0, abs=1e-12)


def test_stripes_on_a_square_grid_are_zero_binary_rook():
    # alternating columns: the n(n-1) vertical joins agree, the n(n-1) horizontal ones disagree
    for n in (4, 7, 40):
        g = np.indices((n, n))[1] % 2
        assert moran_i(g, "rook", "b") == pytest.approx(0.0, abs=1e-12)
        # with queen weights the diagonal joins disagree too: I < 0
        assert moran_i(g, "queen", "b") < 0


def test_single_hot_cell_closed_form():
    # one cell of 1 in an n-cell grid, interior, binary rook: z_hot = 1 - 1/n, others -1/n;
    # sum_ij w z z = 2*4*z_hot*(-1/n) + (S0 - 8)(1/n^2); sum z^2 = 1 - 1/n
    rows = cols = 5
    n = rows * cols
    g = np.zeros((rows, cols))
    g[2, 2] = 1
    s0 = 2 * (rows * (cols - 1) + cols * (rows - 1))
    zh, zo = 1 - 1 / n, -1 / n
    num = 8 * zh * zo + (s0 - 8) * zo * zo
    expected = n / s0 * num / (zh ** 2 + (n - 1) * zo ** 2)
    assert moran_i(g, "rook", "b") == pytest.approx(expected, abs=1e-12)


def test_constant_grid_is_nan_and_smooth_gradient_positive():
    assert math.isnan(moran_i(np.full((5, 5), 3.0)))
    ramp = np.add.outer(np.arange(10), np.arange(10)).astype(float)
    assert moran_i(ramp) > 0.8


@pytest.mark.parametrize("shape", [(3, 3), (5, 7), (12, 9)])
@pytest.mark.parametrize("queen", [False, True])
@pytest.mark.parametrize("transform", ["r", "b"])
def test_matches_brute_force(shape, queen, transform):
    rng = np.random.default_rng(hash((shape, queen, transform)) % 2 ** 32)
    for _ in range(3):
        g = rng.poisson(2.0, size=shape)
        got = moran_i(g, "queen" if queen else "rook", transform)
        assert got == pytest.approx(brute_force(g, queen, transform == "r"), abs=1e-12)


@pytest.mark.slow          # importing esda and libpysal alone takes seconds
@pytest.mark.parametrize("shape", [(4, 6), (10, 10), (40, 40)])
@pytest.mark.parametrize("rook", [True, False])
@pytest.mark.parametrize("transform", ["r", "b"])
def test_matches_esda(shape, rook, transform):
    import esda          # the independent implementation (the test extras)
    import libpysal
    rng = np.random.default_rng(7)
    g = rng.poisson(1.5, size=shape).astype(float)
    g[: shape[0] // 2, : shape[1] // 2] += 3     # some clustering
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w = libpysal.weights.lat2W(shape[0], shape[1], rook=rook)   # ids row-major
        ref = esda.Moran(g.ravel(), w, transformation=transform, permutations=0)
    assert moran_i(g, "rook" if rook else "queen", transform) == pytest.approx(ref.I, abs=1e-10)
    assert expected_i(g.size) == pytest.approx(ref.EI, abs=1e-12)


def test_permutation_test_clustered_vs_random():
    rng = np.random.default_rng(3)
    clustered = np.zeros((12, 12))
    clustered[:6, :6] = 1
    t = moran_test(clustered, permutations=199, seed=1)
    assert t["I"] > 0.5 and t["p_sim"] == pytest.approx(1 / 200)
    noise = moran_test(rng.random((12, 12)), permutations=199, seed=1)
    assert noise["p_sim"] > 0.01
    assert abs(noise["mean_perm"] - expected_i(144)) < 0.02
