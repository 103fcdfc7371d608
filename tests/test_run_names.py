"""Default run names never collide within one --out (issue 28): the scenario
and the engine are in the name, so the README tour's steps (the same seed in
the emulator and the in-process engine, then with a scenario) keep their
own files; the CLI and the Python API name a run alike."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import subcdm
from subcdm.core.config import build
from subcdm.orchestrator.observing.results import run_name

SUBCDM = str(Path(sys.executable).with_name("subcdm"))


def test_the_name_holds_strategy_ratio_size_seed_scenario_and_engine():
    cfg = build({"strategy": "leader", "black": 0.44, "robots": 100, "seed": 7})
    assert run_name(cfg, "emulator") == "leader-b0.44-n100-s7-emulator"
    assert run_name(cfg, "in-process") == "leader-b0.44-n100-s7-in-process"
    assert run_name(cfg, "in-process", "noise-20") == "leader-b0.44-n100-s7-noise-20-in-process"
    # a scenario file is named by its stem; the baseline scenario adds nothing
    assert run_name(cfg, "emulator", "/tmp/x/my-cut.toml") == "leader-b0.44-n100-s7-my-cut-emulator"
    assert run_name(cfg, "emulator", "baseline") == run_name(cfg, "emulator")
    with pytest.raises(ValueError, match="engine 'sim'"):
        run_name(cfg, "sim")


def test_the_tour_steps_keep_their_own_files_in_one_out(tmp_path):
    """simulate, then simulate with a scenario, then the API: three runs of
    the same strategy and seed, three names, nothing overwritten."""
    common = ["--strategy", "leader", "--robots", "10", "--seed", "7", "--max-time", "3",
              "--no-rrd", "--quiet", "--out", str(tmp_path)]
    a = subprocess.run([SUBCDM, "simulate", *common], capture_output=True, text=True, timeout=120)
    b = subprocess.run([SUBCDM, "simulate", *common, "--scenario", "crash"], capture_output=True,
                       text=True, timeout=120)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    assert Path(a.stdout.split()[-1]).name == "leader-b0.44-n10-s7-in-process.json"
    assert Path(b.stdout.split()[-1]).name == "leader-b0.44-n10-s7-crash-in-process.json"
    assert "is taken" not in a.stderr + b.stderr and "-2" not in a.stderr + b.stderr
    # the API names it as the CLI does: here the name is taken, so it gets -2 (and says so
    # in Result.path)
    r = subcdm.simulate("leader", 0.44, 7, robots=10, max_time=3, out=str(tmp_path))
    assert Path(r.path).name == "leader-b0.44-n10-s7-in-process-2.json"
    r = subcdm.simulate("leader", 0.44, 7, robots=10, max_time=3, scenario="noise-20",
                        out=str(tmp_path))
    assert Path(r.path).name == "leader-b0.44-n10-s7-noise-20-in-process.json"
