"""subcdm report: figures and the markdown table from sweep rows."""
import json
import os

import numpy as np
import pytest

from subcdm.orchestrator.cli import main
from subcdm.orchestrator.reports.report import write_report
from subcdm.orchestrator.reports.rows import accuracy, load_rows
from subcdm.orchestrator.reports.stats import wilson
from subcdm.orchestrator.experiments.sweep_runner import run_sweep
from subcdm.orchestrator.experiments.sweep_spec import load_spec

PNG = b"\x89PNG\r\n\x1a\n"
RATIO_FIGS = ("accuracy_vs_ratio.png", "dm_robots_vs_ratio.png", "convergence_time_vs_ratio.png")
ALL_FIGS = RATIO_FIGS + ("dm_over_time_per_s.png", "coverage_heatmaps.png", "moran_i.png",
                         "dm_by_disturbance.png", "robustness.png")


def fake_row(i, strategy, black, rep, scenario=None, fixed_s=0, coverage=True, rng=None):
    rng = rng or np.random.default_rng(i)
    decided = rng.random() < 0.9
    length = int(rng.integers(50, 120))
    dm = {"swarm": 30}.get(strategy, 5 + 2 * fixed_s)
    row = {
        "key": f"k{i}", "rep": rep, "seed": 100 + rep, "root_seed": 1, "status": "complete",
        "strategy": strategy, "black": black, "robots": 30, "scenario": scenario,
        "axes": {"strategy": strategy, "black": black},
        "point": {"strategy": strategy, "black": black,
                  **({"fixed_s": fixed_s} if fixed_s else {}),
                  **({"scenario": scenario} if scenario else {})},
        "decision": (1 if rng.random() < 0.8 else 0) if decided else None,
        "decision_time_s": float(length) if decided else None,
        "dm_robots_steady": float(dm + rng.integers(0, 4)),
        "dm_robots_per_s": [min(dm, 1 + t // 10) for t in range(length)],
        "sim_time_s": float(length), "wall_time_s": 1.0, "engine": "in-process",
        "config": {"controller": {}},
    }
    row["correct"] = None if row["decision"] is None else row["decision"] == 1
    if coverage:
        counts = rng.poisson(0.3, size=(10, 10))
        counts[:3, :3] += 5 if strategy != "swarm" else 0
        row["coverage"] = {"cells": 10, "cell_m": 0.8, "window_s": 500.0, "sample_every_s": 1.0,
                           "samples": length, "sampled_s": float(length),
                           "counts": counts.tolist(), "moran_i": 0.1}
    return row


def fake_results(path):
    rows, i = [], 0
    for rep in range(3):
        for strategy in ("leader", "distributed", "swarm"):
            for black in (0.34, 0.40, 0.46):
                rows.append(fake_row(i, strategy, black, rep)); i += 1
            for scenario in ("noise-10", "comm-reduced"):
                rows.append(fake_row(i, strategy, 0.44, rep, scenario=scenario)); i += 1
        for strategy in ("leader", "distributed"):
            for s in (1, 2, 4):
                rows.append(fake_row(i, strategy, 0.44, rep, fixed_s=s, coverage=False)); i += 1
    with open(path, "w") as fh:
        for r in rows:
            fh.write(json.dumps(r) + "\n")
        fh.write('{"key": "torn", "sta')      # a torn last line is ignored
    return rows


def assert_png(path):
    with open(path, "rb") as fh:
        assert fh.read(8) == PNG, path
    assert os.path.getsize(path) > 5000


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
def test_report_writes_every_figure_and_the_table(tmp_path):
    src = str(tmp_path / "r.jsonl")
    rows = fake_results(src)
    out = str(tmp_path / "rep")
    assert main(["report", src, "--out", out]) == 0
    for name in ALL_FIGS:
        assert_png(os.path.join(out, name))
    md = open(os.path.join(out, "report.md")).read()
    assert f"{len(rows)} runs" in md
    assert "| leader-based | 0.34 (0.52) | 3 |" in md
    assert "| whole swarm | 0.46 (0.85) | 3 |" in md
    assert "## By disturbance" in md and "| distributed | noise-10 | 3 |" in md
    assert "## Fixed s" in md and "| leader-based | 4 | 3 |" in md
    assert "rook contiguity" in md and "row-standardised" in md
    for name in ALL_FIGS:
        assert f"({name})" in md


def test_report_only_what_the_rows_hold(tmp_path):
    src = str(tmp_path / "r.jsonl")
    with open(src, "w") as fh:
        for i, s in enumerate(("leader", "swarm")):
            fh.write(json.dumps(fake_row(i, s, 0.4, 0, coverage=False)) + "\n")
    summary = write_report(src, str(tmp_path / "rep"))
    names = {os.path.basename(f) for f in summary["figures"]}
    assert names == set(RATIO_FIGS) | {"dm_by_disturbance.png"}
    # --figures: only those
    assert main(["report", src, "--out", str(tmp_path / "one"), "--figures",
                 "accuracy_vs_ratio"]) == 0
    assert sorted(os.listdir(tmp_path / "one")) == ["accuracy_vs_ratio.png", "fidelity.md",
                                                    "report.json", "report.md"]
    assert main(["report", src, "--out", str(tmp_path / "x"), "--figures", "nosuch"]) == 2


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
def test_another_decision_method_is_compared_apart_not_mixed_in(tmp_path):
    """Runs of dmvd.method = "dmmd" beside the DMVD ones: the verdicts and
    figures stay those of the DMVD runs (fidelity.md as without them), and
    report.md pairs them by seed in a table of their own. Negative control:
    the DMMD copies are all wrong, which must show there and only there."""
    plain = tmp_path / "plain.jsonl"
    rows = fake_results(plain)
    # an adaptive run at 0.44 whose seed the fixed-s runs there share: its
    # DMMD copy must pair with it, not with a fixed-s run (all made wrong)
    extra = fake_row(999, "leader", 0.44, 0)
    extra["decision"], extra["correct"] = 1, True
    for r in rows:
        if r["strategy"] == "leader" and r["point"].get("fixed_s"):
            r["decision"], r["correct"] = 0, False
    rows.insert(0, extra)
    with open(plain, "w") as fh:
        for r in rows:
            fh.write(json.dumps(r) + "\n")
    mixed = tmp_path / "mixed.jsonl"
    with open(mixed, "w") as fh:
        for r in rows:
            fh.write(json.dumps(r) + "\n")
        for r in rows:
            if r["point"].get("fixed_s"):
                continue
            m = json.loads(json.dumps(r))
            m["key"] += "-dmmd"
            m["config"]["controller"]["dmvd"] = {"method": "dmmd"}
            m["point"]["dmvd.method"] = "dmmd"
            m["decision"], m["correct"] = 0, False
            fh.write(json.dumps(m) + "\n")
    write_report(str(plain), str(tmp_path / "a"))
    write_report(str(mixed), str(tmp_path / "b"))
    fa, fb = ((tmp_path / d / "fidelity.md").read_text().split("\n", 3)[3] for d in "ab")
    assert fa == fb
    md = (tmp_path / "b" / "report.md").read_text()
    assert "## Decision methods: dmmd against dmvd" in md
    leader = next(line for line in md.splitlines() if line.startswith("| leader-based | dmmd |"))
    cells = [c.strip() for c in leader.strip("|").split("|")]
    k = sum(1 for r in rows if r["strategy"] == "leader" and not r["point"].get("fixed_s")
            and r["correct"])
    assert cells[3] == "16" and cells[4] == f"{k}/16" and cells[5] == "0/16", cells
    assert "0.44" in cells[2]
    assert "Decision methods" not in (tmp_path / "a" / "report.md").read_text()


def test_fidelity_gives_every_verdict_under_the_other_steady_state_reading(tmp_path):
    """Rows whose leader-based DM count at the decision differs from the
    steady state (leader-final): fidelity.md gives each verdict again with
    that count, from the same rows; rows where the two agree give no such section."""
    from subcdm.orchestrator.reports.fidelity import at_decision, fidelity_markdown
    from subcdm.orchestrator.reports.rows import ratio_rows
    rows = fake_results(tmp_path / "r.jsonl")
    for r in rows:
        r["dm_robots_at_decision"] = r["dm_robots_steady"]     # the readings agree
    plain = fidelity_markdown(ratio_rows(rows), rows, ["r"])
    assert "## The steady-state reading" not in plain
    for r in rows:
        if r["strategy"] == "leader":
            r["dm_robots_at_decision"] = 1.0          # flat at the decision: no growth
    md = fidelity_markdown(ratio_rows(rows), rows, ["r"])
    assert "## The steady-state reading" in md and "under `decision`" in md
    line = next(x for x in md.splitlines() if x.startswith("- DM robots vs difficulty"))
    assert "leader-based: median 1.0 at 0.34" in line, line
    swarm = next(r for r in rows if r["strategy"] == "swarm")
    leader = next(r for r in rows if r["strategy"] == "leader")
    assert at_decision(swarm) is swarm and at_decision(leader)["dm_robots_steady"] == 1.0


def test_accuracy_counts_undecided_as_wrong_and_wilson_band():
    rows = [{"correct": True}, {"correct": False}, {"correct": None}, {"correct": True}]
    assert accuracy(rows) == (0.5, 2, 4)
    lo, hi = wilson(8, 10)
    assert lo < 0.8 < hi and 0.44 < lo < 0.5 and 0.94 < hi < 0.98   # 95 % Wilson: 0.490-0.943
    assert wilson(0, 0)[0] != wilson(0, 0)[0]


def test_report_from_a_real_sweep(tmp_path):
    out = str(tmp_path / "s.jsonl")
    spec = load_spec(None, {"strategy": "distributed,swarm", "black": "0.4", "robots": "6",
                            "max_time": "6"}, {"reps": 1, "coverage": True})
    run_sweep(spec, out, jobs=1, quiet=True)
    assert len(load_rows(out)) == 2
    summary = write_report(out, str(tmp_path / "rep"))
    for f in summary["figures"]:
        assert_png(f)
    assert {os.path.basename(f) for f in summary["figures"]} >= set(RATIO_FIGS) | {
        "coverage_heatmaps.png", "moran_i.png"}
    md = open(summary["fidelity"]).read()
    assert md.startswith("# Does it reproduce the paper?")
    assert md.count("\n| ") >= 6                 # header + the five claims
    assert "| Leader-based, fixed s |" in md and "not measured" in md   # no fixed-s runs here


# -- fidelity.md ------------------------------------------------------------------
def claim_row(i, strategy, black, seed, dm, time_s=100.0, correct=True, fixed_s=0,
              series=None, robots=100):
    return {"key": f"f{i}", "status": "complete", "strategy": strategy, "black": black,
            "seed": seed, "rep": seed, "robots": robots, "scenario": None,
            "point": {"strategy": strategy, "black": black,
                      **({"fixed_s": fixed_s} if fixed_s else {})},
            "decision": None if time_s is None else 1, "correct": correct if time_s else None,
            "decision_time_s": time_s, "dm_robots_steady": float(dm),
            "dm_robots_per_s": series if series is not None else [dm] * 200,
            "config": {"controller": {"leader": {"fixed_s": fixed_s if strategy == "leader" else 0},
                                      "distributed": {"p_step": 0.1,
                                                      "fixed_s": fixed_s if strategy == "distributed"
                                                      else 0}}}}


def paper_like_rows(reps=20, grows=True, swarm_faster=True):
    rng = np.random.default_rng(4)
    rows, i = [], 0
    for seed in range(reps):
        for black in (0.34, 0.40, 0.48):
            for s in ("leader", "distributed", "swarm"):
                if s == "swarm":
                    dm, t = 100, (80 if swarm_faster else 400) + rng.integers(0, 40)
                else:
                    dm = (20 + (150 if grows else -100) * (black - 0.34) + rng.integers(0, 10))
                    t = 200 + rng.integers(0, 100)
                rows.append(claim_row(i, s, black, seed, dm, float(t))); i += 1
        for fs in range(1, 11):
            lead = min(12 * fs * fs, 70) + rng.integers(0, 4)       # grows, plateaus from ~s 3
            rows.append(claim_row(i, "leader", 0.44, seed, lead, fixed_s=fs,
                                  series=[1] * 100 + [lead] * 300)); i += 1
            dist = 10 * fs + rng.normal(0, 2)
            rows.append(claim_row(i, "distributed", 0.44, seed, dist, fixed_s=fs,
                                  series=[0] * 100 + [dist] * 300)); i += 1
    return rows


def fidelity_of(rows):
    """(claim key -> Verdict, fidelity.md) of these rows."""
    from subcdm.orchestrator.reports.fidelity import evaluate, fidelity_markdown
    from subcdm.orchestrator.reports.rows import ratio_rows
    md = fidelity_markdown(ratio_rows(rows), rows, ["x.jsonl"])
    return {v.key: v for v in evaluate(ratio_rows(rows), rows)}, md


def test_fidelity_verdicts_follow_the_rows():
    from subcdm.orchestrator.reports.verdict import FAILS, HOLDS, NOT_SHOWN
    verdicts, md = fidelity_of(paper_like_rows())
    for key in ("accuracy", "dm_grows", "leader_fixed_s", "distributed_fixed_s", "convergence"):
        assert verdicts[key].status == HOLDS, (key, verdicts[key].text)
    assert verdicts["leader_fixed_s"].numbers["knee"] == 3     # the paper's is around 9
    # every run correct at every difficulty: a fall of accuracy cannot be seen
    assert verdicts["accuracy_falls"].status == NOT_SHOWN
    assert not any(v.indicative for v in verdicts.values())    # 20 runs per point
    assert "| 0.48 (0.92) | distributed | 20 |" in md         # the per-point detail
    assert "**Summary (generated from the verdicts):** `paper` profile: 5 of " in md
    # the same claims fail when the data say otherwise
    verdicts, md = fidelity_of(paper_like_rows(reps=5, grows=False, swarm_faster=False))
    assert verdicts["dm_grows"].status == FAILS
    assert verdicts["dm_grows"].part("leader/grows").status == FAILS
    assert verdicts["convergence"].status == FAILS
    assert verdicts["accuracy"].indicative.startswith("5 run(s)")
    # one run per point (3 per strategy): a rise that a trend test cannot show
    verdicts, _ = fidelity_of(paper_like_rows(reps=1))
    assert verdicts["dm_grows"].status == NOT_SHOWN
    rows = paper_like_rows(reps=20)
    for r in rows:                                 # the subsets decide wrong half the time
        if r["strategy"] != "swarm" and r["seed"] % 2:
            r["correct"] = False
    verdicts, _ = fidelity_of(rows)
    assert verdicts["accuracy"].status == FAILS
    assert verdicts["accuracy"].numbers["leader"]["wrong"] == 30


def test_fidelity_says_what_it_could_not_measure():
    from subcdm.orchestrator.reports.verdict import NOT_MEASURED
    rows = [claim_row(i, "swarm", 0.34, i, 100) for i in range(3)]
    verdicts, md = fidelity_of(rows)
    assert len(verdicts) == 11
    assert all(v.status == NOT_MEASURED for v in verdicts.values()), verdicts
    assert "`paper` profile: 0 of 0 measured claims hold; not measured: Accuracy" in md


def test_report_readme_flag_replaces_only_the_table(tmp_path):
    from subcdm.orchestrator.reports.fidelity import README_BEGIN, README_END, readme_table
    rows = paper_like_rows()
    path = tmp_path / "rows.jsonl"
    path.write_text("".join(json.dumps(r, default=int) + "\n" for r in rows))
    readme = tmp_path / "README.md"
    readme.write_text(f"# top\n\n{README_BEGIN}\n| old |\n{README_END}\n\nbottom\n")
    assert main(["report", str(path), "--out", str(tmp_path / "rep"), "--figures",
                 "accuracy_vs_ratio", "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("# top\n\n") and text.endswith("\n\nbottom\n")
    table = readme_table(text)
    assert table.startswith("**Summary (generated from the verdicts):**") and "| old |" not in table
    assert "| claim | the paper | `paper` profile |" in table
    (tmp_path / "plain.md").write_text("no markers\n")
    assert main(["report", str(path), "--out", str(tmp_path / "rep"), "--figures",
                 "accuracy_vs_ratio", "--readme", str(tmp_path / "plain.md")]) == 2


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the committed sweeps the README's fidelity table and docs/sweep/paper are
# computed from (the reference-code profile's and the long-cap reruns, once
# committed: sweeps/campaign.sh, sweeps/long-cap.sh); the order of
# docs/fidelity.md's regenerate command
PAPER_SWEEPS = [os.path.join(ROOT, "docs", "sweep", f) for f in (
    "ratio.jsonl.gz", "fixed-s.jsonl.gz", "robustness.jsonl.gz", "moran.jsonl.gz")] + [
    p for p in (os.path.join(ROOT, "docs", "sweep", f) for f in (
        "robustness-reference.jsonl.gz", "ratio-reference.jsonl.gz", "fixed-s-reference.jsonl.gz",
        "long-cap.jsonl.gz"))
    if os.path.exists(p)]


@pytest.fixture(scope="module")
def committed():
    """report.md and fidelity.md recomputed from the committed stores, as
    `subcdm report` writes them (with the committed figure list)."""
    from subcdm.orchestrator.reports.report import fidelity_text, report_markdown, select
    sources = [os.path.relpath(p, ROOT) for p in PAPER_SWEEPS]
    sel = select(PAPER_SWEEPS)
    with open(os.path.join(ROOT, "docs", "sweep", "paper", "report.json")) as fh:
        figures = [os.path.basename(f) for f in json.load(fh)["figures"]]
    return {"sel": sel, "report": report_markdown(sel, figures, sources),
            "fidelity": fidelity_text(sel, sources)}


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
def test_docs_sweep_paper_is_the_committed_sweeps(committed):
    """docs/sweep/paper/report.md and fidelity.md are what `subcdm report`
    computes from the stores checked in under docs/sweep/ (issue 30)."""
    for name in ("report", "fidelity"):
        with open(os.path.join(ROOT, "docs", "sweep", "paper", f"{name}.md"), encoding="utf-8") as fh:
            assert fh.read() == committed[name], f"docs/sweep/paper/{name}.md is stale"


@pytest.mark.slow   # (fast tier under 3 min: the slow tier runs it in CI)
def test_readme_fidelity_table_is_the_committed_sweeps(committed):
    """The README's fidelity table is what `subcdm report` computes from the sweeps
    checked in under docs/sweep/ (issue 9): regenerated here, compared line by line."""
    from subcdm.orchestrator.reports.fidelity import claims_table, evaluate, readme_table
    from subcdm.orchestrator.reports.rows import profile_of, ratio_rows
    from subcdm.orchestrator.reports.verdict import NOT_MEASURED
    table = claims_table(committed["fidelity"])
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        assert readme_table(fh.read()) == table
    # at the committed 100 repetitions per ratio point every baseline claim of the
    # paper profile is measured, none only indicative, and the summary sentence above
    # the table is the generated one
    rows = [r for r in committed["sel"]["verdict_rows"] if profile_of(r) == "paper"]
    for v in evaluate(ratio_rows(rows), rows)[:7]:
        assert v.status != NOT_MEASURED and not v.indicative, (v.key, v.text)
    assert table.startswith("**Summary (generated from the verdicts):**")


def test_report_keeps_a_plugins_parameter_points_apart(tmp_path, monkeypatch):
    """Two parameter points of a plugin are two rows of every table (`quorum k=2`,
    `quorum k=10`, in numeric order), beside the built-in strategy, never one
    pooled row (issue 28): real in-process runs of tests/plugins/quorum_strategy.py."""
    from subcdm.orchestrator.reports.rows import arm_of
    monkeypatch.syspath_prepend(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                             "plugins"))
    q = "quorum_strategy:Quorum"
    out = str(tmp_path / "q.jsonl")
    spec = load_spec(None, {"strategy": f"{q},leader", f"strategy.{q}.k": "2,10",
                            "robots": "12", "max_time": "8", "black": "0.4"},
                     {"reps": 2, "seed0": 2})
    assert run_sweep(spec, out, jobs=1, quiet=True)["done"] == 6
    rows = load_rows(out)
    assert sorted(arm_of(r) for r in rows) == sorted([f"{q} k=2"] * 2 + [f"{q} k=10"] * 2
                                                     + ["leader"] * 2)
    write_report(out, str(tmp_path / "rep"), only=["accuracy_vs_ratio"])
    md = open(tmp_path / "rep" / "report.md").read()
    assert "6 runs" in md
    lines = [ln for ln in md.splitlines() if ln.startswith("| ") and "0.40 (0.67)" in ln]
    assert [ln.split(" | ")[0] for ln in lines] == ["| leader-based", f"| {q} k=2", f"| {q} k=10"]
    assert all(ln.split(" | ")[2] == "2" for ln in lines)     # 2 runs each, not 4 pooled
