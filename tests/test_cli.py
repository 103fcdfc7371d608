"""The ``subcdm simulate`` command line, run as a real subprocess."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from subcdm.orchestrator.observing.results import REQUIRED_KEYS

SCRIPT = Path(sys.executable).with_name("subcdm")


def subcdm(*args, cwd=None, timeout=120):
    cmd = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "subcdm.orchestrator"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def test_simulate_writes_result_with_required_keys(tmp_path):
    out = tmp_path / "results"
    p = subcdm("simulate", "--strategy", "leader", "--black", "0.44", "--robots", "20",
               "--seed", "7", "--max-time", "20", "--out", str(out))
    assert p.returncode == 0, p.stderr
    path = Path(p.stdout.strip().splitlines()[-1])  # the last line is the result's path
    assert path.parent == out and path.suffix == ".json" and path.exists()
    # the result, and by default its Rerun recording beside it
    assert sorted(f.name for f in out.iterdir()) == sorted([path.name, path.stem + ".rrd"])
    res = json.loads(path.read_text())
    missing = [k for k in REQUIRED_KEYS if k not in res]
    assert not missing
    assert (res["strategy"], res["black"], res["robots"], res["seed"]) == ("leader", 0.44, 20, 7)
    assert res["sim_time_s"] == 20.0 and res["decision"] is None and res["correct"] is None
    assert res["decision_time_s"] is None
    assert isinstance(res["wall_time_s"], float) and len(res["trace_sha256"]) == 64
    assert res["dm_robots_steady"] is not None
    assert len(res["dm_robots_per_s"]) == 20
    assert res["config"]["robots"] == 20 and res["config"]["max_time"] == 20.0
    assert "decision:" in p.stdout                    # the summary
    assert "DM robots=" in p.stderr                   # the progress line


@pytest.mark.slow          # two runs of the installed command (determinism: test_determinism.py)
def test_simulate_same_seed_same_hash_and_trace_file(tmp_path):
    args = ("simulate", "--strategy", "distributed", "--robots", "15", "--seed", "3",
            "--max-time", "10", "--quiet", "--trace")
    a = subcdm(*args, "--out", str(tmp_path / "a"), "--name", "run")
    b = subcdm(*args, "--out", str(tmp_path / "b"), "--name", "run")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    ra = json.loads((tmp_path / "a" / "run.json").read_text())
    rb = json.loads((tmp_path / "b" / "run.json").read_text())
    assert ra["trace_sha256"] == rb["trace_sha256"]
    ta = (tmp_path / "a" / "run.trace.jsonl").read_text()
    assert ta == (tmp_path / "b" / "run.trace.jsonl").read_text()
    assert len(ta.splitlines()) == ra["ticks"] == 100
    assert "DM robots=" not in a.stderr               # --quiet


def test_python_dash_m_orchestrator_works(tmp_path):
    p = subprocess.run([sys.executable, "-m", "subcdm.orchestrator", "simulate", "--robots", "10",
                        "--max-time", "2", "--quiet", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert Path(p.stdout.strip().splitlines()[-1]).exists()


def test_config_file_and_flags(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('strategy = "swarm"\nrobots = 30\nseed = 4\nmax_time = 5\n')
    p = subcdm("simulate", "--config", str(cfg), "--robots", "12", "--quiet",
               "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    res = json.loads(Path(p.stdout.strip().splitlines()[-1]).read_text())
    assert (res["strategy"], res["robots"], res["seed"], res["sim_time_s"]) == ("swarm", 12, 4, 5.0)


@pytest.mark.parametrize("text,key", [("robts = 10\n", "robts"),
                                      ("[leader]\nn_opp = 3\n", "leader.n_opp"),
                                      ("black = 2.0\n", "black")])
def test_bad_config_exits_nonzero_naming_key(tmp_path, text, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    p = subcdm("simulate", "--config", str(cfg), "--out", str(tmp_path / "r"))
    assert p.returncode != 0
    assert key in p.stderr and str(cfg) in p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


def test_bad_flag_exits_nonzero(tmp_path):
    p = subcdm("simulate", "--strategy", "voting", "--out", str(tmp_path))
    assert p.returncode != 0 and "voting" in p.stderr
    p = subcdm("simulate", "--black", "1.5", "--out", str(tmp_path))
    assert p.returncode != 0 and "'black'" in p.stderr and "Traceback" not in p.stderr
    assert list(tmp_path.iterdir()) == []
