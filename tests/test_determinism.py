"""Same config + seed = same run, tick by tick; different seeds differ; no
global random generator is used (issue 2, "Determinism")."""
from __future__ import annotations

import hashlib
import json
import random

import numpy as np
import pytest

from subcdm.agent.controllers import STRATEGIES
from subcdm.core.seeding import derive_seed, stream
from subcdm.orchestrator.running.inprocess import InProcessEngine

from conftest import cfg_for

# Runs that change between identical runs by nature.
VOLATILE = {"wall_time_s", "real_time_factor", "host"}


def only_fast(strategy) -> list:
    """Every strategy, the others than ``strategy`` marked slow (the fast tier
    runs each check once; every strategy's determinism is also pinned by
    tests/test_reference_traces.py)."""
    return [s if s == strategy else pytest.param(s, marks=pytest.mark.slow) for s in STRATEGIES]


def run(cfg, trace_path=None):
    return InProcessEngine(cfg, trace_path=trace_path).run()


def stable(result):
    return {k: v for k, v in result.items() if k not in VOLATILE}


def test_seed_streams_are_stable_and_independent():
    assert derive_seed(7, "tiles") == derive_seed(7, "tiles")
    assert derive_seed(7, "tiles") != derive_seed(7, "radio")
    assert derive_seed(7, "tiles") != derive_seed(8, "tiles")
    assert stream(7, "robot/1").random() == stream(7, "robot/1").random()
    # the documented derivation (hash of root seed and stream name), pinned:
    # changing it would silently change every recorded run
    digest = hashlib.sha256(b"subcdm/7/tiles").digest()
    assert derive_seed(7, "tiles") == int.from_bytes(digest[:8], "little")


@pytest.mark.parametrize("strategy", only_fast("distributed"))
def test_same_seed_same_trace(strategy, tmp_path):
    cfg = cfg_for(strategy, 5)
    a = run(cfg, tmp_path / "a.jsonl")
    b = run(cfg, tmp_path / "b.jsonl")
    c = run(cfg)                                   # hash is computed without a file too
    assert a["ticks"] == 600                       # the whole minute was run
    assert a["trace_sha256"] == b["trace_sha256"] == c["trace_sha256"]
    assert len(a["trace_sha256"]) == 64
    assert stable(a) == stable(b) == stable(c)
    ta = (tmp_path / "a.jsonl").read_text()
    tb = (tmp_path / "b.jsonl").read_text()
    assert ta == tb
    lines = ta.splitlines()
    assert len(lines) == a["ticks"]
    first, last = json.loads(lines[0]), json.loads(lines[-1])
    assert first["tick"] == 0 and last["tick"] == a["ticks"] - 1
    for key in ("x", "y", "theta", "opinion", "role", "s", "alpha"):
        assert len(first[key]) == 20
    assert sorted(first["opinion"]) == [0] * 10 + [1] * 10     # exactly 50:50 at the start
    assert first["x"] != last["x"]                              # robots moved


@pytest.mark.parametrize("strategy", only_fast("leader"))
def test_different_seeds_differ(strategy):
    hashes = {run(cfg_for(strategy, seed))["trace_sha256"] for seed in (5, 6, 7)}
    assert len(hashes) == 3


def test_any_config_change_changes_the_trace():
    base = run(cfg_for("distributed", 5))["trace_sha256"]
    assert run(cfg_for("distributed", 5, black=0.34))["trace_sha256"] != base
    assert run(cfg_for("distributed", 5, comm={"drop": 0.2}))["trace_sha256"] != base
    # perception noise shows where every robot decides (in a 20-robot
    # distributed minute only ~2 members perceive, and may not change opinion)
    swarm = run(cfg_for("swarm", 5))["trace_sha256"]
    assert run(cfg_for("swarm", 5, noise={"ground": 0.1}))["trace_sha256"] != swarm


def test_trace_hash_covers_every_tick(tmp_path):
    # a shorter run of the same seed is a prefix of the longer one, and the
    # recorded lines agree, but the hashes differ
    long_ = run(cfg_for("swarm", 5), tmp_path / "l.jsonl")
    short = run(cfg_for("swarm", 5, max_time=30.0), tmp_path / "s.jsonl")
    ll = (tmp_path / "l.jsonl").read_text().splitlines()
    sl = (tmp_path / "s.jsonl").read_text().splitlines()
    assert len(sl) == 300 and sl == ll[:300]
    assert short["trace_sha256"] != long_["trace_sha256"]


@pytest.mark.parametrize("strategy", only_fast("swarm"))
def test_global_random_generators_are_neither_used_nor_consumed(strategy):
    cfg = cfg_for(strategy, 9, comm={"drop": 0.1}, noise={"ground": 0.05})
    random.seed(1)
    np.random.seed(1)
    before_py, before_np = random.getstate(), np.random.get_state()
    a = run(cfg)
    # nothing drew from the global generators
    assert random.getstate() == before_py
    after_np = np.random.get_state()
    assert after_np[0] == before_np[0] and (after_np[1] == before_np[1]).all() \
        and after_np[2:] == before_np[2:]
    # and their state does not influence the run
    random.seed(12345)
    np.random.seed(54321)
    for _ in range(17):
        random.random()
        np.random.random()
    b = run(cfg)
    assert stable(a) == stable(b)
