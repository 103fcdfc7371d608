"""``subcdm report``'s writer: report.md (tables by strategy, black fraction,
disturbance and fixed s), fidelity.md (orchestrator/reports/fidelity.py) and
every figure the rows support (orchestrator/reports/figures.py), into one
directory."""
from __future__ import annotations

import json
import math
import os

from subcdm.orchestrator.experiments.sweep_spec import fixed_s_of, holds_s
from subcdm.orchestrator.experiments.sweep_store import black_white_ratio
from subcdm.orchestrator.observing.coverage import MORAN_WEIGHTS
from subcdm.orchestrator.reports.comparison import comparison_markdown
from subcdm.orchestrator.reports.figures import (fig_accuracy, fig_bands, fig_coverage, fig_disturbance,
                                          fig_dm_over_time, fig_moran, fig_robustness,
                                          interior_moran, occupancy, use_colours)
from subcdm.orchestrator.reports.fidelity import profile_order
from subcdm.orchestrator.reports.methods import methods_markdown
from subcdm.orchestrator.reports.verdict import split_reruns
from subcdm.orchestrator.reports.rows import (STRATEGY_LABEL, accuracy, arm_of, arm_order, by,
                                       common_blacks, load_rows, method_of, pct, profile_of,
                                       ratio_rows, scenario_of)


# --------------------------------------------------------------------- tables

def _fmt(x, nd=1):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{nd}f}"


def _iqr(vals, nd=1):
    vals = [v for v in vals if v is not None]
    if not vals:
        return "-"
    if len(vals) == 1:
        return _fmt(float(vals[0]), nd)
    return f"{_fmt(pct(vals, 50), nd)} [{_fmt(pct(vals, 25), nd)}, {_fmt(pct(vals, 75), nd)}]"


def table(rows, group_keys, header) -> list:
    has_cov = any(r.get("coverage") for r in rows)
    cols = header + ["runs", "accuracy", "wrong", "no decision", "DM robots steady, median [p25, p75]",
                     "decision time s, median [p25, p75]"]
    if has_cov:
        cols += ["Moran's I, median [p25, p75]", "Moran's I interior"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    # the first key is the strategy: grouped by its arm (a plugin's parameter
    # points apart: `quorum k=2`, `quorum k=3`)
    keys = tuple(arm_of if k == "strategy" else k for k in group_keys)
    g = by(rows, *keys)
    order = sorted(g, key=lambda k: tuple(
        arm_order(g[k][0]) if i == 0 else (0, v) for i, v in enumerate(k)))
    for k in order:
        runs = g[k]
        a, kk, n = accuracy(runs)
        cells = [STRATEGY_LABEL.get(k[0], k[0])] + [
            (f"{v:.2f} ({black_white_ratio(v):.2f})" if key == "black" else str(v))
            for key, v in zip(group_keys[1:], k[1:])]
        undecided = sum(1 for r in runs if r.get("decision") is None)
        cells += [str(n), f"{100 * a:.0f} % ({kk}/{n})", str(n - kk - undecided), str(undecided),
                  _iqr([r.get("dm_robots_steady") for r in runs]),
                  _iqr([r.get("decision_time_s") for r in runs])]
        if has_cov:
            cells.append(_iqr([(r.get("coverage") or {}).get("moran_i") for r in runs], 3))
            cells.append(_iqr([interior_moran(r) for r in runs], 3))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def markdown(rows, figures, sources) -> str:
    reps = sorted({r.get("rep") for r in rows if r.get("rep") is not None})
    seeds = sorted({r.get("seed") for r in rows})
    roots = sorted({r.get("root_seed") for r in rows if r.get("root_seed") is not None})
    robots = sorted({r.get("robots") for r in rows})
    out = ["# SubCDM sweep report", "",
           f"Source: {', '.join(sources)}; {len(rows)} runs; robots {robots}; "
           f"repetitions per point: {len(reps)}; root seed(s) {roots}; "
           f"{len(seeds)} distinct seeds.", "",
           "Accuracy: share of runs whose decision is the majority colour (a run without a "
           "decision counts as not correct; wrong: decided for the minority colour; no "
           "decision: undecided at the time cap). DM robots steady: median of the per-second DM "
           "robot count over the run's last 30 s. Decision time: of the runs that decided.", "",
           "The paper's qualitative claims against these runs: [fidelity.md](fidelity.md).", ""]
    rr = ratio_rows(rows)
    if rr:
        out += ["## By strategy and black fraction (black-to-white ratio)", "",
                "Adaptive s, " + ("baseline scenario." if any(scenario_of(r) == "baseline"
                                                             for r in rr) else "all scenarios."),
                ""]
        out += table(rr, ("strategy", "black"), ["strategy", "black (ratio)"]) + [""]
    adaptive = common_blacks(rows)
    if len({scenario_of(r) for r in adaptive}) > 1:
        blacks = ", ".join(f"{b:.2f}" for b in sorted({r["black"] for r in adaptive}))
        out += [f"## By disturbance (scenario), black fraction {blacks} pooled", ""]
        out += table(adaptive, ("strategy", scenario_of), ["strategy", "scenario"]) + [""]
    fixed = [r for r in rows if fixed_s_of(r) > 0]
    if fixed:
        out += ["## Fixed s", ""]
        out += table(fixed, ("strategy", fixed_s_of), ["strategy", "s"]) + [""]
    out += comparison_markdown(rows)
    if any(r.get("coverage") for r in rows):
        out += [f"Moran's I weight matrix: {MORAN_WEIGHTS}, over a "
                f"{rows[0].get('coverage', {}).get('cells', 40)} x "
                f"{rows[0].get('coverage', {}).get('cells', 40)} grid of the arena; "
                "the value is DM-robot samples per cell (1 per second) over the coverage window. "
                "Interior: the same without the outer ring of cells along the walls (a robot's "
                "centre reaches only part of those cells, so the ring alone adds positive "
                "autocorrelation).",
                ""]
    if figures:
        out += ["## Figures", ""]
        out += [f"![{os.path.splitext(f)[0]}]({f})" for f in figures] + [""]
    return "\n".join(out)


FIGURES = ("accuracy_vs_ratio", "dm_robots_vs_ratio", "convergence_time_vs_ratio",
           "dm_over_time_per_s", "coverage_heatmaps", "moran_i", "dm_by_disturbance",
           "robustness")


def select(paths) -> dict:
    """The rows of the stores as the report reads them: ``rows`` (the tables'
    and figures': one method, one profile), ``verdict_rows`` (one method,
    every profile), ``reruns`` (the same cells and seeds under a longer time
    cap), ``loaded``, ``methods`` and ``profiles``."""
    loaded = load_rows(paths)
    if not loaded:
        raise ValueError(f"no complete runs in {', '.join([paths] if isinstance(paths, str) else paths)}")
    # runs of a cell and seed under a longer time cap (docs/sweep/long-cap.jsonl)
    # are reruns: the tables, figures and verdicts are at the sweeps' own cap,
    # fidelity.md gives every verdict under both
    loaded, reruns = split_reruns(loaded)
    # the verdicts and figures are of one decision method (DMVD, the paper's,
    # when there are such runs); runs of another are compared with it apart
    methods = sorted({method_of(r) for r in loaded}, key=lambda m: (m != "dmvd", m))
    rows = [r for r in loaded if method_of(r) == methods[0]]
    reruns = [r for r in reruns if method_of(r) == methods[0]]
    # the figures and tables are of one profile (the first of profile_order,
    # the paper's when present); fidelity.md has a column per profile
    profiles = profile_order(rows)
    return {"loaded": loaded, "reruns": reruns, "methods": methods, "profiles": profiles,
            "verdict_rows": rows, "rows": [r for r in rows if profile_of(r) == profiles[0]]}


def report_markdown(sel: dict, figures, sources) -> str:
    """report.md of a selection, with these figures."""
    md = markdown(sel["rows"], figures, sources)
    profiles, methods = sel["profiles"], sel["methods"]
    if len(profiles) > 1:
        md += (f"\nThe tables and figures are of the `{profiles[0]}` profile's runs; "
               f"[fidelity.md](fidelity.md) has the verdicts of every profile "
               f"({', '.join(profiles)}).\n")
    if len(methods) > 1:
        md += "\n" + "\n".join(methods_markdown(sel["loaded"], methods)) + "\n"
    return md


def fidelity_text(sel: dict, sources) -> str:
    """fidelity.md of a selection."""
    from subcdm.orchestrator.reports.fidelity import fidelity_markdown   # (it imports no figure code)
    vr = sel["verdict_rows"]
    md = fidelity_markdown(ratio_rows(vr), vr, sources, sel["reruns"])
    # beside the verdicts, every strategy present compared (the tables' rows:
    # one profile, one method)
    compared = comparison_markdown(sel["rows"], f"Strategies compared (`{sel['profiles'][0]}` "
                                   "profile), beside the paper's verdicts")
    return md + ("\n\n" + "\n".join(compared).rstrip("\n") if compared else "") + "\n"


def write_report(paths, out_dir: str, only=None) -> dict:
    """Every figure the rows support (or those named in ``only``), report.md
    and report.json in ``out_dir``."""
    if only:
        unknown = set(only) - set(FIGURES)
        if unknown:
            raise ValueError(f"unknown figure(s) {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(FIGURES)}")
    sel = select(paths)
    rows = sel["rows"]
    use_colours(rows)                  # one colour per arm in every figure
    os.makedirs(out_dir, exist_ok=True)
    figures = []

    def emit(name, fn, *a, **kw):
        if only and os.path.splitext(name)[0] not in only:
            return
        fn(*a, os.path.join(out_dir, name), **kw)
        figures.append(name)

    rr = ratio_rows(rows)
    if rr:
        emit("accuracy_vs_ratio.png", fig_accuracy, rr)
        emit("dm_robots_vs_ratio.png", fig_bands, rr, field="dm_robots_steady",
             ylabel="DM robots at steady state", title="DM robots")
        emit("convergence_time_vs_ratio.png", fig_bands, rr, field="decision_time_s",
             ylabel="convergence (decision) time (s)", title="Convergence time")
    if any(fixed_s_of(r) > 0 and holds_s(r["strategy"]) for r in rows):
        emit("dm_over_time_per_s.png", fig_dm_over_time, rows)
    cov = [r for r in rows if occupancy(r) is not None]
    if cov:
        emit("coverage_heatmaps.png", fig_coverage, cov)
        emit("moran_i.png", fig_moran, cov)
    if any(fixed_s_of(r) == 0 for r in rows):
        emit("dm_by_disturbance.png", fig_disturbance, rows)
    if len({scenario_of(r) for r in common_blacks(rows)}) > 1:
        emit("robustness.png", fig_robustness, rows)
    sources = [paths] if isinstance(paths, str) else list(paths)
    md_path = os.path.join(out_dir, "report.md")
    with open(md_path, "w") as fh:
        fh.write(report_markdown(sel, figures, sources))
    fidelity_path = os.path.join(out_dir, "fidelity.md")
    with open(fidelity_path, "w") as fh:
        fh.write(fidelity_text(sel, sources))
    summary = {"rows": len(rows), "figures": [os.path.join(out_dir, f) for f in figures],
               "markdown": md_path, "fidelity": fidelity_path}
    with open(os.path.join(out_dir, "report.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary
