"""The one controller interface: ``step(sense, inbox) -> Output``.

A controller is a pure state machine: it sees only its own senses and the
messages the radio delivered, draws only from its own seeded stream, and
returns wheel speeds, an optional broadcast and its telemetry.
"""
from __future__ import annotations

from functools import partial

from subcdm.agent.controllers.dmvd import Dmvd
from subcdm.agent.controllers.walk import RandomWalk
from subcdm.core.messages import Output, Telemetry
from subcdm.core.params import ControllerParams

# Output and Telemetry built straight from a tuple of all their fields. A
# NamedTuple's generated __new__ is a Python-level call; every robot makes two
# per tick, so the hot controllers use these (the same objects, all fields,
# Telemetry's ``final`` included, must be given).
make_output = partial(tuple.__new__, Output)
make_telemetry = partial(tuple.__new__, Telemetry)


class Controller:
    """Shared parts: the random walk, DMVD and the robot's seeded stream."""

    def __init__(self, robot_id: int, params: ControllerParams, rng, opinion: int):
        self.id = robot_id
        self.params = params
        self.rng = rng
        self.tick_rate = params.tick_rate
        self.walk = RandomWalk(params.walk, rng, params.tick_rate)
        self.dmvd = Dmvd(params.dmvd, rng, params.tick_rate, opinion)

    @classmethod
    def from_setup(cls, setup):
        """Built by core/strategies.py from a subcdm.core.messages.RobotSetup."""
        return cls(setup.robot_id, setup.params, setup.rng, setup.opinion)

    @property
    def opinion(self) -> int:
        return self.dmvd.opinion

    def step(self, sense, inbox):  # pragma: no cover - interface
        raise NotImplementedError


def disseminated(inbox):
    """(id, opinion) of every disseminating robot heard directly. Inbox items
    are (sender, range, bearing, payload) tuples (``subcdm.core.messages.Received``)."""
    return [(m[0], m[3]["o"]) for m in inbox if "d" in m[3]]
