"""Bad input on the command line or in a config file (issue 13, item 4): exit
code 2, a message naming the key (or flag) and its value, and nothing started
or written; the quick bounds behind ``--robots`` (placement for both engines,
the host's memory for ``run``) hold against the real placement and /proc."""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from subcdm.orchestrator.cli import main as cli_main
from subcdm.core.config import ConfigError, build
from subcdm.orchestrator.running.processes import RUN_BASE_MB, ROBOT_PROCESS_MB, available_memory_mb
from subcdm.world.world import place_robots, placement_capacity

SUBCDM = os.path.join(os.path.dirname(sys.executable), "subcdm")

# id: (command, flags, config file text or None, what the message must name)
BAD = {
    "max-time inf": ("simulate", ["--max-time", "inf"], None, ["'max_time'", "inf"]),
    "max-time nan": ("run", ["--max-time", "nan"], None, ["'max_time'", "nan"]),
    "max-time 0": ("run", ["--max-time", "0"], None, ["'max_time'", "0"]),
    "max-time below one tick": ("simulate", ["--max-time", "0.04"], None,
                                ["'max_time'", "0.04", "one tick"]),
    "arena size 0": ("simulate", [], "[arena]\nsize = 0\n", ["'arena.size'", "0"]),
    "arena size negative": ("run", [], "[arena]\nsize = -8\n", ["'arena.size'", "-8"]),
    "tile 0": ("simulate", [], "[arena]\ntile = 0\n", ["'arena.tile'", "0"]),
    "tile not dividing the arena": ("simulate", [], "[arena]\ntile = 0.3\n",
                                    ["'arena.tile'", "0.3", "8.0"]),
    "tile larger than the arena": ("run", [], "[arena]\ntile = 9.0\n", ["'arena.tile'", "9.0"]),
    "too many tiles": ("simulate", [], "[arena]\nsize = 4000.0\ntile = 0.2\n",
                       ["'arena.tile'", "4000.0"]),
    "body diameter 0": ("simulate", [], "[body]\ndiameter = 0\n", ["'body.diameter'", "0"]),
    "body mass 0": ("run", [], "[body]\nmass = 0\n", ["'body.mass'", "0"]),
    "body mass inf": ("simulate", [], "[body]\nmass = inf\n", ["'body.mass'", "inf"]),
    "wheel base 0": ("simulate", [], "[body]\nwheel_base = 0\n", ["'body.wheel_base'", "0"]),
    "straight walk inf": ("simulate", [], "[walk]\nstraight_mean_s = inf\n",
                          ["'walk.straight_mean_s'", "inf"]),
    "arena too small for the robots": ("simulate", ["--robots", "100"], "[arena]\nsize = 1.0\n",
                                       ["'robots'", "100", "1.0", "at most 14"]),
    "robot wider than the arena": ("run", ["--robots", "1"], "[body]\ndiameter = 9.0\n",
                                   ["'robots'", "9.0", "8.0"]),
    "robots beyond any placement": ("run", ["--robots", "5000"], None,
                                    ["'robots'", "5000", "at most 1103"]),
    "emulator speed 0": ("run", [], "[emulator]\nspeed = 0\n", ["'emulator.speed'", "0"]),
    "--speed 0": ("run", ["--clock", "realtime", "--speed", "0"], None,
                  ["'emulator.speed'", "0"]),
    "deadline 0": ("run", [], "[emulator]\ndeadline_s = 0\n", ["'emulator.deadline_s'", "0"]),
    "lease too short": ("run", [], "[emulator]\nlease_ms = 100\n",
                        ["'emulator.lease_ms'", "100", ">= 500"]),
    "--start-timeout 0": ("run", ["--start-timeout", "0"], None,
                          ["'emulator.start_timeout_s'", "0"]),
    "fixed s above s_max": ("simulate", ["--strategy", "distributed"],
                            "[distributed]\nfixed_s = 11\n", ["'distributed.fixed_s'", "11", "10"]),
    "s_max beyond the trace's int16": ("simulate", [], "[leader]\ns_max = 40000\n",
                                       ["'leader.s_max'", "40000"]),
    "black 1.5": ("simulate", ["--black", "1.5"], None, ["'black'", "1.5"]),
    "robots 0": ("run", ["--robots", "0"], None, ["'robots'", "0"]),
    "leader id not a robot": ("simulate", ["--robots", "10", "--leader-id", "10"], None,
                              ["'leader_id'", "10"]),
    "unknown key": ("run", [], "[arena]\nsise = 8\n", ["'arena.sise'"]),
    "config is a directory": ("simulate", ["--config", "."], None, ["config file", "."]),
    "--out is a file": ("run", ["--out", "afile"], None, ["--out afile"]),
    "bad --run-id": ("run", ["--run-id", "a/b"], None, ["--run-id", "'a/b'"]),
    "--external-agents without --connect": ("run", ["--external-agents"], None,
                                            ["--external-agents", "--connect"]),
}


def _argv(tmp_path, command, flags, toml):
    argv = [command, "--quiet"]
    if "--out" not in flags:
        argv += ["--out", str(tmp_path / "results")]
    if toml is not None:
        (tmp_path / "bad.toml").write_text(toml)
        argv += ["--config", str(tmp_path / "bad.toml")]
    return argv + flags


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_input_is_exit_2_naming_the_key_with_nothing_started(tmp_path, monkeypatch,
                                                                 capsys, case):
    command, flags, toml, named = BAD[case]
    (tmp_path / "afile").write_text("")
    monkeypatch.chdir(tmp_path)
    argv = _argv(tmp_path, command, flags, toml)
    before = set(os.listdir(tmp_path))
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    for text in named:
        assert text in err, f"{text!r} not in {err!r}"
    if toml is not None and "sise" not in toml:
        assert str(tmp_path / "bad.toml") in err or "'robots'" in err, err
    assert "Traceback" not in err
    # nothing written: no results directory, result, trace or recording
    assert set(os.listdir(tmp_path)) == before


def test_bad_input_from_the_installed_command_is_exit_2_without_a_traceback(tmp_path):
    """The same through the real entry point: the process's own exit code."""
    (tmp_path / "bad.toml").write_text("[emulator]\nspeed = 0\n")
    p = subprocess.run([SUBCDM, "run", "--config", "bad.toml", "--out", "results"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "'emulator.speed'" in p.stderr and "bad.toml" in p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"]


def test_run_refuses_more_robot_processes_than_the_memory_holds(tmp_path, monkeypatch, capsys):
    """``--robots`` beyond what MemAvailable holds at ~5.5 MB a robot process:
    refused before anything is forked (the arena is made large enough that
    placement is not what refuses it)."""
    avail = available_memory_mb()
    assert avail is not None and avail > 0, "no MemAvailable in /proc/meminfo"
    robots = int((avail - RUN_BASE_MB) / ROBOT_PROCESS_MB) + 200
    # an arena (whole 0.2 m tiles) whose placement bound admits them
    size = 0.2 * math.ceil(math.sqrt(robots * math.pi * 0.18 ** 2 / 4 / 0.45) / 0.2 + 2)
    assert placement_capacity(size, 0.085) >= robots
    (tmp_path / "big.toml").write_text(f"robots = {robots}\n[arena]\nsize = {size:.1f}\n")
    monkeypatch.chdir(tmp_path)
    assert cli_main(["run", "--config", "big.toml", "--out", "results", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"'robots' = {robots}" in err and "MemAvailable" in err, err
    assert not (tmp_path / "results").exists()
    # the same run with the in-process engine is not refused for memory
    cfg = build({"robots": robots, "arena": {"size": round(size, 1)}})
    assert cfg.robots == robots


SIZES = (0.3, 0.5, 0.8, 1.0, 1.3, 2.0, 3.0)


@pytest.mark.parametrize("size", SIZES)
def test_the_placement_bound_is_one_the_placement_meets(size):
    """At the bound the real placement succeeds, 30 seeds (0..29) per arena;
    one robot more is refused by the config, before any placement."""
    r = 0.085
    n = placement_capacity(size, r)
    assert n >= 1
    for seed in range(30):
        poses = place_robots(n, size, r, np.random.default_rng(seed))
        assert len(poses) == n
    cfg = build({"robots": n, "arena": {"size": size, "tile": size / 10}})
    assert cfg.robots == n
    with pytest.raises(ConfigError, match="'robots'"):
        build({"robots": n + 1, "arena": {"size": size, "tile": size / 10}})


def test_the_papers_arena_holds_the_bound_quickly():
    """8 m, the paper's arena: the bound (1103) is placed for 5 seeds (0..4)."""
    n = placement_capacity(8.0, 0.085)
    assert n == 1103
    for seed in range(5):
        assert len(place_robots(n, 8.0, 0.085, np.random.default_rng(seed))) == n


# Issue 26: the inputs that ended in a traceback with exit 1. Each runs in a
# directory holding: afile (a file), adir/ (a directory), bad8.toml (not
# UTF-8), result.json (a run's result), garbage.jsonl (not a store), and
# rofs/ (read-only: a read-only tmpfs when we may mount one, else mode 555).
# id: (argv, what the one-line message must name)
MORE = {
    "sweep --out a directory": (["sweep", "--strategy", "swarm", "--out", "adir"],
                                ["--out adir", "is a directory"]),
    "sweep --out read-only": (["sweep", "--strategy", "swarm", "--out", "rofs/s.jsonl"],
                              ["--out rofs/s.jsonl", "cannot write"]),
    "sweep --csv a directory": (["sweep", "--strategy", "swarm", "--csv", "adir"],
                                ["--csv adir", "is a directory"]),
    "sweep --out .gz": (["sweep", "--strategy", "swarm", "--out", "s.jsonl.gz"],
                        ["s.jsonl.gz", "read only"]),
    "sweep --seeds x": (["sweep", "--strategy", "swarm", "--seeds", "x"], ["seeds", "'x'"]),
    "sweep --seeds -1": (["sweep", "--strategy", "swarm", "--seeds", "-1"], ["seeds", "-1"]),
    "sweep --jobs 0": (["sweep", "--strategy", "swarm", "--jobs", "0"], ["--jobs", "0"]),
    "sweep --jobs -3": (["sweep", "--strategy", "swarm", "--jobs", "-3"], ["--jobs", "-3"]),
    "sweep --reps 1e9": (["sweep", "--strategy", "swarm", "--reps", "1000000000"],
                         ["1000000000 runs", "100000"]),
    "sweep 1e9 black values": (["sweep", "--strategy", "swarm", "--black", "0:1:1e-9"],
                               ["1000000000 values", "100000"]),
    "sweep 1e12 int values": (["sweep", "--set", "robots=1:1000000000000"],
                              ["1000000000000 values"]),
    "sweep product over the limit": (["sweep", "--black", "0.3:0.5:0.001", "--robots",
                                      "10:400", "--reps", "2"], ["runs", "100000"]),
    "sweep range with nan": (["sweep", "--black", "0:nan:0.1"], ["'black'", "0:nan:0.1"]),
    "sweep --coverage-cells 0": (["sweep", "--coverage", "--coverage-cells", "0"],
                                 ["coverage_cells", "0"]),
    "sweep --coverage-window -1": (["sweep", "--coverage", "--coverage-window", "-1"],
                                   ["coverage_window_s", "-1"]),
    "sweep spec not UTF-8": (["sweep", "bad8.toml"], ["bad8.toml", "UTF-8"]),
    "sweep on a garbage store": (["sweep", "--strategy", "swarm", "--robots", "10",
                                  "--max-time", "2", "--out", "garbage.jsonl"],
                                 ["garbage.jsonl line 2", "not a result row"]),
    "simulate config not UTF-8": (["simulate", "--config", "bad8.toml"], ["bad8.toml", "UTF-8"]),
    "simulate scenario not UTF-8": (["simulate", "--scenario", "bad8.toml"],
                                    ["bad8.toml", "UTF-8"]),
    "simulate --name ../x": (["simulate", "--name", "../x"], ["--name '../x'"]),
    "simulate --name a/b": (["simulate", "--name", "a/b"], ["--name 'a/b'"]),
    "simulate --name ..": (["simulate", "--name", ".."], ["--name '..'"]),
    "simulate --rrd in a missing directory": (["simulate", "--rrd", "nowhere/deeper/x.rrd"],
                                              ["--rrd nowhere/deeper/x.rrd", "no such directory"]),
    "simulate --rrd a directory": (["simulate", "--rrd", "adir"], ["--rrd adir", "directory"]),
    "simulate --rrd read-only": (["simulate", "--rrd", "rofs/x.rrd"], ["--rrd rofs/x.rrd"]),
    "simulate --out read-only": (["simulate", "--out", "rofs"], ["--out rofs", "cannot"]),
    "simulate --rerun-connect garbage": (["simulate", "--rerun-connect", "garbage"],
                                         ["--rerun-connect 'garbage'"]),
    "run --connect garbage!!": (["run", "--connect", "garbage!!"], ["--connect 'garbage!!'"]),
    "run --log-dir a file": (["run", "--log-dir", "afile"], ["--log-dir afile", "file"]),
    "report on a directory": (["report", "adir", "--out", "rep"], ["adir", "is a directory"]),
    "report on a result JSON": (["report", "result.json", "--out", "rep"],
                                ["result.json", "result JSON, not a sweep store"]),
    "report on a garbage store": (["report", "garbage.jsonl", "--out", "rep"],
                                  ["garbage.jsonl line 2"]),
    "report --out a file": (["report", "good.jsonl", "--out", "afile"], ["afile"]),
}


@pytest.fixture
def bad_inputs_dir(tmp_path):
    """The directory MORE's inputs name (see there)."""
    import json
    (tmp_path / "afile").write_text("")
    (tmp_path / "adir").mkdir()
    (tmp_path / "bad8.toml").write_bytes(b"robots = 10\n# \xff\xfe\n")
    (tmp_path / "result.json").write_text(json.dumps({"strategy": "swarm", "seed": 1},
                                                     indent=1))
    good = {"key": "k", "status": "complete", "strategy": "swarm", "black": 0.44,
            "robots": 10, "seed": 1, "decision": 1, "correct": True, "decision_time_s": 5.0,
            "dm_robots_steady": 10, "sim_time_s": 5.0, "wall_time_s": 0.1, "trace_sha256": "x",
            "config": {"max_time": 10.0}, "point": {}, "axes": {}}
    (tmp_path / "good.jsonl").write_text(json.dumps(good) + "\n")
    (tmp_path / "garbage.jsonl").write_text(json.dumps(good) + "\nnot json at all\n"
                                            + json.dumps(dict(good, key="k2")) + "\n")
    ro = tmp_path / "rofs"
    ro.mkdir()
    mounted = os.geteuid() == 0 and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k,ro", "tmpfs", str(ro)],
        capture_output=True).returncode == 0
    if not mounted:
        ro.chmod(0o555)     # read-only for anyone but root
    yield tmp_path
    if mounted:
        subprocess.run(["umount", str(ro)], check=True)
    else:
        ro.chmod(0o755)


@pytest.mark.parametrize("case", list(MORE), ids=list(MORE))
def test_more_bad_input_is_one_line_exit_2(bad_inputs_dir, monkeypatch, capsys, case):
    argv, named = MORE[case]
    monkeypatch.chdir(bad_inputs_dir)
    if argv[0] in ("sweep", "simulate", "run"):
        argv = argv + ["--quiet"]
    if argv[0] == "sweep" and "--out" not in argv:
        argv = argv + ["--out", "s.jsonl"]
    if argv[0] in ("simulate", "run") and "--out" not in argv:
        argv = argv + ["--out", "results"]
    before = sorted(os.listdir(bad_inputs_dir))
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for text in named:
        assert text in err, f"{text!r} not in {err!r}"
    # nothing written outside --out, nothing started: the directory as it was
    # (a sweep's store is made only once it is checked)
    assert sorted(os.listdir(bad_inputs_dir)) == before
    assert not os.path.exists(bad_inputs_dir.parent / "x.json")
