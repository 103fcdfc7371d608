"""The random-subset plugin on its own: its contract, its subset, its runs.
Run from the plugin's directory (``pytest tests``) after
``pip install -e examples/subcdm-random-subset`` (or with it on sys.path)."""
from __future__ import annotations

import os
import random
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from subcdm.strategy import (ROLE_DM, ROLE_IDLE, ControllerParams, RobotSetup, Sense,  # noqa: E402
                             NOTHING_NEAR, check)
from subcdm_random_subset import RandomSubset, RandomSubsetParams  # noqa: E402

NAME = "subcdm_random_subset:RandomSubset"


def robot(rid, p_member=0.3, seed=1):
    return RandomSubset(RobotSetup(rid, 1, random.Random(seed * 1000 + rid), ControllerParams(),
                                   RandomSubsetParams(p_member), None, 100))


def test_it_keeps_the_contract():
    check(NAME, ControllerParams(), RandomSubsetParams(0.5))
    check(NAME, ControllerParams(), RandomSubsetParams(1.0))


def test_the_subset_is_about_p_member_of_the_swarm():
    members = sum(robot(r, 0.3).member for r in range(2000))
    assert 540 <= members <= 660          # 600 expected, about 4.7 sd either way
    assert not any(robot(r, 0.0).member for r in range(100))
    assert all(robot(r, 1.0).member for r in range(100))


def test_non_members_are_idle_and_silent_members_decide():
    idle = next(r for r in (robot(i) for i in range(50)) if not r.member)
    member = next(r for r in (robot(i) for i in range(50)) if r.member)
    said = []
    for t in range(300):
        out = idle.step(Sense(t, (0.0,) * 4, NOTHING_NEAR), ())
        assert out.broadcast is None and out.telemetry.role == ROLE_IDLE
        out = member.step(Sense(t, (0.0,) * 4, NOTHING_NEAR), ())
        assert out.telemetry.role == ROLE_DM
        said.append(out.broadcast)
    assert {"o": 1, "d": 1} in said or {"o": 0, "d": 1} in said


def test_a_run_is_deterministic_and_decides_in_its_subset():
    import subcdm
    a = subcdm.simulate(strategy=NAME, black=0.3, seed=2, robots=40, max_time=300,
                        strategy_params={"p_member": 0.5})
    b = subcdm.simulate(strategy=NAME, black=0.3, seed=2, robots=40, max_time=300,
                        strategy_params={"p_member": 0.5})
    assert a.trace_sha256 == b.trace_sha256
    assert 10 <= a.dm_robots_steady <= 30
    assert a.decision in (0, 1, None)
