"""Whole-swarm DMVD baseline: every robot decides, all the time."""
from __future__ import annotations

from agent.controllers.base import Controller, disseminated
from agent.messages import Output, Telemetry
from agent.params import ROLE_DM


class SwarmController(Controller):
    def step(self, sense, inbox) -> Output:
        diss = self.dmvd.step(self.colour(sense), disseminated(inbox))
        command = self.walk.step(sense.proximity)
        op = self.dmvd.opinion
        broadcast = {"o": op, "d": 1} if diss else None
        return Output(command, broadcast, Telemetry(op, ROLE_DM, 0, None))
