"""The public API (issue 19): ``import subcdm`` runs, sweeps and loads, with
typed results whose series are numpy arrays; the built-in strategies through
it give the pinned reference traces."""
from __future__ import annotations

import ast
import os
import subprocess
import sys

import numpy as np
import pytest

import subcdm
from subcdm.core.config import ConfigError
from test_reference_traces import REFERENCE

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("case", ["swarm/baseline", "leader/baseline", "distributed/baseline",
                                  "leader/crash"])
def test_the_api_gives_the_reference_traces(case):
    strategy, scenario = case.split("/")
    ticks, sha = REFERENCE[case]
    r = subcdm.simulate(strategy=strategy, black=0.44, seed=3, robots=30, max_time=120.0,
                        arena={"size": 4.4}, **{"decision.hold_s": 1000.0},
                        scenario=None if scenario == "baseline" else scenario)
    assert (r.raw["ticks"], r.trace_sha256) == (ticks, sha)
    assert isinstance(r, subcdm.Result) and r.strategy == strategy and r.engine == "in-process"
    assert isinstance(r.dm_robots_per_s, np.ndarray) and len(r.dm_robots_per_s) == 120
    assert r.config.arena.size == 4.4


def test_result_files_and_sweep_stores_load(tmp_path):
    r = subcdm.simulate(strategy="swarm", black=0.44, seed=4, robots=12, max_time=20,
                        out=str(tmp_path))
    assert r.path and os.path.exists(r.path)
    back = subcdm.load(r.path)
    assert back.trace_sha256 == r.trace_sha256
    assert np.array_equal(back.white_share_all_per_s, r.white_share_all_per_s)
    store = str(tmp_path / "s.jsonl")
    s = subcdm.sweep(strategy=["swarm", "distributed"], black=0.44, robots=12, max_time=10,
                     reps=2, out=store, jobs=1)
    assert isinstance(s, subcdm.Sweep) and len(s) == 4 and s.failed == []
    assert {x.strategy for x in s.results} == {"swarm", "distributed"}
    assert len(subcdm.sweep(strategy=["swarm", "distributed"], black=0.44, robots=12,
                            max_time=10, reps=2, out=store, jobs=1)) == 4    # resumed: same 4
    assert len(subcdm.load(store)) == 4
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pandas"):
            r.to_pandas()
    else:
        assert list(r.to_pandas().columns)[0] == "dm_robots_per_s"
        assert len(s.to_pandas()) == 4


def test_bad_settings_are_config_errors():
    with pytest.raises(ConfigError, match="comm.drop"):
        subcdm.config(comm={"drop": 2})
    with pytest.raises(ConfigError, match="unknown key 'comm.dorp'"):
        subcdm.config(**{"comm.dorp": 0.1})
    with pytest.raises(ConfigError, match="result file not found"):
        subcdm.load("/nonexistent/x.json")


def test_the_plugin_module_pulls_in_no_orchestrator_or_numpy():
    code = ("import sys, subcdm.strategy; "
            "print(sorted(m for m in ('numpy', 'zenoh', 'pymunk', 'rerun', 'orchestrator') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout
    assert out.strip() == "[]"


def test_the_readme_one_liner_runs_from_anywhere(tmp_path):
    code = ("import subcdm; r = subcdm.simulate(strategy='distributed', black=0.44, seed=7, "
            "robots=20, max_time=30); print(r.decision, r.dm_robots_steady)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    decision, steady = p.stdout.split()
    assert decision in ("0", "1", "None") and float(steady) >= 0


@pytest.mark.parametrize("what", ["a file", "under a file"])
def test_a_bad_out_is_a_config_error_before_the_run(tmp_path, what):
    """``out=`` that cannot be a results directory: a ConfigError naming it
    before the run, as the CLI's --out (found by the probe of issue 26: a raw
    FileExistsError / NotADirectoryError after the run, its result lost)."""
    afile = tmp_path / "afile"
    afile.write_text("")
    out = afile if what == "a file" else afile / "sub"
    trace = tmp_path / "t.jsonl"
    with pytest.raises(ConfigError, match="out="):
        subcdm.simulate(robots=10, max_time=5, out=str(out), trace=str(trace))
    assert not trace.exists()           # refused before the run started


# ------------------------------------- result semantics a data scientist cannot misread

def test_sweep_frame_means_are_the_reports_and_failed_is_the_failed_rows(tmp_path, monkeypatch):
    """to_pandas(): `correct` is False (not None) for an undecided run and `decided`
    says which decided, so their means are report.md's accuracy and decided share
    (a mean over None-dropped values gave 100 % where the report said 67 %);
    Sweep.failed lists the failed runs' rows (issue 28). Real in-process runs:
    20 robots, black 0.30, capped at 10 s (never decides) and 300 s (decides),
    and a plugin that raises at robot 3 from tick 50."""
    pd = pytest.importorskip("pandas")
    from subcdm.orchestrator.reports.rows import accuracy
    monkeypatch.syspath_prepend(os.path.join(ROOT, "tests", "plugins"))
    faulty = "faulty_strategy:Faulty"
    s = subcdm.sweep(strategy=["swarm", faulty], black=0.3, robots=20, max_time=[10, 300],
                     reps=2, jobs=1, out=str(tmp_path / "s.jsonl"),
                     **{f"strategy.{faulty}.fail_tick": 50})
    assert len(s) == 4 and len(s.failed) == 4          # every faulty run failed, none stored
    for row in s.failed:
        assert row["status"] == "failed" and row["point"]["strategy"] == faulty
        assert f"strategy '{faulty}' failed at robot 3, tick 50" in row["error"]
    df = s.to_pandas()
    assert df["correct"].dtype == bool and df["decided"].dtype == bool
    assert df["decided"].tolist() == [r["decision"] is not None for r in s.rows]
    assert 0 < df["decided"].sum() < len(df)           # both kinds are in the frame
    assert df["correct"].mean() == accuracy(s.rows)[0]
    wrong = sum(1 for r in s.rows if r["decision"] is not None and r["correct"] is not True)
    assert (df["decided"] & ~df["correct"]).sum() == wrong
    decided_times = [r["decision_time_s"] for r in s.rows if r["decision"] is not None]
    assert df["decision_time_s"].mean() == pytest.approx(np.mean(decided_times))
    # the stored rows and Result keep the result's own None
    assert any(x.correct is None for x in s.results)
    # a store loaded back holds no failed run; a resume runs only the failed again
    assert subcdm.load(str(tmp_path / "s.jsonl")).failed == []
    again = subcdm.sweep(strategy=["swarm", faulty], black=0.3, robots=20, max_time=[10, 300],
                         reps=2, jobs=1, out=str(tmp_path / "s.jsonl"),
                         **{f"strategy.{faulty}.fail_tick": 50})
    assert len(again) == 4 and len(again.failed) == 4


def test_a_config_files_strategy_black_and_seed_stand(tmp_path):
    """``simulate(config=FILE)`` runs the file's strategy, black fraction and
    seed (they were overwritten by the keywords' defaults, silently: the file
    said leader and a distributed run came back); a keyword given still wins,
    and with neither the Config's defaults (distributed, 0.44, 7) hold."""
    f = tmp_path / "run.toml"
    f.write_text('strategy = "leader"\nblack = 0.40\nseed = 11\nrobots = 8\nmax_time = 3\n')
    r = subcdm.simulate(config=str(f))
    assert (r.strategy, r.config.black, r.config.seed, r.config.robots) == ("leader", 0.40, 11, 8)
    r = subcdm.simulate(config=str(f), strategy="swarm", seed=12)
    assert (r.strategy, r.config.black, r.config.seed) == ("swarm", 0.40, 12)
    c = subcdm.config(robots=8)
    assert (c.strategy, c.black, c.seed) == ("distributed", 0.44, 7)
