"""The paper's robustness claims (R1-R4) against a disturbance sweep.

Every comparison is paired: a disturbed run against the baseline run of the
same strategy, black fraction and seed (same floor, same start), pooled over
the black fractions the sweep has. Each claim is made of parts
(orchestrator/reports/verdict.py); a part "holds" when the effect has the
claimed direction and is significant (one-sided, p < 0.05), is "not shown"
when it has the claimed direction but is not significant, and "does not hold"
when it has the opposite direction. A claim takes its worst part's status, so
every verdict can fail.

- R1 perception noise: DM robots and decision time grow with the noise level
  (Spearman, at each black fraction), accuracy up to moderate noise
  non-inferior to the baseline pooled over the black fractions and at none
  significantly below it (the test of the accuracy claim);
- R2 reduced communication (comm-period-10, comm-reduced): decisions slower;
  the leader-based subset smaller and less often correct; the distributed
  subset larger;
- R3 faulty robots: the leader-based DM count drops, and more than the
  distributed one (paired by seed across strategies); the distributed one by
  about the fault rate f: a significant drop whose 95 % interval of the
  relative change lies within -f +- f/2 (FAULT_MARGIN: a drop nearer to f than
  to no drop or to twice f), "does not hold" when the interval lies wholly
  outside that window (a drop significantly smaller, or larger, than about f);
- R4 spatial distribution: per grid size, the leader-based DM robots'
  Moran's I significantly above the distributed one's and above the whole
  swarm's (clustered), and the distributed one "even": between 0 and the
  whole swarm's, within half the leader-based excess over the whole swarm
  (absolute distances: a checkerboard, I < 0, is not even). Two readings of
  "Moran's I over one hundred runs" are computed: the mean of the per-run
  indices (the verdict's) and one index of the coverage pooled over the runs.
"""
from __future__ import annotations

import math

import numpy as np

from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of
from subcdm.orchestrator.observing.moran import moran_i
from subcdm.orchestrator.reports.rows import (STRATEGY_LABEL as LABEL, accuracy, decision_time,
                                       ends_at_decision, scenario_of, tally_text)
from subcdm.orchestrator.reports.stats import ALPHA, BOOTSTRAP, Paired, newcombe, p_text, spearman_trend
from subcdm.orchestrator.reports.verdict import (FAILS, HOLDS, NOT_SHOWN, Parts, check_judgeable,
                                          not_measured)

ROBUSTNESS_REPS = 20             # pairs per (strategy, scenario, black) for a verdict
MORAN_RUNS = 100                 # runs per strategy (the paper's count)
# R3: "about the fault rate" f: within f x FAULT_MARGIN of it. Half of f is the
# widest margin that still tells the fault rate from both alternatives the
# claim is against (no drop at all, and twice the fault rate): a value counts
# as "about f" when it is nearer to f than to either.
FAULT_MARGIN = 0.5
ACCURACY_MARGIN = 0.10           # R1: non-inferiority of the accuracy under noise
MODERATE_NOISE = 0.20            # R1: "low and moderate" noise: up to this level
R2_SCENARIOS = ("comm-period-10", "comm-reduced")
R3_SCENARIO = "faulty-robots"
MORAN_GRIDS = (40, 20, 10, 8)
# R4: "even" means within this share of the leader-based excess over the whole
# swarm (the midpoint between the whole swarm's index and the clustered one)
EVEN_SHARE = 0.5

CLAIMS = {
    "R1": ("Perception noise: both strategies adapt to noise as to difficulty: the subset grows "
           "with the noise level, convergence slows, accuracy holds at low and moderate noise."),
    "R2": ("Reduced communication: decisions slow down; the leader-based subset shrinks and its "
           "decision quality drops; the distributed strategy takes more robots into the subset."),
    "R3": ("Faulty robots (any robot, the leader included, fails briefly with 10 % probability): "
           "the leader-based DM count drops noticeably; the distributed one only by about the "
           "fault rate."),
    "R4": ("Spatial distribution: leader-based DM robots cluster (high Moran's I), distributed "
           "ones cover the arena evenly (low Moran's I)."),
}
NAMES = {"R1": "R1 Perception noise", "R2": "R2 Reduced communication", "R3": "R3 Faulty robots",
         "R4": "R4 Spatial distribution"}


def _cfg(row) -> dict:
    return row.get("config") or {}


def noise_level(row):
    """The ground-noise level of a run disturbed by noise alone (0 for the
    baseline), else None."""
    cfg = _cfg(row)
    comm, faults = cfg.get("comm", {}), cfg.get("faults", {})
    if comm.get("drop", 0) or comm.get("period", 1) != 1 or faults.get(
            "malfunction_up_mean_s", 0) or faults.get("malfunction_prob", 0) or faults.get(
            "crash_robots", 0) or faults.get("leader_down_at_s", -1) >= 0:
        return None
    return float(cfg.get("noise", {}).get("ground", 0.0))


def dm(row):
    return row.get("dm_robots_steady")


def correct(row):
    return 1.0 if row.get("correct") is True else 0.0


def undecided(row):
    return 1.0 if row.get("decision") is None else 0.0


def _key(row):
    return row["black"], row["seed"]


class Cells:
    """The disturbance sweep's adaptive rows, indexed by (strategy, scenario)
    and by (black, seed) within each."""

    def __init__(self, rows):
        self.rows = [r for r in rows if fixed_s_of(r) == 0 and ends_at_decision(r)]
        self.by = {}
        for r in self.rows:
            self.by.setdefault((r["strategy"], scenario_of(r)), {})[_key(r)] = r

    def get(self, strategy, scenario):
        return self.by.get((strategy, scenario), {})

    def keys(self, strategy, scenario, base="baseline"):
        return sorted(set(self.get(strategy, scenario)) & set(self.get(strategy, base)))

    def paired(self, strategy, scenario, value, base="baseline"):
        """(disturbed, baseline) values of the pairs, pooled over blacks."""
        d, b = self.get(strategy, scenario), self.get(strategy, base)
        keys = self.keys(strategy, scenario, base)
        return [value(d[k]) for k in keys], [value(b[k]) for k in keys]

    def paired_rows(self, strategy, scenario, base="baseline"):
        d, b = self.get(strategy, scenario), self.get(strategy, base)
        keys = self.keys(strategy, scenario, base)
        return [d[k] for k in keys], [b[k] for k in keys]

    def least_pairs(self, strategies, scenarios):
        counts = []
        for s in strategies:
            for sc in scenarios:
                d, b = self.get(s, sc), self.get(s, "baseline")
                for black in {k[0] for k in d}:
                    counts.append(sum(1 for k in d if k[0] == black and k in b))
        return min(counts, default=0)

    def blacks(self):
        return sorted({r["black"] for r in self.rows})


def _indicative(n: int, need: int, what: str) -> str:
    return "" if n >= need else f"{n} {what} at the thinnest cell (< {need})"


def _judged(key):
    def wrap(fn):
        def judged(rows):
            rows = list(rows)
            check_judgeable(rows, f"{key} claim")
            return fn(rows)
        judged.__name__, judged.__doc__ = fn.__name__, fn.__doc__
        return judged
    return wrap


# ----------------------------------------------------------------------- R1

def _low_noise_accuracy(rows):
    """(low-noise rows, baseline rows, Newcombe difference, lo, hi); None
    without both."""
    base = [r for r in rows if noise_level(r) == 0.0]
    low = [r for r in rows if 0.0 < noise_level(r) <= MODERATE_NOISE]
    if not (base and low):
        return None
    kl, nl = accuracy(low)[1:]
    kb, nb = accuracy(base)[1:]
    return (low, base) + tuple(newcombe(kl, nl, kb, nb))


@_judged("R1")
def claim_noise(rows):
    cells = Cells(rows)
    noisy = [r for r in cells.rows if noise_level(r) is not None]
    # only the black fractions the noise was swept at (the ratio sweep's
    # baselines at other fractions have nothing to compare with)
    swept = {r["black"] for r in noisy if noise_level(r) > 0}
    noisy = [r for r in noisy if r["black"] in swept]
    levels = sorted({noise_level(r) for r in noisy})
    if len(levels) < 3 or 0.0 not in levels:
        return not_measured("R1", "needs the baseline and two noise levels or more")
    parts, measured = Parts(), []
    detail = ["| strategy | black | noise | runs | DM robots steady, median | decision time s, "
              "median (undecided at the limit) | correct (wrong, undecided) |",
              "|---|---|---|---|---|---|---|"]
    least = None
    for s in ("leader", "distributed", "swarm"):
        sr = [r for r in noisy if r["strategy"] == s]
        if not sr:
            continue
        for black in sorted({r["black"] for r in sr}):
            br = [r for r in sr if r["black"] == black]
            for lv in levels:
                lr = [r for r in br if noise_level(r) == lv]
                if not lr:
                    continue
                least = len(lr) if least is None else min(least, len(lr))
                detail.append(f"| {LABEL[s]} | {black:.2f} | {lv:.2f} | {len(lr)} | "
                              f"{np.median([dm(r) for r in lr]):.1f} | "
                              f"{np.median([decision_time(r) for r in lr]):.0f} | {tally_text(lr)} |")
            if s == "swarm":
                continue
            x = [noise_level(r) for r in br]
            rho_dm, p_dm = spearman_trend(x, [dm(r) for r in br])
            rho_t, p_t = spearman_trend(x, [decision_time(r) for r in br])
            tag = f"{LABEL[s]} at {black:.2f}"
            parts.direction(f"{s}/{black:.2f}/dm", rho_dm, p_dm < ALPHA, True,
                            f"{tag}: DM robots vs noise rho {rho_dm:.2f} (p {p_text(p_dm)})",
                            n=len(br), p=p_dm)
            parts.direction(f"{s}/{black:.2f}/time", rho_t, p_t < ALPHA, True,
                            f"{tag}: decision time vs noise rho {rho_t:.2f} (p {p_text(p_t)})",
                            n=len(br), p=p_t)
            measured.append(f"{tag}: DM robots rho {rho_dm:.2f} (p {p_text(p_dm)}), decision time "
                            f"rho {rho_t:.2f} (p {p_text(p_t)})")
            acc = _low_noise_accuracy(br)
            if acc:
                # at each black fraction: not significantly below the baseline
                low, base, d, lo, hi = acc
                text = (f"{tag}: accuracy at noise <= {MODERATE_NOISE:.2f} {tally_text(low)} against "
                        f"{tally_text(base)} at none ({100 * d:+.0f} points [{100 * lo:+.0f}, "
                        f"{100 * hi:+.0f}])")
                measured.append(text)
                parts.add(f"{s}/{black:.2f}/accuracy", FAILS if hi < 0 else HOLDS,
                          text + (", significantly below the baseline" if hi < 0 else ""),
                          d, lo, hi, len(low))
        # pooled over the black fractions: non-inferior with the margin (the
        # test of the accuracy claim: inferior only wholly beyond the margin,
        # so a small significant loss within it is non-inferior; against 20
        # baseline runs per fraction one wrong run of 40 already leaves it
        # not shown: 39/40 against 20/20 has a lower bound of -12.9 points)
        acc = _low_noise_accuracy(sr) if s != "swarm" else None
        if acc:
            low, base, d, lo, hi = acc
            text = (f"{LABEL[s]}, pooled over the black fractions: accuracy at low and moderate "
                    f"noise {tally_text(low)} against {tally_text(base)} at none, {100 * d:+.1f} points "
                    f"[{100 * lo:+.1f}, {100 * hi:+.1f}] (non-inferiority margin "
                    f"{100 * ACCURACY_MARGIN:.0f})")
            measured.append(text)
            parts.add(f"{s}/pooled/accuracy",
                      FAILS if hi < -ACCURACY_MARGIN else NOT_SHOWN if lo <= -ACCURACY_MARGIN
                      else HOLDS,
                      text, d, lo, hi, len(low))
    return parts.verdict("R1", "; ".join(measured) + f" (noise levels "
                         f"{', '.join(f'{v:g}' for v in levels)})", detail,
                         _indicative(least or 0, ROBUSTNESS_REPS, "runs"))


# ----------------------------------------------------------------------- R2

def dm_fixed_time(row):
    """DM robots over a fixed stretch, 100-450 s (not moved by when the
    decision fires); None where the run ended before or the row predates it."""
    return row.get("dm_robots_mean_100_450s")


def _paired_detail(cells, strategies, scenarios):
    detail = ["| strategy | scenario | pairs | DM robots at steady state, paired difference [95 %] "
              "(relative) | DM robots over 100-450 s, paired | decision time s, paired "
              "difference [95 %] | correct (wrong, undecided), disturbed / baseline |",
              "|---|---|---|---|---|---|---|"]
    for s in strategies:
        for sc in scenarios:
            pd = Paired(*cells.paired(s, sc, dm))
            if not pd.n:
                continue
            a, b = cells.paired(s, sc, dm_fixed_time)
            keep = [(x, y) for x, y in zip(a, b) if x is not None and y is not None]
            pf = Paired([x for x, _ in keep], [y for _, y in keep])
            pt = Paired(*cells.paired(s, sc, decision_time))
            rd, rb = cells.paired_rows(s, sc)
            detail.append(f"| {LABEL[s]} | {sc} | {pd.n} | {pd.text()} | "
                          f"{pf.text() if pf.n >= 2 else '-'} | {pt.text(' s', 0, False)} | "
                          f"{tally_text(rd)} / {tally_text(rb)} |")
    return detail


@_judged("R2")
def claim_comm(rows):
    cells = Cells(rows)
    present = [sc for sc in R2_SCENARIOS if any(cells.get(s, sc) for s in ("leader", "distributed"))]
    if not present or not cells.get("leader", "baseline") and not cells.get("distributed", "baseline"):
        return not_measured("R2", "needs comm-period-10 or comm-reduced and baseline runs")
    parts, measured = Parts(), []
    for sc in present:
        for s in ("leader", "distributed"):
            if not cells.get(s, sc):
                continue
            pt = Paired(*cells.paired(s, sc, decision_time))
            pd = Paired(*cells.paired(s, sc, dm))
            tag = f"{LABEL[s]}, {sc}"
            if pd.n < 2:
                parts.add(f"{s}/{sc}/pairs", NOT_SHOWN,
                          f"{tag}: fewer than two runs paired with a baseline run", n=pd.n)
                continue
            parts.direction(f"{s}/{sc}/time", pt.mean, pt.up, True,
                            f"{tag}: decision time {pt.text(' s', 0, False)}", lo=pt.lo, hi=pt.hi,
                            n=pt.n, p=pt.p_up)
            if s == "leader":
                parts.direction(f"{s}/{sc}/dm", pd.rel, pd.down, False,
                                f"{tag}: DM robots {pd.text()}", lo=pd.rel_lo, hi=pd.rel_hi,
                                n=pd.n, p=pd.p_down)
                rd, rb = cells.paired_rows(s, sc)
                kd, kb = sum(map(correct, rd)), sum(map(correct, rb))
                d, lo, hi = newcombe(int(kd), len(rd), int(kb), len(rb))
                parts.direction(f"{s}/{sc}/correct", d, hi < 0, False,
                                f"{tag}: correct {tally_text(rd)} against {tally_text(rb)} "
                                f"({100 * d:+.0f} points [{100 * lo:+.0f}, {100 * hi:+.0f}])",
                                lo=lo, hi=hi, n=len(rd))
            else:
                parts.direction(f"{s}/{sc}/dm", pd.rel, pd.up, True, f"{tag}: DM robots {pd.text()}",
                                lo=pd.rel_lo, hi=pd.rel_hi, n=pd.n, p=pd.p_up)
            measured.append(f"{tag}: DM robots {pd.text()}; decision time {pt.text(' s', 0, False)}")
    least = cells.least_pairs(("leader", "distributed"), present)
    detail = _paired_detail(cells, ("leader", "distributed", "swarm"),
                            present + [sc for sc in ("comm-drop-50",) if cells.get("leader", sc)
                                       or cells.get("distributed", sc)])
    return parts.verdict("R2", "; ".join(measured) + " (paired by seed and black fraction; mean "
                         "[95 % bootstrap])", detail, _indicative(least, ROBUSTNESS_REPS, "pairs"))


# ----------------------------------------------------------------------- R3

def _relative_change(cells, strategy, scenario):
    """Per (black, seed): (disturbed - baseline) / baseline DM robots."""
    d, b = cells.get(strategy, scenario), cells.get(strategy, "baseline")
    return {k: (dm(d[k]) - dm(b[k])) / dm(b[k]) for k in set(d) & set(b) if dm(b[k])}


def fault_rate_status(lo: float, hi: float, f: float) -> str:
    """"Drops by about the fault rate f": the 95 % interval [lo, hi] of the
    relative change wholly within -f +- FAULT_MARGIN f (so also wholly below
    0: a significant drop) holds; wholly outside that window (a drop
    significantly smaller or larger than about f, no drop at all included)
    does not hold; otherwise the runs cannot tell."""
    if math.isnan(lo) or math.isnan(hi):
        return NOT_SHOWN
    low, high = -f - FAULT_MARGIN * f, -f + FAULT_MARGIN * f
    if low <= lo and hi <= high:
        return HOLDS
    if lo > high or hi < low:
        return FAILS
    return NOT_SHOWN


@_judged("R3")
def claim_faults(rows):
    cells = Cells(rows)
    if not cells.get("leader", R3_SCENARIO) or not cells.get("distributed", R3_SCENARIO):
        return not_measured("R3", "needs faulty-robots runs of both strategies and their baselines")
    parts, measured = Parts(), []
    down = [r.get("robot_time_down_fraction") for r in cells.get("distributed", R3_SCENARIO).values()
            if r.get("robot_time_down_fraction") is not None]
    f = float(np.mean(down)) if down else 0.1
    pl = Paired(*cells.paired("leader", R3_SCENARIO, dm))
    pdist = Paired(*cells.paired("distributed", R3_SCENARIO, dm))
    if pl.n < 2 or pdist.n < 2:
        return not_measured("R3", "needs faulty-robots runs paired by seed with baseline runs")
    parts.direction("leader/dm", pl.rel, pl.down, False, f"leader-based DM robots {pl.text()}",
                    lo=pl.rel_lo, hi=pl.rel_hi, n=pl.n, p=pl.p_down)
    rl = _relative_change(cells, "leader", R3_SCENARIO)
    rd = _relative_change(cells, "distributed", R3_SCENARIO)
    both = sorted(set(rl) & set(rd))
    cross = Paired([rl[k] for k in both], [rd[k] for k in both])
    parts.direction("leader-vs-distributed", cross.mean, cross.down, False,
                    f"the leader-based relative change minus the distributed one, per seed "
                    f"{100 * cross.mean:+.0f} points [{100 * cross.lo:+.0f}, {100 * cross.hi:+.0f}] "
                    f"(n {cross.n}, p {p_text(cross.p_down)})", lo=cross.lo, hi=cross.hi,
                    n=cross.n, p=cross.p_down)
    status = fault_rate_status(pdist.rel_lo, pdist.rel_hi, f)
    low, high = -f - FAULT_MARGIN * f, -f + FAULT_MARGIN * f
    where = ("within" if status == HOLDS else "wholly above" if pdist.rel_lo > high else
             "wholly below" if pdist.rel_hi < low else "not wholly within")
    parts.add("distributed/fault-rate", status,
              f"distributed DM robots {100 * pdist.rel:+.0f} % [{100 * pdist.rel_lo:+.0f}, "
              f"{100 * pdist.rel_hi:+.0f}], {where} minus the fault rate +- half of it "
              f"([{100 * low:.1f}, {100 * high:.1f}] %; {100 * f:.1f} % of robot-time down)"
              + (f"; the fault rate itself is outside the interval" if not
                 pdist.rel_lo <= -f <= pdist.rel_hi else ""),
              pdist.rel, pdist.rel_lo, pdist.rel_hi, pdist.n)
    measured.append(f"DM robots, paired: leader-based {pl.text()}, distributed {pdist.text()}; "
                    f"robot-time down {100 * f:.1f} %")
    lc = [r.get("leader_changes") for r in cells.get("leader", R3_SCENARIO).values()
          if r.get("leader_changes") is not None]
    if lc:
        measured.append(f"leader changes per run: median {np.median(lc):.0f}, "
                        f"{sum(1 for v in lc if v)} of {len(lc)} runs with one or more")
    least = cells.least_pairs(("leader", "distributed"), (R3_SCENARIO,))
    detail = _paired_detail(cells, ("leader", "distributed", "swarm"), (R3_SCENARIO,))
    return parts.verdict("R3", "; ".join(measured), detail,
                         _indicative(least, ROBUSTNESS_REPS, "pairs"),
                         numbers={"fault_rate": f})


# ----------------------------------------------------------------------- R4

def regrid(counts, cells: int):
    """Coverage counts summed into cells x cells blocks (None if the stored
    grid does not divide)."""
    c = np.asarray(counts, float)
    n = c.shape[0]
    if n % cells:
        return None
    f = n // cells
    return c.reshape(cells, f, cells, f).sum(axis=(1, 3))


def moran_at(row, cells: int):
    cov = row.get("coverage") or {}
    g = regrid(cov["counts"], cells) if cov.get("counts") else None
    if g is None:
        return None
    v = moran_i(g)
    return None if v != v else float(v)


def pooled_moran(rows, cells: int, jackknife: bool = False):
    """Moran's I of the coverage summed over the runs (the other reading of
    "over one hundred runs"), and with ``jackknife`` its delete-one jackknife
    standard error (a bootstrap would not do: resampling with replacement
    repeats runs, which makes the summed map rougher and biases its index
    down, below the full sample's own value)."""
    grids = [regrid(r["coverage"]["counts"], cells) for r in rows]
    grids = np.array([g for g in grids if g is not None])
    if not len(grids):
        return math.nan, math.nan
    total = grids.sum(axis=0)
    value = float(moran_i(total))
    n = len(grids)
    if not jackknife or n < 3:
        return value, math.nan
    loo = np.array([moran_i(total - g) for g in grids], float)
    return value, float(math.sqrt((n - 1) / n * np.nansum((loo - np.nanmean(loo)) ** 2)))


def fixed_window(row) -> bool:
    """The run went on at least as long as its coverage window (the paper's
    protocol: every run's coverage over the same stretch of time)."""
    window = (row.get("coverage") or {}).get("window_s") or 0
    return float(_cfg(row).get("decision", {}).get("min_time_s", 0) or 0) >= window > 0


def even_status(dist_vs_swarm: Paired, dist_mean_lo: float, dist_mean_hi: float,
                margin: float) -> str:
    """"Even": the distributed index between 0 and the whole swarm's, up to
    ``margin`` beyond either (absolute distances: an index well below 0, a
    checkerboard, is no more even than one well above the whole swarm's).
    Holds when the interval of (distributed - whole swarm) ends below +margin
    and that of the distributed mean above -margin; does not hold when either
    lies wholly beyond."""
    if margin <= 0 or math.isnan(dist_vs_swarm.lo):
        return FAILS if margin <= 0 else NOT_SHOWN
    if dist_vs_swarm.hi <= margin and dist_mean_lo >= -margin:
        return HOLDS
    if dist_vs_swarm.lo > margin or dist_mean_hi < -margin:
        return FAILS
    return NOT_SHOWN


def _mean_interval(values, seed: int = 13):
    v = np.asarray(values, float)
    if len(v) < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(BOOTSTRAP, len(v)))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


@_judged("R4")
def claim_spatial(rows):
    cov = [r for r in rows if (r.get("coverage") or {}).get("counts") and fixed_s_of(r) == 0
           and scenario_of(r) == "baseline"]
    # the runs with a fixed coverage window (sweeps/moran.toml), if any: a run
    # that ends at its decision covers less, and the three strategies decide
    # at very different times
    fixed = [r for r in cov if fixed_window(r)]
    protocol = "fixed coverage window" if fixed else "coverage until the run ended (not fixed)"
    cov = fixed or cov
    by_s = {s: {_key(r): r for r in cov if r["strategy"] == s} for s in ("leader", "distributed",
                                                                         "swarm")}
    if not by_s["leader"] or not by_s["distributed"]:
        return not_measured("R4", "needs coverage (`--coverage`) of leader-based and distributed runs")
    stored = len(next(iter(by_s["leader"].values()))["coverage"]["counts"])
    grids = [g for g in MORAN_GRIDS if g <= stored and stored % g == 0]
    parts, measured, numbers = Parts(), [], {}
    present = [s for s in ("leader", "distributed", "swarm") if by_s[s]]
    detail = ["| cells a side | " + " | ".join(f"{LABEL[s]}: per run, mean [95 %]" for s in present)
              + " | leader-based - distributed, paired [95 %] | "
              + " | ".join(f"{LABEL[s]}: pooled map (+- 1.96 jackknife s.e.)" for s in present)
              + " |",
              "|---|" + "---|" * (2 * len(present) + 1)]
    window = next(iter(by_s["leader"].values()))["coverage"].get("window_s")
    pooled_read = {}
    for g in grids:
        vals = {s: {k: moran_at(r, g) for k, r in rs.items()} for s, rs in by_s.items()}
        mean = {s: float(np.mean([v for v in vs.values() if v is not None])) if vs else math.nan
                for s, vs in vals.items()}
        ci = {s: _mean_interval([v for v in vs.values() if v is not None]) for s, vs in vals.items()}
        pooled = {s: pooled_moran(list(by_s[s].values()), g, jackknife=True) for s in present}
        numbers[g] = {"per_run": mean, "pooled": {s: v[0] for s, v in pooled.items()}}

        def paired(a, b):
            keys = sorted(k for k in set(vals[a]) & set(vals[b])
                          if vals[a][k] is not None and vals[b][k] is not None)
            return Paired([vals[a][k] for k in keys], [vals[b][k] for k in keys])
        pr = paired("leader", "distributed")
        parts.direction(f"{g}/leader-vs-distributed", pr.mean, pr.up, True,
                        f"{g}x{g}: leader-based minus distributed {pr.mean:+.3f} "
                        f"[{pr.lo:+.3f}, {pr.hi:+.3f}] (p {p_text(pr.p_up)})",
                        lo=pr.lo, hi=pr.hi, n=pr.n, p=pr.p_up)
        if by_s["swarm"]:
            pls = paired("leader", "swarm")
            parts.direction(f"{g}/leader-clusters", pls.mean, pls.up, True,
                            f"{g}x{g}: leader-based minus whole swarm {pls.mean:+.3f} "
                            f"[{pls.lo:+.3f}, {pls.hi:+.3f}] (p {p_text(pls.p_up)})",
                            lo=pls.lo, hi=pls.hi, n=pls.n, p=pls.p_up)
            pds = paired("distributed", "swarm")
            margin = EVEN_SHARE * (mean["leader"] - mean["swarm"])
            status = even_status(pds, *ci["distributed"], margin)
            parts.add(f"{g}/distributed-even", status,
                      f"{g}x{g}: distributed {mean['distributed']:.3f} "
                      f"[{ci['distributed'][0]:.3f}, {ci['distributed'][1]:.3f}], minus whole "
                      f"swarm {pds.mean:+.3f} [{pds.lo:+.3f}, {pds.hi:+.3f}]: "
                      f"{ {HOLDS: 'even', FAILS: 'not even', NOT_SHOWN: 'cannot tell'}[status]} "
                      f"(between 0 and the whole swarm's {mean['swarm']:.3f}, within "
                      f"{max(margin, 0):.3f} = half the leader-based excess)",
                      pds.mean, pds.lo, pds.hi, pds.n)
        if by_s["swarm"]:
            # the pooled reading, judged by the same rules with its jackknife
            # errors (shown, not the verdict's: see the module docstring)
            (pl, el), (ps, es), (pdv, ed) = pooled["leader"], pooled["swarm"], pooled["distributed"]
            half = EVEN_SHARE * (pl - ps)
            pooled_read[g] = (bool(pl - ps > 1.96 * math.hypot(el, es)),
                              bool(half > 0 and pdv - ps + 1.96 * math.hypot(ed, es) <= half
                                   and pdv - 1.96 * ed >= -half))
        detail.append(f"| {g} | " + " | ".join(
            f"{mean[s]:.3f} [{ci[s][0]:.3f}, {ci[s][1]:.3f}]" for s in present)
            + f" | {pr.mean:+.3f} [{pr.lo:+.3f}, {pr.hi:+.3f}] | " + " | ".join(
            f"{pooled[s][0]:.3f} (+- {1.96 * pooled[s][1]:.3f})" for s in present) + " |")
        measured.append(f"{g}x{g}: " + " / ".join(f"{mean[s]:.3f}" for s in present)
                        + " per run, " + " / ".join(f"{pooled[s][0]:.3f}" for s in present)
                        + " pooled")
    least = min(len(v) for v in by_s.values() if v)
    if pooled_read:
        measured.append(
            "under the pooled reading the leader-based map is above the whole swarm's "
            f"(significantly, jackknife) at {sum(c for c, _ in pooled_read.values())} of {len(pooled_read)} "
            "grids and the distributed one within the even window at "
            f"{sum(e for _, e in pooled_read.values())} of {len(pooled_read)}")
        numbers["pooled_reading"] = pooled_read
    return parts.verdict(
        "R4", ("Moran's I (" + " / ".join(LABEL[s] for s in present) + "): the mean of the "
               "per-run indices (the verdict's reading) and the index of the coverage pooled "
               f"over the runs; coverage window {window:g} s ({protocol}): " + "; ".join(measured)
               + f" ({', '.join(f'{len(v)} {LABEL[s]}' for s, v in by_s.items())} runs)"),
        detail, _indicative(least, MORAN_RUNS, "runs"), numbers=numbers)


ROBUSTNESS = (("R1", claim_noise), ("R2", claim_comm), ("R3", claim_faults), ("R4", claim_spatial))
