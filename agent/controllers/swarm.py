"""Whole-swarm DMVD baseline: every robot decides, all the time."""
from __future__ import annotations

from subcdm.agent.controllers.base import Controller, disseminated, make_output, make_telemetry
from subcdm.agent.controllers.dmvd import DISSEMINATE, ground_colour
from subcdm.core.messages import Output
from subcdm.core.params import ROLE_DM


class SwarmController(Controller):
    def step(self, sense, inbox) -> Output:
        dmvd = self.dmvd
        colour = ground_colour(sense.ground, self.rng)
        # DMVD listens only while disseminating: no need to scan the inbox
        # while it explores
        diss = dmvd.step(colour, disseminated(inbox) if dmvd.state == DISSEMINATE else ())
        command = self.walk.step(sense.proximity)
        op = dmvd.opinion
        broadcast = {"o": op, "d": 1} if diss else None
        return make_output((command, broadcast, make_telemetry((op, ROLE_DM, 0, None, None))))
