"""Pure robot behaviours: no zenoh, pymunk, rerun or numpy in this package."""
from __future__ import annotations

from agent.controllers.distributed import DistributedController
from agent.controllers.leader import LeaderController
from agent.controllers.swarm import SwarmController
from core.params import STRATEGIES  # noqa: F401  (the names make_controller takes)
from core.seeding import stream


def make_controller(strategy: str, robot_id: int, params, root_seed: int,
                    opinion: int, leader_id=None, life: int = 0):
    """The same construction in the in-process engine and in a robot process.
    ``life`` > 0: a robot restarted after a crash, with a fresh stream."""
    rng = stream(root_seed, f"robot/{robot_id}" + (f"/life{life}" if life else ""))
    if strategy == "swarm":
        return SwarmController(robot_id, params, rng, opinion)
    if strategy == "leader":
        return LeaderController(robot_id, params, rng, opinion, robot_id == leader_id)
    if strategy == "distributed":
        return DistributedController(robot_id, params, rng, opinion)
    raise ValueError(f"unknown strategy {strategy!r}; expected one of {', '.join(STRATEGIES)}")


def controller_of(plan, robot_id: int, life: int = 0):
    """Robot ``robot_id``'s controller in a run (core/run_plan.py: its
    initial opinion and leader); ``life`` as for make_controller."""
    cfg = plan.cfg
    return make_controller(cfg.strategy, robot_id, cfg.controller, cfg.seed,
                           plan.opinions[robot_id], plan.leader_id, life=life)
