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

from orchestrator.cli import main as cli_main
from core.config import ConfigError, build
from orchestrator.running.processes import RUN_BASE_MB, ROBOT_PROCESS_MB, available_memory_mb
from world.world import place_robots, placement_capacity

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
