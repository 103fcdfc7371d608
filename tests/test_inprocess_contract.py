"""The in-process engine's per-tick contract check (issue 27 made it reuse
its transposition of the outputs): a step that returns None is a strategy
error naming the robot and the tick, with every robot up and with a robot
down at that tick (whose output is None by design). Before, the first
crashed the engine with a TypeError and the second took the robot for down."""
from __future__ import annotations

import os

import pytest

from subcdm.core.config import build
from subcdm.orchestrator.running.inprocess import InProcessEngine

PLUGINS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "plugins")
NONE = "none_strategy:ReturnsNone"


@pytest.fixture(autouse=True)
def plugins_on_path(monkeypatch):
    monkeypatch.syspath_prepend(PLUGINS)


def cfg_of(fail_robot=3, crash=False):
    data = {"strategy": {"name": NONE, NONE: {"fail_robot": fail_robot, "mode": "telemetry",
                                              "fail_tick": 60}},
            "robots": 10, "seed": 5, "max_time": 8.0, "decision": {"hold_s": 1000.0}}
    if crash:       # one robot down from tick 20 to the end
        data["faults"] = {"crash_robots": 1, "crash_at_s": 2.0, "respawn_after_s": -1.0}
    return build(data)


@pytest.mark.parametrize("crash", [False, True], ids=["all up", "one down"])
def test_a_step_returning_none_fails_the_run_naming_robot_and_tick(crash):
    engine = InProcessEngine(cfg_of(crash=crash))
    down = set(engine.plan.down)
    assert len(down) == (1 if crash else 0)
    robot = 3 if 3 not in down else 4
    if robot != 3:
        engine = InProcessEngine(cfg_of(fail_robot=robot, crash=True))
    result = engine.run()
    assert result["status"] == "failed", result.get("error")
    assert result["ticks"] == 60
    assert result["error"].startswith(f"strategy {NONE!r} failed at robot {robot}, tick 60: ")
    assert "NoneType" in result["error"], result["error"]


@pytest.mark.parametrize("crash", [False, True], ids=["all up", "one down"])
def test_the_same_plugin_with_no_robot_going_wrong_completes(crash):
    """The negative control: the check passes good outputs, and a down
    robot's None is not taken for a breach."""
    result = InProcessEngine(cfg_of(fail_robot=99, crash=crash)).run()
    assert result["status"] == "complete" and result["ticks"] == 80 and "error" not in result
