"""The paper's robustness claims (R1-R4) against a disturbance sweep.

Every comparison is paired: a disturbed run against the baseline run of the
same strategy, black fraction and seed (same floor, same start), pooled over
the black fractions the sweep has. Each claim is made of parts; a part
"holds" when the effect has the claimed direction and is significant
(one-sided, p < 0.05), is "not shown" when it has the claimed direction but
is not significant, and "does not hold" when it has the opposite direction.
A claim takes its worst part's verdict, so every verdict can fail.

- R1 perception noise: DM robots and decision time grow with the noise level
  (Spearman, at each black fraction), accuracy up to moderate noise
  non-inferior to the baseline pooled over the black fractions and at none
  significantly below it (the test of the accuracy claim);
- R2 reduced communication (comm-period-10, comm-reduced): decisions slower;
  the leader-based subset smaller and less often correct; the distributed
  subset larger;
- R3 faulty robots: the leader-based DM count drops more than the
  distributed one (paired by seed across strategies); the distributed one by
  about the fault rate (equivalence: its 95 % interval of the relative change
  within +-10 points of minus the measured share of robot-time down);
- R4 spatial distribution: Moran's I of the DM-robot coverage higher for the
  leader-based strategy than for the distributed one at every grid size, and
  the distributed one nearer the whole swarm (the reference for "even").
"""
from __future__ import annotations

import math

import numpy as np

from orchestrator.experiments.sweep_spec import fixed_s_of
from orchestrator.observing.moran import moran_i
from orchestrator.reports.rows import (STRATEGY_LABEL as LABEL, accuracy, decision_time,
                                       ends_at_decision, scenario_of)
from orchestrator.reports.stats import ALPHA, Paired, newcombe, p_text, spearman_trend

ROBUSTNESS_REPS = 20             # pairs per (strategy, scenario, black) for a verdict
MORAN_RUNS = 100                 # runs per strategy (the paper's count)
EQUIVALENCE_MARGIN = 0.10        # R3: "about the fault rate", +- 10 points
ACCURACY_MARGIN = 0.10           # R1: non-inferiority of the accuracy under noise
MODERATE_NOISE = 0.20            # R1: "low and moderate" noise: up to this level
R2_SCENARIOS = ("comm-period-10", "comm-reduced")
R3_SCENARIO = "faulty-robots"
MORAN_GRIDS = (40, 20, 10, 8)
ORDER = {"holds": 0, "not shown": 1, "does not hold": 2}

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


def _key(row):
    return row["black"], row["seed"]


class Parts:
    """The parts of one claim: (status, text) each."""

    def __init__(self):
        self.items = []

    def add(self, status: str, text: str):
        self.items.append((status, text))

    def direction(self, effect: float, significant: bool, want_up: bool, text: str):
        right = effect > 0 if want_up else effect < 0
        self.add("holds" if right and significant else "not shown" if right else "does not hold",
                 text)

    def verdict(self, indicative: str = "") -> str:
        if not self.items:
            return None
        worst = max((s for s, _ in self.items), key=ORDER.get)
        bad = [t for s, t in self.items if s == worst]
        if worst == "holds":
            return "holds: every part, each significant (paired, one-sided p < 0.05)" + indicative
        return f"{worst}: " + "; ".join(bad) + indicative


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

    def paired(self, strategy, scenario, value, base="baseline"):
        """(disturbed, baseline) values of the pairs, pooled over blacks."""
        d, b = self.get(strategy, scenario), self.get(strategy, base)
        keys = sorted(set(d) & set(b))
        return [value(d[k]) for k in keys], [value(b[k]) for k in keys]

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
    return "" if n >= need else f"; indicative only: {n} {what} at the thinnest cell (< {need})"


# ----------------------------------------------------------------------- R1

def _low_noise_accuracy(rows):
    """(correct, runs) at noise up to MODERATE_NOISE, (correct, runs) at none,
    and the Newcombe difference with its interval; None without both."""
    base = [r for r in rows if noise_level(r) == 0.0]
    low = [r for r in rows if 0.0 < noise_level(r) <= MODERATE_NOISE]
    if not (base and low):
        return None
    kl, nl = accuracy(low)[1:]
    kb, nb = accuracy(base)[1:]
    return (kl, nl, kb, nb) + tuple(newcombe(kl, nl, kb, nb))


def claim_noise(rows):
    cells = Cells(rows)
    noisy = [r for r in cells.rows if noise_level(r) is not None]
    # only the black fractions the noise was swept at (the ratio sweep's
    # baselines at other fractions have nothing to compare with)
    swept = {r["black"] for r in noisy if noise_level(r) > 0}
    noisy = [r for r in noisy if r["black"] in swept]
    levels = sorted({noise_level(r) for r in noisy})
    if len(levels) < 3 or 0.0 not in levels:
        return None, "needs the baseline and two noise levels or more", []
    parts, measured = Parts(), []
    detail = ["| strategy | black | noise | runs | DM robots steady, median | decision time s, "
              "median (undecided at the limit) | correct |", "|---|---|---|---|---|---|---|"]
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
                k, n = accuracy(lr)[1:]
                least = n if least is None else min(least, n)
                detail.append(f"| {LABEL[s]} | {black:.2f} | {lv:.2f} | {n} | "
                              f"{np.median([dm(r) for r in lr]):.1f} | "
                              f"{np.median([decision_time(r) for r in lr]):.0f} | {k}/{n} |")
            if s == "swarm":
                continue
            x = [noise_level(r) for r in br]
            rho_dm, p_dm = spearman_trend(x, [dm(r) for r in br])
            rho_t, p_t = spearman_trend(x, [decision_time(r) for r in br])
            tag = f"{LABEL[s]} at {black:.2f}"
            parts.direction(rho_dm, p_dm < ALPHA, True,
                            f"{tag}: DM robots vs noise rho {rho_dm:.2f} (p {p_text(p_dm)})")
            parts.direction(rho_t, p_t < ALPHA, True,
                            f"{tag}: decision time vs noise rho {rho_t:.2f} (p {p_text(p_t)})")
            measured.append(f"{tag}: DM robots rho {rho_dm:.2f} (p {p_text(p_dm)}), decision time "
                            f"rho {rho_t:.2f} (p {p_text(p_t)})")
            acc = _low_noise_accuracy(br)
            if acc:
                # at each black fraction: not significantly below the baseline
                kl, nl, kb, nb, d, lo, hi = acc
                measured.append(f"{tag}: accuracy at noise <= {MODERATE_NOISE:.2f} {kl}/{nl} against "
                                f"{kb}/{nb} at none ({100 * d:+.0f} points [{100 * lo:+.0f}, "
                                f"{100 * hi:+.0f}])")
                if hi < 0:
                    parts.add("does not hold", f"{tag}: accuracy at low and moderate noise "
                              f"{100 * d:+.0f} points [{100 * lo:+.0f}, {100 * hi:+.0f}], "
                              f"significantly below the baseline")
        # pooled over the black fractions: non-inferior with the margin (the
        # test of the accuracy claim; against 20 baseline runs per fraction
        # one wrong run of 40 already fails it: 39/40 against 20/20 has a
        # lower bound of -12.9 points)
        acc = _low_noise_accuracy(sr) if s != "swarm" else None
        if acc:
            kl, nl, kb, nb, d, lo, hi = acc
            measured.append(f"{LABEL[s]}, pooled: accuracy at noise <= {MODERATE_NOISE:.2f} "
                            f"{kl}/{nl} against {kb}/{nb} at none ({100 * d:+.1f} points "
                            f"[{100 * lo:+.1f}, {100 * hi:+.1f}])")
            status = ("does not hold" if hi < 0 else
                      "not shown" if lo <= -ACCURACY_MARGIN else "holds")
            parts.add(status, f"{LABEL[s]}, pooled over the black fractions: accuracy at low and "
                      f"moderate noise {100 * d:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}] "
                      f"against the baseline (non-inferiority margin "
                      f"{100 * ACCURACY_MARGIN:.0f})")
    verdict = parts.verdict(_indicative(least or 0, ROBUSTNESS_REPS, "runs"))
    return verdict, "; ".join(measured) + f" (noise levels {', '.join(f'{v:g}' for v in levels)})", \
        detail


# ----------------------------------------------------------------------- R2

def dm_fixed_time(row):
    """DM robots over a fixed stretch, 100-450 s (not moved by when the
    decision fires); None where the run ended before or the row predates it."""
    return row.get("dm_robots_mean_100_450s")


def _paired_detail(cells, strategies, scenarios):
    detail = ["| strategy | scenario | pairs | DM robots at steady state, paired difference [95 %] "
              "(relative) | DM robots over 100-450 s, paired | decision time s, paired "
              "difference [95 %] | correct, disturbed / baseline |",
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
            c_d, c_b = cells.paired(s, sc, correct)
            detail.append(f"| {LABEL[s]} | {sc} | {pd.n} | {pd.text()} | "
                          f"{pf.text() if pf.n >= 2 else '-'} | {pt.text(' s', 0, False)} | "
                          f"{int(sum(c_d))}/{len(c_d)} / {int(sum(c_b))}/{len(c_b)} |")
    return detail


def claim_comm(rows):
    cells = Cells(rows)
    present = [sc for sc in R2_SCENARIOS if any(cells.get(s, sc) for s in ("leader", "distributed"))]
    if not present or not cells.get("leader", "baseline") and not cells.get("distributed", "baseline"):
        return None, "needs comm-period-10 or comm-reduced and baseline runs", []
    parts, measured = Parts(), []
    for sc in present:
        for s in ("leader", "distributed"):
            if not cells.get(s, sc):
                continue
            pt = Paired(*cells.paired(s, sc, decision_time))
            pd = Paired(*cells.paired(s, sc, dm))
            tag = f"{LABEL[s]}, {sc}"
            if pd.n < 2:
                parts.add("not shown", f"{tag}: fewer than two runs paired with a baseline run")
                continue
            parts.direction(pt.mean, pt.up, True, f"{tag}: decision time {pt.text(' s', 0, False)}")
            if s == "leader":
                parts.direction(pd.mean, pd.down, False, f"{tag}: DM robots {pd.text()}")
                c_d, c_b = cells.paired(s, sc, correct)
                d, lo, hi = newcombe(int(sum(c_d)), len(c_d), int(sum(c_b)), len(c_b))
                parts.direction(d, hi < 0, False, f"{tag}: correct {int(sum(c_d))}/{len(c_d)} "
                                f"against {int(sum(c_b))}/{len(c_b)} ({100 * d:+.0f} points "
                                f"[{100 * lo:+.0f}, {100 * hi:+.0f}])")
            else:
                parts.direction(pd.mean, pd.up, True, f"{tag}: DM robots {pd.text()}")
            measured.append(f"{tag}: DM robots {pd.text()}; decision time {pt.text(' s', 0, False)}")
    least = cells.least_pairs(("leader", "distributed"), present)
    verdict = parts.verdict(_indicative(least, ROBUSTNESS_REPS, "pairs"))
    detail = _paired_detail(cells, ("leader", "distributed", "swarm"),
                            present + [sc for sc in ("comm-drop-50",) if cells.get("leader", sc)
                                       or cells.get("distributed", sc)])
    return (verdict, "; ".join(measured) + " (paired by seed and black fraction; mean [95 % "
            "bootstrap])", detail)


# ----------------------------------------------------------------------- R3

def _relative_change(cells, strategy, scenario):
    """Per (black, seed): (disturbed - baseline) / baseline DM robots."""
    d, b = cells.get(strategy, scenario), cells.get(strategy, "baseline")
    return {k: (dm(d[k]) - dm(b[k])) / dm(b[k]) for k in set(d) & set(b) if dm(b[k])}


def claim_faults(rows):
    cells = Cells(rows)
    if not cells.get("leader", R3_SCENARIO) or not cells.get("distributed", R3_SCENARIO):
        return None, "needs faulty-robots runs of both strategies and their baselines", []
    parts, measured = Parts(), []
    down = [r.get("robot_time_down_fraction") for r in cells.get("distributed", R3_SCENARIO).values()
            if r.get("robot_time_down_fraction") is not None]
    f = float(np.mean(down)) if down else 0.1
    pl = Paired(*cells.paired("leader", R3_SCENARIO, dm))
    pdist = Paired(*cells.paired("distributed", R3_SCENARIO, dm))
    if pl.n < 2 or pdist.n < 2:
        return None, "needs faulty-robots runs paired by seed with baseline runs", []
    parts.direction(pl.mean, pl.down, False, f"leader-based DM robots {pl.text()}")
    rl = _relative_change(cells, "leader", R3_SCENARIO)
    rd = _relative_change(cells, "distributed", R3_SCENARIO)
    both = sorted(set(rl) & set(rd))
    cross = Paired([rl[k] for k in both], [rd[k] for k in both])
    parts.direction(cross.mean, cross.down, False,
                    f"the leader-based relative change minus the distributed one, per seed "
                    f"{100 * cross.mean:+.0f} points [{100 * cross.lo:+.0f}, {100 * cross.hi:+.0f}] "
                    f"(n {cross.n}, p {p_text(cross.p_down)})")
    lo_ok, hi_ok = -f - EQUIVALENCE_MARGIN, -f + EQUIVALENCE_MARGIN
    if math.isnan(pdist.rel_lo):
        status = "not shown"
    elif lo_ok <= pdist.rel_lo and pdist.rel_hi <= hi_ok:
        status = "holds"
    elif pdist.rel_hi < lo_ok or pdist.rel_lo > hi_ok:
        status = "does not hold"
    else:
        status = "not shown"
    parts.add(status, f"distributed DM robots {100 * pdist.rel:+.0f} % [{100 * pdist.rel_lo:+.0f}, "
              f"{100 * pdist.rel_hi:+.0f}] against minus the fault rate ({-100 * f:.1f} % of "
              f"robot-time down; equivalence within +-{100 * EQUIVALENCE_MARGIN:.0f} points)")
    measured.append(f"DM robots, paired: leader-based {pl.text()}, distributed {pdist.text()}; "
                    f"robot-time down {100 * f:.1f} %")
    lc = [r.get("leader_changes") for r in cells.get("leader", R3_SCENARIO).values()
          if r.get("leader_changes") is not None]
    if lc:
        measured.append(f"leader changes per run: median {np.median(lc):.0f}, "
                        f"{sum(1 for v in lc if v)} of {len(lc)} runs with one or more")
    least = cells.least_pairs(("leader", "distributed"), (R3_SCENARIO,))
    verdict = parts.verdict(_indicative(least, ROBUSTNESS_REPS, "pairs"))
    detail = _paired_detail(cells, ("leader", "distributed", "swarm"), (R3_SCENARIO,))
    return verdict, "; ".join(measured), detail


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


def fixed_window(row) -> bool:
    """The run went on at least as long as its coverage window (the paper's
    protocol: every run's coverage over the same stretch of time)."""
    window = (row.get("coverage") or {}).get("window_s") or 0
    return float(_cfg(row).get("decision", {}).get("min_time_s", 0) or 0) >= window > 0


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
        return None, "needs coverage (`--coverage`) of leader-based and distributed runs", []
    stored = len(next(iter(by_s["leader"].values()))["coverage"]["counts"])
    grids = [g for g in MORAN_GRIDS if g <= stored and stored % g == 0]
    parts, measured = Parts(), []
    detail = ["| cells a side | leader-based | distributed | whole swarm | leader - distributed, "
              "paired [95 %] |", "|---|---|---|---|---|"]
    window = next(iter(by_s["leader"].values()))["coverage"].get("window_s")
    for g in grids:
        vals = {s: {k: moran_at(r, g) for k, r in rs.items()} for s, rs in by_s.items()}
        med = {s: float(np.median([v for v in vs.values() if v is not None])) if vs else math.nan
               for s, vs in vals.items()}
        keys = sorted(k for k in set(vals["leader"]) & set(vals["distributed"])
                      if vals["leader"][k] is not None and vals["distributed"][k] is not None)
        pr = Paired([vals["leader"][k] for k in keys], [vals["distributed"][k] for k in keys])
        parts.direction(pr.mean, pr.up, True, f"{g}x{g}: leader-based minus distributed "
                        f"{pr.mean:+.3f} [{pr.lo:+.3f}, {pr.hi:+.3f}] (p {p_text(pr.p_up)})")
        if not math.isnan(med["swarm"]):
            gap_d, gap_l = med["distributed"] - med["swarm"], med["leader"] - med["swarm"]
            parts.add("holds" if gap_d <= 0.5 * gap_l else "does not hold",
                      f"{g}x{g}: the distributed strategy's median Moran's I {med['distributed']:.3f} "
                      f"{'is' if gap_d <= 0.5 * gap_l else 'is not'} nearer the whole swarm's "
                      f"({med['swarm']:.3f}) than half the leader-based gap ({med['leader']:.3f})")
        detail.append(f"| {g} | {med['leader']:.3f} | {med['distributed']:.3f} | "
                      f"{med['swarm']:.3f} | {pr.mean:+.3f} [{pr.lo:+.3f}, {pr.hi:+.3f}] |")
        measured.append(f"{g}x{g}: {med['leader']:.3f} / {med['distributed']:.3f} / "
                        f"{med['swarm']:.3f}")
    least = min(len(v) for v in by_s.values() if v)
    verdict = parts.verdict(_indicative(least, MORAN_RUNS, "runs"))
    return verdict, ("median Moran's I per run (leader-based / distributed / whole swarm), "
                     f"coverage window {window:g} s ({protocol}): " + "; ".join(measured)
                     + f" ({', '.join(f'{len(v)} {LABEL[s]}' for s, v in by_s.items())} runs)"), detail


ROBUSTNESS = (("R1", claim_noise), ("R2", claim_comm), ("R3", claim_faults), ("R4", claim_spatial))
