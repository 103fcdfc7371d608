"""subcdm sweep: axis expansion, seeds, run keys, the JSONL store, coverage,
and a real interrupted sweep that resumes without redoing or losing runs."""
import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from subcdm.core.params import ROLE_DM, ROLE_IDLE, ROLE_LEADER
from subcdm.core.messages import Telemetry
from subcdm.core.config import Config, ConfigError
from subcdm.orchestrator.observing.coverage import CoverageAccumulator
from subcdm.orchestrator.experiments.sweep_runner import run_sweep
from subcdm.orchestrator.experiments.sweep_spec import (config_for, expand, fixed_s_of, frange, load_spec,
                                                 parse_values, rep_seed, run_key)
from subcdm.orchestrator.experiments.sweep_store import JsonlWriter, read_rows

SUBCDM = [sys.executable, "-m", "subcdm.orchestrator"]


# ------------------------------------------------------------------ expansion

def test_parse_values_lists_ranges_and_types():
    assert parse_values("black", "0.34:0.48:0.02") == [0.34, 0.36, 0.38, 0.4, 0.42, 0.44, 0.46, 0.48]
    assert parse_values("black", "0.34,0.36") == [0.34, 0.36]
    assert parse_values("black", 1) == [1.0] and isinstance(parse_values("black", 1)[0], float)
    assert parse_values("robots", "10:30:10") == [10, 20, 30]
    assert parse_values("robots", "1:3") == [1, 2, 3]
    assert parse_values("strategy", "leader,distributed,swarm") == ["leader", "distributed", "swarm"]
    assert parse_values("scenario", "noise-5,comm-drop-50") == ["noise-5", "comm-drop-50"]
    assert parse_values("comm.drop", [0, 0.5, 0.5]) == [0.0, 0.5]       # typed, deduplicated
    assert parse_values("dmvd.quality_floor", "true,false") == [True, False]
    assert frange(0.1, 0.3, 0.1) == [0.1, 0.2, 0.3]
    with pytest.raises(ConfigError):
        parse_values("black", "0.5:0.4:0.02")


def test_every_list_is_an_axis_cartesian_and_rep_major(tmp_path):
    spec_file = tmp_path / "sweep.toml"
    spec_file.write_text(
        'strategy = ["leader", "distributed", "swarm"]\n'
        'black = "0.34:0.48:0.02"\n'
        'robots = 20\n'
        '[comm]\ndrop = [0.0, 0.5]\n'
        '[sweep]\nreps = 3\nseed0 = 11\n')
    spec = load_spec(str(spec_file))
    assert spec.axes == ["strategy", "black", "comm.drop"]
    tasks = expand(spec)
    assert len(tasks) == 3 * 8 * 2 * 3
    assert len({t["key"] for t in tasks}) == len(tasks)
    # repetition-major: all 48 points of rep 0, then rep 1, ...
    assert [t["rep"] for t in tasks] == [r for r in range(3) for _ in range(48)]
    # one seed per repetition, derived from the root seed and the rep index
    for t in tasks:
        assert t["seed"] == rep_seed(11, t["rep"]) and t["root_seed"] == 11
    assert len({rep_seed(11, r) for r in range(100)}) == 100
    assert rep_seed(11, 0) == rep_seed(11, 0) != rep_seed(12, 0)
    assert tasks[0]["axes"] == {"strategy": "leader", "black": 0.34, "comm.drop": 0.0}
    assert tasks[0]["point"]["robots"] == 20
    # flags replace the file's value of their key
    spec2 = load_spec(str(spec_file), {"black": "0.40", "strategy": "leader"}, {"reps": 2})
    assert spec2.axes == ["comm.drop"] and len(expand(spec2)) == 4


def test_config_for_applies_profile_scenario_settings_and_seed():
    spec = load_spec(None, {"strategy": "leader", "black": "0.4", "robots": "12",
                            "scenario": "noise-10", "comm.drop": "0.25"}, {"seeds": "5,6"})
    tasks = expand(spec)
    assert [t["seed"] for t in tasks] == [5, 6] and tasks[0]["root_seed"] is None
    cfg = config_for(tasks[1])
    assert (cfg.strategy, cfg.black, cfg.robots, cfg.seed) == ("leader", 0.4, 12, 6)
    assert cfg.noise.ground == 0.1 and cfg.comm.drop == 0.25
    # a setting overrides the scenario (as on `subcdm simulate`)
    spec = load_spec(None, {"scenario": "noise-10", "noise.ground": "0.3"})
    assert config_for(expand(spec)[0]).noise.ground == 0.3
    ref = config_for(expand(load_spec(None, {"profile": "reference-code"}))[0])
    assert ref.controller.dmvd.voter_rule == "two-neighbours"


def test_bad_settings_are_errors():
    with pytest.raises(ConfigError):
        load_spec(None, {"seed": "1,2"})
    with pytest.raises(ConfigError):
        config_for(expand(load_spec(None, {"nosuch.key": "1"}))[0])
    with pytest.raises(ConfigError):
        config_for(expand(load_spec(None, {"strategy": "bogus"}))[0])


def test_run_key_is_stable_and_covers_settings_seed_engine_coverage():
    point = {"strategy": "leader", "black": 0.4}
    k = run_key(point, 3, "in-process", None)
    assert k == run_key(dict(reversed(list(point.items()))), 3, "in-process", None)
    assert k != run_key({**point, "black": 0.42}, 3, "in-process", None)
    assert k != run_key(point, 4, "in-process", None)
    assert k != run_key(point, 3, "emulator", None)
    assert k != run_key(point, 3, "in-process", {"cells": 40, "window_s": 500.0})
    # same value spelled 0.4 in a file or "0.40" on a flag: same run
    a = expand(load_spec(None, {"black": "0.40"}))[0]["key"]
    b = expand(load_spec(None, {"black": [0.4]}))[0]["key"]
    assert a == b


def test_fixed_s_axis_sets_both_strategies_keys():
    from subcdm.core.config import SECTIONS
    import dataclasses
    fields = {f.name for f in dataclasses.fields(SECTIONS["leader"][1])}
    spec = load_spec(None, {"fixed_s": "1:3", "strategy": "leader,distributed"})
    tasks = expand(spec)
    assert len(tasks) == 6 and {t["axes"]["fixed_s"] for t in tasks} == {1, 2, 3}
    assert fixed_s_of({"strategy": "leader", "point": {"fixed_s": 2}}) == 2
    assert fixed_s_of({"strategy": "distributed", "point": {"distributed.fixed_s": 4}}) == 4
    assert fixed_s_of({"strategy": "swarm", "point": {}}) == 0
    if "fixed_s" in fields:   # once the controllers have fixed-s mode
        cfg = config_for(tasks[0])
        assert cfg.controller.leader.fixed_s == 1 and cfg.controller.distributed.fixed_s == 1


# ------------------------------------------------------------------ storage

def test_jsonl_torn_last_line_is_cut_and_appending_goes_on(tmp_path):
    path = str(tmp_path / "r.jsonl")
    w = JsonlWriter(path)
    w.append({"key": "a", "status": "complete"})
    w.append({"key": "b", "status": "complete"})
    w.close()
    with open(path, "a") as fh:
        fh.write('{"key": "c", "stat')          # a writer killed mid-line
    assert [r["key"] for r in read_rows(path)] == ["a", "b"]
    assert [r["key"] for r in read_rows(path, repair=True)] == ["a", "b"]
    w = JsonlWriter(path)
    w.append({"key": "d", "status": "complete"})
    w.close()
    assert [r["key"] for r in read_rows(path)] == ["a", "b", "d"]
    with open(path) as fh:
        assert all(json.loads(line) for line in fh)


def test_coverage_accumulator_counts_dm_robots_per_cell():
    cfg = Config(robots=3)
    acc = CoverageAccumulator(cfg, cells=4, window_s=2.0)   # 2 m cells; samples at ticks 0, 10
    poses = np.array([[0.1, 0.1, 0.0], [7.9, 0.5, 0.0], [4.5, 6.5, 1.0]])
    tel = [Telemetry(0, ROLE_DM, 1, None), Telemetry(1, ROLE_LEADER, 1, None),
           Telemetry(1, ROLE_IDLE, 0, None)]
    for tick in range(40):
        acc(tick, poses, tel, None)
    r = acc.result()
    assert r["samples"] == 2 and r["sampled_s"] == 2.0
    counts = np.array(r["counts"])
    assert counts.sum() == 4 and counts[0, 0] == 2 and counts[0, 3] == 2 and counts[3, 2] == 0
    assert r["cells"] == 4 and r["cell_m"] == 2.0 and "rook" in r["moran_weights"]
    json.dumps(r)


def test_small_sweep_in_process_rows_csv_and_resume(tmp_path):
    out = str(tmp_path / "s.jsonl")
    spec = load_spec(None, {"strategy": "leader,swarm", "black": "0.36,0.44", "robots": "6",
                            "max_time": "8"}, {"reps": 2, "seed0": 3, "coverage": True,
                                               "coverage_cells": 10})
    s = run_sweep(spec, out, jobs=1, quiet=True)
    assert (s["runs"], s["ran"], s["done"], s["failed"]) == (8, 8, 8, 0)
    rows = read_rows(out)
    assert len(rows) == 8
    for r in rows:
        assert r["status"] == "complete" and r["robots"] == 6 and r["sim_time_s"] <= 8.0
        assert r["seed"] == rep_seed(3, r["rep"]) and r["root_seed"] == 3
        assert set(r["axes"]) == {"strategy", "black"}
        assert len(r["coverage"]["counts"]) == 10 and r["coverage"]["samples"] == 8
        assert r["key"] == run_key(r["point"], r["seed"], "in-process", {"cells": 10, "window_s": 500.0})
    with open(s["csv"]) as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 8 and {t["key"] for t in table} == {r["key"] for r in rows}
    assert {"seed", "rep", "black_white_ratio", "dm_robots_steady", "moran_i",
            "axis:strategy", "axis:black"} <= set(table[0])
    # same sweep again: nothing to do; one more rep: only the new runs
    assert run_sweep(spec, out, jobs=1, quiet=True)["ran"] == 0
    spec3 = load_spec(None, {"strategy": "leader,swarm", "black": "0.36,0.44", "robots": "6",
                             "max_time": "8"}, {"reps": 3, "seed0": 3, "coverage": True,
                                                "coverage_cells": 10})
    s3 = run_sweep(spec3, out, jobs=2, quiet=True)
    assert (s3["ran"], s3["skipped"], s3["done"]) == (4, 8, 12)
    assert len(read_rows(out)) == 12


def _rewrite(path, edit):
    rows = read_rows(path)
    with open(path, "w") as fh:
        for r in rows:
            edit(r)
            fh.write(json.dumps(r) + "\n")


def test_resume_refuses_rows_made_with_defaults_that_changed_since(tmp_path):
    """Run keys hash the settings asked for, not the defaults: a row recorded
    under an older default (here the distributed strategy's alpha reading) must
    not be reused as if run now. Negative controls: an untouched store, and the
    same change in a section the strategy never reads, resume without error."""
    out = str(tmp_path / "s.jsonl")
    spec = load_spec(None, {"strategy": "leader,distributed", "black": "0.44", "robots": "6",
                            "max_time": "6"}, {"reps": 1, "seed0": 2})
    assert run_sweep(spec, out, jobs=1, quiet=True)["ran"] == 2
    assert run_sweep(spec, out, jobs=1, quiet=True)["ran"] == 0          # untouched: resumes

    def older_alpha(strategy):
        def edit(r):
            if r["strategy"] == strategy:
                d = r["config"]["controller"]["distributed"]
                d["alpha_update"], d["alpha_hold_s"] = "per-observation", 0.0
                del r["config"]["faults"]["leader_down_s"]   # a key an older row lacks
        return edit

    _rewrite(out, older_alpha("leader"))          # a leader-based run never reads it
    assert run_sweep(spec, out, jobs=1, quiet=True)["ran"] == 0
    _rewrite(out, older_alpha("distributed"))
    before = open(out).read()
    with pytest.raises(ConfigError) as err:
        run_sweep(spec, out, jobs=1, quiet=True)
    msg = str(err.value)
    assert out in msg and "1 finished runs" in msg
    assert "distributed.alpha_update was 'per-observation', is 'per-tick'" in msg
    assert "alpha_hold_s was 0.0, is 50.0" in msg and "leader_down_s" not in msg
    assert open(out).read() == before                                      # nothing lost


# --------------------------------------------------- interrupted sweep (real)

# runs of ~0.35 s each (compiled tick; ~1.5 s pure Python): long enough that the
# stop after the first 3 rows lands before the last of the 12 (with 6 robots for
# 12 s the compiled tick once finished all 12 before the signal)
ARGS = ["sweep", "--strategy", "leader,distributed", "--black", "0.34,0.40,0.46",
        "--robots", "20", "--max-time", "300", "--reps", "2", "--seed0", "5", "--jobs", "2"]
TOTAL = 2 * 3 * 2


def _lines(path):
    try:
        with open(path) as fh:
            return fh.read().count("\n")
    except FileNotFoundError:
        return 0


def _children(pid):
    out = subprocess.run(["ps", "--ppid", str(pid), "-o", "pid=,stat="], capture_output=True,
                         text=True).stdout.split("\n")
    return [int(line.split()[0]) for line in out if line.strip() and "Z" not in line.split()[1]]


def _gone(pids, timeout=15.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        alive = []
        for p in pids:
            try:
                with open(f"/proc/{p}/stat") as fh:
                    if fh.read().split(") ")[1][0] != "Z":
                        alive.append(p)
            except FileNotFoundError:
                pass
        if not alive:
            return True
        time.sleep(0.1)
    return False


def _start_and_stop(out, sig, at_least):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # SIGINT at its default in the child, even if this test runs as a background job
    # (which starts with SIGINT ignored, and Python then keeps ignoring it)
    proc = subprocess.Popen(SUBCDM + ARGS + ["--out", out], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    workers = []
    try:
        deadline = time.monotonic() + 120
        while _lines(out) < at_least:
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "sweep made no progress"
            workers = _children(proc.pid) or workers
            time.sleep(0.05)
        workers = _children(proc.pid) or workers
        proc.send_signal(sig)
        rc = proc.wait(timeout=30)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the workers die with the sweep (SIGINT: terminated; SIGKILL: parent-death signal)
    assert _gone(workers), f"worker processes left running: {workers}"
    for p in workers:           # in case the check above failed
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return rc, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_sweep_resumes_without_redoing_or_losing_runs(tmp_path, sig):
    out = str(tmp_path / "sweep.jsonl")
    rc, err = _start_and_stop(out, sig, at_least=3)
    assert rc == (130 if sig == signal.SIGINT else -signal.SIGKILL), err
    first = read_rows(out)
    n1 = len(first)
    assert 3 <= n1 < TOTAL, f"{n1} runs finished before the stop"
    if sig == signal.SIGINT:
        assert "interrupted" in err
    # rerun: only the missing runs
    res = subprocess.run(SUBCDM + ARGS + ["--out", out], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"{n1} already in" in res.stderr
    rows = read_rows(out)
    keys = [r["key"] for r in rows]
    assert len(keys) == TOTAL and len(set(keys)) == TOTAL          # each run exactly once
    assert rows[:n1] == first                                      # nothing redone or rewritten
    assert all(r["status"] == "complete" for r in rows)
    assert {(r["strategy"], r["black"], r["rep"]) for r in rows} == {
        (s, b, k) for s in ("leader", "distributed") for b in (0.34, 0.40, 0.46) for k in range(2)}
    with open(out) as fh:
        assert all(line.endswith("\n") and json.loads(line) for line in fh)
    csv_path = out[:-len(".jsonl")] + ".csv"
    with open(csv_path) as fh:
        assert len(list(csv.DictReader(fh))) == TOTAL
    # and a third time: nothing left to do
    again = subprocess.run(SUBCDM + ARGS + ["--out", out], capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 0 and f"{TOTAL} already in" in again.stderr
    assert len(read_rows(out)) == TOTAL


# ------------------------------------------------ a plugin's own axes (issue 28)

PLUGINS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "plugins")
QUORUM = "quorum_strategy:Quorum"


def test_plugin_axis_is_crossed_only_with_its_strategy(tmp_path, monkeypatch):
    """`--strategy PLUGIN,leader --set strategy.PLUGIN.k=2:4` is 3 plugin runs and
    1 leader run per repetition (it was 3 leader runs with one trace); the leader
    run's key is the one a sweep without the plugin gives it."""
    monkeypatch.syspath_prepend(PLUGINS)
    flags = {"strategy": f"{QUORUM},leader", f"strategy.{QUORUM}.k": "2:4",
             "robots": "10", "max_time": "6", "black": "0.4"}
    spec = load_spec(None, flags, {"reps": 2, "seed0": 5})
    tasks = expand(spec)
    assert len(tasks) == 2 * (3 + 1)
    leader = [t for t in tasks if t["point"]["strategy"] == "leader"]
    assert len(leader) == 2 and all(f"strategy.{QUORUM}.k" not in t["point"] for t in leader)
    assert leader[0]["axes"] == {"strategy": "leader"}
    plain = expand(load_spec(None, {"strategy": "leader", "robots": "10", "max_time": "6",
                                    "black": "0.4"}, {"reps": 2, "seed0": 5}))
    assert [t["key"] for t in leader] == [t["key"] for t in plain]
    out = str(tmp_path / "p.jsonl")
    s = run_sweep(spec, out, jobs=1, quiet=True)
    assert (s["runs"], s["ran"], s["failed"]) == (8, 8, 0)
    rows = read_rows(out)
    for rep in range(2):
        mine = [r for r in rows if r["rep"] == rep]
        assert sorted((r["strategy"], r["point"].get(f"strategy.{QUORUM}.k")) for r in mine) == \
            sorted([(QUORUM, 2), (QUORUM, 3), (QUORUM, 4), ("leader", None)])
        quorum = {r["point"][f"strategy.{QUORUM}.k"]: r for r in mine if r["strategy"] == QUORUM}
        assert quorum[2]["config"]["strategy_params"][QUORUM] == {"k": 2}
        assert len({r["trace_sha256"] for r in quorum.values()}) == 3   # k changes the run
    # the same in a sweep TOML ([strategy] name = [...] and [strategy."<name>"] k = [...])
    toml = tmp_path / "p.toml"
    toml.write_text(f'robots = 10\nmax_time = 6\nblack = 0.4\n[strategy]\n'
                    f'name = ["{QUORUM}", "leader"]\n[strategy."{QUORUM}"]\nk = [2, 3, 4]\n'
                    f'[sweep]\nreps = 2\nseed0 = 5\n')
    assert len(expand(load_spec(str(toml)))) == 8
    # a resume runs nothing
    assert run_sweep(spec, out, jobs=1, quiet=True)["ran"] == 0


def test_a_strategy_axis_of_a_strategy_not_in_the_sweep_is_an_error(monkeypatch):
    monkeypatch.syspath_prepend(PLUGINS)
    spec = load_spec(None, {"strategy": "leader,swarm", f"strategy.{QUORUM}.k": "2:4"})
    with pytest.raises(ConfigError, match=f"strategy.{QUORUM}.k.*not one of"):
        expand(spec)


def test_the_csv_beside_a_store_summarises_every_run_in_it(tmp_path):
    """Two sweeps grow one store: the CSV beside it (the default) lists the
    runs of both (it listed the last sweep's alone: a committed store of 1320
    runs had a summary of 160); an explicit --csv lists that sweep's runs."""
    out = str(tmp_path / "s.jsonl")
    base = {"robots": "6", "max_time": "2", "black": "0.4"}
    run_sweep(load_spec(None, dict(base, strategy="swarm"), {"reps": 2}), out, jobs=1, quiet=True)
    mine = str(tmp_path / "mine.csv")
    run_sweep(load_spec(None, dict(base, strategy="distributed"), {"reps": 1}), out, mine,
              jobs=1, quiet=True)
    run_sweep(load_spec(None, dict(base, strategy="distributed"), {"reps": 1}), out, jobs=1,
              quiet=True)
    with open(tmp_path / "s.csv") as fh:
        assert sorted(r["strategy"] for r in csv.DictReader(fh)) == ["distributed", "swarm",
                                                                     "swarm"]
    with open(mine) as fh:
        assert [r["strategy"] for r in csv.DictReader(fh)] == ["distributed"]
