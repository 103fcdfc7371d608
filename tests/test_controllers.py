"""What every controller shares (issue 2): the controllers import nothing heavy, the
run's initial opinions and leader, one random stream per robot.

Each controller's own tests: test_controller_dmvd.py (DMVD, the voter rules, the swarm
controller), test_controller_leader.py, test_controller_distributed.py,
test_controller_walk.py (random walk, obstacle avoidance). They drive the real
controllers of ``agent/controllers`` with hand-made ``Sense`` values and inbox tuples
``(sender, range, bearing, payload)``; statistical checks use a 4-sigma (or wider)
band (conftest.within) so they fail only when the behaviour is wrong, not by bad luck.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from subcdm.agent.controllers import STRATEGIES, make_controller
from subcdm.core.params import ControllerParams
from subcdm.core.initial import initial_leader, initial_opinions


# --------------------------------------------------------------------------- purity


def test_controllers_import_no_heavy_dependencies():
    code = ("import subcdm.agent.controllers, subcdm.core.messages, subcdm.core.params, subcdm.core.initial, sys; "
            "print(sorted(m for m in sys.modules "
            "if m.split('.')[0] in {'zenoh', 'pymunk', 'rerun', 'numpy'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]", out.stdout


# --------------------------------------------------------------------------- plan


def test_initial_opinions_exactly_half_and_seeded():
    for n in (2, 20, 100, 101):
        ops = initial_opinions(7, n)
        assert len(ops) == n
        assert ops.count(0) == n // 2 and ops.count(1) == n - n // 2
    assert initial_opinions(7, 100) == initial_opinions(7, 100)
    assert initial_opinions(7, 100) != initial_opinions(8, 100)
    assert 0 <= initial_leader(7, 100) < 100


def test_make_controller_builds_every_strategy_with_own_stream():
    p = ControllerParams()
    for strategy in STRATEGIES:
        a = make_controller(strategy, 3, p, 11, 1, leader_id=0)
        b = make_controller(strategy, 4, p, 11, 1, leader_id=0)
        assert a.id == 3 and a.opinion == 1
        assert a.rng.random() != b.rng.random()   # one stream per robot
    with pytest.raises(ValueError, match="unknown strategy"):
        make_controller("nope", 0, p, 1, 0)
