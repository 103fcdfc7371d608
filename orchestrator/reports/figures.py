"""The paper's figures as PNG, from sweep rows (``subcdm report`` writes them
with orchestrator/reports/report.py).

Figures (each written only when the rows hold what it needs):
- ``accuracy_vs_ratio.png``: share of correct decisions vs the black-to-white
  ratio, per strategy (a run without a decision counts as not correct), with a
  95 % Wilson interval, and below it the shares of wrong and of undecided runs apart;
- ``dm_robots_vs_ratio.png``: DM robots at steady state, median with 25-75 and
  5-95 percentile bands;
- ``convergence_time_vs_ratio.png``: decision time of the runs that decided,
  median with the same bands;
- ``dm_over_time_per_s.png``: DM robots per second for each fixed s (leader and
  distributed; a run that ended early holds its last value), median and 25-75 band;
- ``coverage_heatmaps.png``: mean DM-robot occupancy per cell over the
  coverage window (DM robots per cell per sampled second), per strategy, with
  Moran's I (rook contiguity, row-standardised);
- ``moran_i.png``: Moran's I of each run's coverage, box plots per strategy;
- ``dm_by_disturbance.png``: DM robots at steady state per scenario, box plots
  per strategy (the adaptive runs at the black fractions every scenario has);
- ``robustness.png``: per disturbance and black fraction, DM robots, accuracy
  and decision time, each strategy (the paper's robustness figure).
The ratio figures use the adaptive runs (fixed s = 0) of the baseline scenario
(or of all scenarios if none is baseline).
"""
from __future__ import annotations

import math
from collections import defaultdict
from typing import Optional

import numpy as np

from subcdm.orchestrator.observing.coverage import MORAN_WEIGHTS
from subcdm.orchestrator.observing.moran import moran_i
from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of, holds_s
from subcdm.orchestrator.experiments.sweep_store import black_white_ratio
from subcdm.orchestrator.reports.rows import (STRATEGY_LABEL, accuracy, arm_of, arms_in, by,
                                       common_blacks, decision_time, label_of, pct,
                                       scenario_of, strategies_in, tally)
from subcdm.orchestrator.reports.stats import wilson

COLOURS = {"leader": "tab:blue", "distributed": "tab:orange", "swarm": "tab:green"}
# every other arm (a plugin, each of its parameter points) gets one of these,
# never a built-in's: in the report's arm order (use_colours), so one arm has
# one colour in every figure of a report
OTHER_COLOURS = ("tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:red",
                 "tab:gray", "gold", "darkblue", "lime", "teal", "salmon")
_report_colours: dict = {}


def use_colours(rows) -> dict:
    """Fix the colours of the arms of a report's rows (its figures share them)."""
    others = [a for a in arms_in(rows) if a not in COLOURS]
    _report_colours.clear()
    _report_colours.update({a: OTHER_COLOURS[i % len(OTHER_COLOURS)] for i, a in enumerate(others)})
    return dict(COLOURS, **_report_colours)


def colour_of(arm: str) -> str:
    if arm in COLOURS:
        return COLOURS[arm]
    if arm not in _report_colours:       # a figure drawn outside write_report
        _report_colours[arm] = OTHER_COLOURS[len(_report_colours) % len(OTHER_COLOURS)]
    return _report_colours[arm]


# ------------------------------------------------------------------- figures

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _ratio_axis(ax, blacks):
    ratios = [black_white_ratio(b) for b in blacks]
    ax.set_xticks(ratios)
    ax.set_xticklabels([f"{r:.2f}\n({b:.2f})" for r, b in zip(ratios, blacks)], fontsize=7)
    ax.set_xlabel("black-to-white ratio (black fraction)")
    ax.grid(alpha=0.3)


def fig_accuracy(rows, path):
    """Correct share above; below it the wrong and the undecided shares apart
    (issue 30: a run undecided at the cap is not a wrong decision)."""
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True,
                                  gridspec_kw={"height_ratios": (3, 2)})
    blacks = sorted({r["black"] for r in rows})
    for s in arms_in(rows):
        g = by([r for r in rows if arm_of(r) == s], "black")
        xs, ys, lo, hi, wrong, undecided = [], [], [], [], [], []
        for b in blacks:
            if (b,) not in g:
                continue
            k, nw, u, n = tally(g[(b,)])
            w = wilson(k, n)
            xs.append(black_white_ratio(b)); ys.append(k / n); lo.append(w[0]); hi.append(w[1])
            wrong.append(nw / n)
            undecided.append(u / n)
        ax.plot(xs, ys, "o-", color=colour_of(s), label=label_of(s))
        ax.fill_between(xs, lo, hi, color=colour_of(s), alpha=0.15, lw=0)
        ax2.plot(xs, wrong, "x-", color=colour_of(s), label=f"{label_of(s)}: wrong")
        ax2.plot(xs, undecided, "s--", color=colour_of(s), mfc="none",
                 label=f"{label_of(s)}: undecided at the cap")
    _ratio_axis(ax2, blacks)
    ax.grid(alpha=0.3)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("accuracy (share of runs correct)")
    ax.set_title("Accuracy (band: 95 % Wilson interval)", fontsize=10)
    ax.legend(fontsize=8)
    ax2.set_ylim(bottom=-0.01)
    ax2.set_ylabel("share of runs")
    ax2.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_bands(rows, path, field, ylabel, title, only_decided=False):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    blacks = sorted({r["black"] for r in rows})
    for s in arms_in(rows):
        g = by([r for r in rows if arm_of(r) == s], "black")
        xs, med, q = [], [], {5: [], 25: [], 75: [], 95: []}
        for b in blacks:
            vals = [r.get(field) for r in g.get((b,), []) if r.get(field) is not None]
            if not vals:
                continue
            xs.append(black_white_ratio(b))
            med.append(pct(vals, 50))
            for k in q:
                q[k].append(pct(vals, k))
        if not xs:
            continue
        c = colour_of(s)
        ax.plot(xs, med, "o-", color=c, label=label_of(s))
        ax.fill_between(xs, q[25], q[75], color=c, alpha=0.25, lw=0)
        ax.fill_between(xs, q[5], q[95], color=c, alpha=0.10, lw=0)
    _ratio_axis(ax, blacks)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title} (median; bands 25-75 and 5-95 percentiles)", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no run has a value", transform=ax.transAxes, ha="center")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def padded(series, length):
    """A per-second series held at its last value up to ``length``."""
    s = [x for x in series]
    if not s:
        return [math.nan] * length
    return s + [s[-1]] * (length - len(s))


def fig_dm_over_time(rows, path):
    plt = _plt()
    fixed = [r for r in rows if fixed_s_of(r) > 0 and holds_s(r["strategy"])]
    # the strategies with a fixed-s mode (their fixed_s hook), in the report's order
    strategies = strategies_in(fixed)
    fig, axes = plt.subplots(1, len(strategies), figsize=(5.2 * len(strategies), 3.8),
                             squeeze=False, sharey=True)
    cmap = plt.get_cmap("viridis")
    s_values = sorted({fixed_s_of(r) for r in fixed})
    for ax, strat in zip(axes[0], strategies):
        g = by([r for r in fixed if r["strategy"] == strat], fixed_s_of)
        for i, (sv,) in enumerate(sorted(g)):
            runs = g[(sv,)]
            length = max(len(r.get("dm_robots_per_s") or []) for r in runs)
            if length == 0:
                continue
            m = np.array([padded(r.get("dm_robots_per_s") or [], length) for r in runs], float)
            t = np.arange(length)
            c = cmap(s_values.index(sv) / max(1, len(s_values) - 1))
            ax.plot(t, np.nanmedian(m, 0), color=c, label=f"s = {sv} ({len(runs)} run{'' if len(runs) == 1 else 's'})", lw=1.2)
            ax.fill_between(t, np.nanpercentile(m, 25, 0), np.nanpercentile(m, 75, 0),
                            color=c, alpha=0.15, lw=0)
        ax.set_title(f"{STRATEGY_LABEL.get(strat, strat)}: DM robots over time, fixed s", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("DM robots (median; band 25-75 %)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def occupancy(row) -> Optional[np.ndarray]:
    cov = row.get("coverage")
    if not cov or not cov.get("samples"):
        return None
    return np.asarray(cov["counts"], float) / cov["samples"]


def interior_moran(row) -> Optional[float]:
    """Moran's I of the run's coverage without the outer ring of cells (a robot's
    centre reaches only part of a wall cell, so the ring is always low and adds
    positive autocorrelation of its own)."""
    cov = row.get("coverage")
    if not cov or cov.get("cells", 0) < 5:
        return None
    v = moran_i(np.asarray(cov["counts"], float)[1:-1, 1:-1])
    return None if v != v else v


def fig_coverage(rows, path):
    plt = _plt()
    strategies = arms_in(rows)
    fig, axes = plt.subplots(1, len(strategies), figsize=(4.3 * len(strategies), 4.6),
                             squeeze=False, layout="constrained")
    for ax, s in zip(axes[0], strategies):
        runs = [r for r in rows if arm_of(r) == s and occupancy(r) is not None]
        if not runs:
            ax.set_axis_off()
            continue
        m = np.mean([occupancy(r) for r in runs], axis=0)
        cov = runs[0]["coverage"]
        size = cov["cells"] * cov["cell_m"]
        im = ax.imshow(m, origin="lower", extent=(0, size, 0, size), cmap="magma", vmin=0)
        fig.colorbar(im, ax=ax, shrink=0.75)
        per_run = [r["coverage"]["moran_i"] for r in runs if r["coverage"].get("moran_i") is not None]
        inner = [v for v in (interior_moran(r) for r in runs) if v is not None]
        ax.set_title(f"{label_of(s)}, {len(runs)} runs\n"
                     f"Moran's I of the mean map {moran_i(m):.3f}\nper run: median "
                     f"{np.median(per_run) if per_run else math.nan:.3f}, "
                     f"interior {np.median(inner) if inner else math.nan:.3f}", fontsize=8)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    window = next((r["coverage"]["window_s"] for r in rows if r.get("coverage")), 500)
    fig.suptitle(f"DM robots per cell per second over the first {window:.0f} s (mean over runs; "
                 f"own colour scale per panel)\nMoran's I weights: {MORAN_WEIGHTS}; "
                 "interior: without the wall ring of cells", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _boxes(ax, groups, labels, strategies):
    """Side-by-side box plots: one cluster per label, one box per strategy."""
    width = 0.8 / max(1, len(strategies))
    for j, s in enumerate(strategies):
        data, pos = [], []
        for i, lab in enumerate(labels):
            vals = [v for v in groups.get((lab, s), []) if v is not None]
            if vals:
                data.append(vals)
                pos.append(i + (j - (len(strategies) - 1) / 2) * width)
        if not data:
            continue
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                        manage_ticks=False, medianprops={"color": "black"})
        for patch in bp["boxes"]:
            patch.set_facecolor(colour_of(s))
            patch.set_alpha(0.6)
        ax.plot([], [], "s", color=colour_of(s), label=label_of(s))
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels(labels, fontsize=8, rotation=20 if len(labels) > 4 else 0)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)


def fig_disturbance(rows, path):
    plt = _plt()
    adaptive = common_blacks(rows)
    blacks = sorted({r["black"] for r in adaptive})
    labels = sorted({scenario_of(r) for r in adaptive}, key=lambda x: (x != "baseline", x))
    groups = defaultdict(list)
    for r in adaptive:
        groups[(scenario_of(r), arm_of(r))].append(r.get("dm_robots_steady"))
    fig, ax = plt.subplots(figsize=(max(6.4, 1.3 * len(labels) + 2), 4.0))
    _boxes(ax, groups, labels, arms_in(adaptive))
    ax.set_ylabel("DM robots at steady state")
    ax.set_xlabel("disturbance (scenario)")
    ax.set_title("DM robots per disturbance type (black fraction "
                 f"{', '.join(f'{b:.2f}' for b in blacks)})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _scenario_order(name: str):
    """baseline first, then by family, noise levels in numeric order."""
    family, _, level = name.rpartition("-")
    return (name != "baseline", family if level.isdigit() else name,
            int(level) if level.isdigit() else 0)


def fig_robustness(rows, path):
    """The paper's robustness figure: per disturbance, DM robots at steady
    state and decision time (box plots; undecided runs at their limit) and
    accuracy (95 % Wilson interval), each strategy, one column per black."""
    plt = _plt()
    adaptive = common_blacks(rows)
    blacks = sorted({r["black"] for r in adaptive})
    labels = sorted({scenario_of(r) for r in adaptive}, key=_scenario_order)
    strategies = arms_in(adaptive)
    fig, axes = plt.subplots(3, len(blacks), figsize=(max(6.4, 1.1 * len(labels) + 2) * len(blacks),
                                                      9.6), squeeze=False)
    width = 0.8 / max(1, len(strategies))
    for col, black in enumerate(blacks):
        rb = [r for r in adaptive if r["black"] == black]
        dm_groups, t_groups = defaultdict(list), defaultdict(list)
        for r in rb:
            dm_groups[(scenario_of(r), arm_of(r))].append(r.get("dm_robots_steady"))
            t_groups[(scenario_of(r), arm_of(r))].append(decision_time(r))
        _boxes(axes[0][col], dm_groups, labels, strategies)
        _boxes(axes[2][col], t_groups, labels, strategies)
        ax = axes[1][col]
        for j, st in enumerate(strategies):
            xs, ys, lo, hi = [], [], [], []
            for i, lab in enumerate(labels):
                sr = [r for r in rb if arm_of(r) == st and scenario_of(r) == lab]
                if not sr:
                    continue
                a, k, n = accuracy(sr)
                w = wilson(k, n)
                xs.append(i + (j - (len(strategies) - 1) / 2) * width)
                ys.append(100 * a)
                lo.append(max(0.0, 100 * (a - w[0])))      # (rounding at 0 and 1)
                hi.append(max(0.0, 100 * (w[1] - a)))
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", ms=4, capsize=2,
                        color=colour_of(st), label=label_of(st))
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, fontsize=8, rotation=20 if len(labels) > 4 else 0)
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
        axes[0][col].set_title(f"black fraction {black:.2f}", fontsize=10)
    axes[0][0].set_ylabel("DM robots at steady state")
    axes[1][0].set_ylabel("correct decisions (%), 95 % Wilson")
    axes[2][0].set_ylabel("decision time (s; undecided at the limit)")
    fig.suptitle("Robustness: DM robots, accuracy and decision time per disturbance", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fig_moran(rows, path):
    plt = _plt()
    cov = [r for r in rows if r.get("coverage") and r["coverage"].get("moran_i") is not None]
    strategies = arms_in(cov)
    groups = defaultdict(list)
    labels = ["whole grid", "interior (no wall ring)"]
    for r in cov:
        groups[(labels[0], arm_of(r))].append(r["coverage"]["moran_i"])
        groups[(labels[1], arm_of(r))].append(interior_moran(r))
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    _boxes(ax, groups, labels, strategies)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("Moran's I of the run's DM-robot coverage")
    ax.set_title("Moran's I per run (rook, row-standardised)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
