"""The statistics behind the report's verdicts (numpy only, seeded, so the
same rows always give the same file).

- proportions: Wilson's score interval, and Newcombe's hybrid score interval
  for a difference of two proportions (method 10 of Newcombe 1998);
- trends: Spearman's rho with a one-sided permutation p-value;
- paired comparisons (a disturbed run against the baseline run of the same
  seed, floor and start): the mean paired difference with a percentile
  bootstrap interval and a one-sided sign-flip permutation p-value;
- least-squares lines.
"""
from __future__ import annotations

import math

import numpy as np

ALPHA = 0.05                     # one-sided level of every test
PERMUTATIONS = 4000
BOOTSTRAP = 4000


def wilson(k: int, n: int, z: float = 1.96):
    """95 % Wilson score interval of k successes in n (nan, nan for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def newcombe(k1: int, n1: int, k2: int, n2: int, z: float = 1.96):
    """Difference p1 - p2 and its 95 % interval (Newcombe's hybrid score
    interval, from the two Wilson intervals; no continuity correction)."""
    if not n1 or not n2:
        return math.nan, math.nan, math.nan
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson(k1, n1, z)
    l2, u2 = wilson(k2, n2, z)
    d = p1 - p2
    return (d, d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
            d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2))


def ranks(x) -> np.ndarray:
    x = np.asarray(x, float)
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):                # ties share their mean rank
        m = x == v
        r[m] = r[m].mean()
    return r


def spearman_trend(x, y, seed: int = 9):
    """Spearman's rho of (x, y) and the one-sided permutation p-value of
    rho >= observed (seeded, so reproducible)."""
    if len(x) < 3 or len(set(x)) < 2 or len(set(y)) < 2:
        return math.nan, math.nan
    rx, ry = ranks(x), ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt((rx * rx).sum() * (ry * ry).sum())
    rho = float((rx * ry).sum() / den)
    rng = np.random.default_rng(seed)
    perm = np.array([(rx * rng.permutation(ry)).sum() / den for _ in range(PERMUTATIONS)])
    p = float((1 + np.sum(perm >= rho - 1e-12)) / (PERMUTATIONS + 1))
    return rho, p


def linear_fit(x, y):
    """Least squares y = a + b x: (a, b, r^2)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3 or np.ptp(x) == 0:
        return math.nan, math.nan, math.nan
    b, a = np.polyfit(x, y, 1)
    res = y - (a + b * x)
    tot = ((y - y.mean()) ** 2).sum()
    return float(a), float(b), float(1 - (res ** 2).sum() / tot) if tot > 0 else math.nan


def slope(x, y) -> float:
    """Least-squares slope of y on x (nan with fewer than two distinct x)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 2 or np.ptp(x) == 0:
        return math.nan
    return float(np.polyfit(x, y, 1)[0])


class Paired:
    """Paired differences d_i = disturbed_i - baseline_i (same seed): their
    mean with a 95 % percentile bootstrap interval, the mean relative change
    (mean d / mean baseline) with its interval from the same resamples, and
    one-sided sign-flip permutation p-values for mean d > 0 and < 0."""

    __slots__ = ("n", "mean", "lo", "hi", "rel", "rel_lo", "rel_hi", "p_up", "p_down", "base")

    def __init__(self, disturbed, baseline, seed: int = 11):
        d = np.asarray(disturbed, float) - np.asarray(baseline, float)
        b = np.asarray(baseline, float)
        self.n = len(d)
        self.base = float(b.mean()) if self.n else math.nan
        if self.n < 2:
            self.mean = float(d.mean()) if self.n else math.nan
            self.lo = self.hi = self.rel = self.rel_lo = self.rel_hi = math.nan
            self.p_up = self.p_down = math.nan
            return
        rng = np.random.default_rng(seed)
        self.mean = float(d.mean())
        idx = rng.integers(0, self.n, size=(BOOTSTRAP, self.n))
        means = d[idx].mean(axis=1)
        self.lo, self.hi = (float(v) for v in np.percentile(means, [2.5, 97.5]))
        bm = b[idx].mean(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(bm > 0, means / bm, np.nan)
        self.rel = self.mean / self.base if self.base > 0 else math.nan
        self.rel_lo, self.rel_hi = (float(v) for v in np.nanpercentile(rel, [2.5, 97.5])) \
            if np.isfinite(rel).any() else (math.nan, math.nan)
        signs = rng.choice((-1.0, 1.0), size=(PERMUTATIONS, self.n))
        flipped = (signs * np.abs(d)).mean(axis=1)
        self.p_up = float((1 + np.sum(flipped >= self.mean - 1e-12)) / (PERMUTATIONS + 1))
        self.p_down = float((1 + np.sum(flipped <= self.mean + 1e-12)) / (PERMUTATIONS + 1))

    @property
    def up(self) -> bool:
        """Significantly above the baseline (one-sided, ALPHA)."""
        return self.p_up < ALPHA

    @property
    def down(self) -> bool:
        return self.p_down < ALPHA

    def text(self, unit: str = "", nd: int = 1, relative: bool = True) -> str:
        if self.n == 0:
            return "no pairs"
        f = f"{{:+.{nd}f}}"
        s = f"{f.format(self.mean)}{unit} [{f.format(self.lo)}, {f.format(self.hi)}]"
        if relative and not math.isnan(self.rel):
            s += f" ({100 * self.rel:+.0f} % [{100 * self.rel_lo:+.0f}, {100 * self.rel_hi:+.0f}])"
        return s + f", n {self.n}"


def p_text(p) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def spread(values, nd=1) -> str:
    """median [p25, p75] (min-max) of the values, or '-'."""
    v = [x for x in values if x is not None]
    if not v:
        return "-"
    q = np.percentile(v, [0, 25, 50, 75, 100])
    f = f"{{:.{nd}f}}"
    if len(v) == 1:
        return f.format(q[2])
    return (f"{f.format(q[2])} [{f.format(q[1])}, {f.format(q[3])}] "
            f"({f.format(q[0])}-{f.format(q[4])})")
