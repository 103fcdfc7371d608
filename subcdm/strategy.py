"""What a strategy plugin needs, in one import (stdlib, core and agent only:
robot processes import it, so it pulls in no numpy, zenoh or rerun).

    from subcdm.strategy import Output, Telemetry, ROLE_DM, RandomWalk, Dmvd, ...

The contract (core/strategies.py): a class built as ``Cls(setup)`` from a
``RobotSetup``, with ``step(sense, inbox) -> Output``, and optionally a
``Params`` dataclass for its ``[strategy.<name>]`` config section. It draws
random numbers only from ``setup.rng`` (the robot's own seeded stream).
"""
from __future__ import annotations

from subcdm.agent.controllers.base import disseminated
from subcdm.agent.controllers.dmvd import DISSEMINATE, EXPLORE, Dmvd, ground_colour
from subcdm.agent.controllers.walk import RandomWalk
from subcdm.core.messages import NOTHING_NEAR, Output, Received, RobotSetup, Sense, Telemetry
from subcdm.core.params import (DM_ROLES, ROLE_DM, ROLE_IDLE, ROLE_LEADER, ROLE_RELAY,
                         ControllerParams)
from subcdm.core.protocol import broadcast_problems
from subcdm.core.strategies import GROUP, StrategyError, broadcast_fields, check, names, resolve

# key -> meaning: the shared broadcast keys and every built-in strategy's own
BROADCAST_FIELDS = broadcast_fields()

__all__ = ["BROADCAST_FIELDS", "ControllerParams", "DISSEMINATE", "DM_ROLES", "Dmvd",
           "EXPLORE", "GROUP", "NOTHING_NEAR", "Output", "ROLE_DM", "ROLE_IDLE",
           "ROLE_LEADER", "ROLE_RELAY", "RandomWalk", "Received", "RobotSetup", "Sense",
           "StrategyError", "Telemetry", "broadcast_problems", "check", "disseminated",
           "ground_colour", "names", "resolve"]
