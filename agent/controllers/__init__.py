"""Pure robot behaviours: no zenoh, pymunk, rerun or numpy in this package.

The strategies are found by name through core/strategies.py (the entry-point
group ``subcdm.strategies``, where pyproject.toml registers these three, or
``module:Class``), so a plugin is built here exactly as a built-in is."""
from __future__ import annotations

from subcdm.core import strategies
from subcdm.core.messages import RobotSetup
from subcdm.core.seeding import stream

STRATEGIES = strategies.BUILTIN   # the built-in names (this distribution's entry points)


def make_controller(strategy: str, robot_id: int, params, root_seed: int,
                    opinion: int, leader_id=None, life: int = 0, strategy_params=None,
                    robots: int = 0):
    """The same construction in the in-process engine and in a robot process.
    ``life`` > 0: a robot restarted after a crash, with a fresh stream;
    ``strategy_params``: the plugin's Params (its [strategy.<name>] section)."""
    rng = stream(root_seed, f"robot/{robot_id}" + (f"/life{life}" if life else ""))
    try:
        found = strategies.resolve(strategy)
    except strategies.StrategyError as exc:
        raise ValueError(str(exc)) from None
    return found.build(RobotSetup(robot_id, opinion, rng, params, strategy_params, leader_id,
                                  robots))


def controller_of(plan, robot_id: int, life: int = 0):
    """Robot ``robot_id``'s controller in a run (core/run_plan.py: its
    initial opinion and leader); ``life`` as for make_controller."""
    cfg = plan.cfg
    params = strategies.run_params(cfg)
    return make_controller(cfg.strategy, robot_id, cfg.controller, cfg.seed,
                           plan.opinions[robot_id], plan.leader_id, life=life,
                           strategy_params=params, robots=cfg.robots)
