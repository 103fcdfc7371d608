"""A tiny subset strategy with its own parameter, for the tests of issue 28
(sweeps and reports of a plugin's parameter points): by ``module:Class``,
``quorum_strategy:Quorum`` with tests/plugins on the path.

Robots 0 .. k-1 form S_DM and run DMVD; the others walk idle. ``k`` changes
who decides, so each value of ``[strategy."quorum_strategy:Quorum"] k`` is a
different run (a different trace).
"""
from __future__ import annotations

from dataclasses import dataclass

from subcdm.strategy import (DISSEMINATE, ROLE_DM, ROLE_IDLE, Dmvd, Output, RandomWalk,
                             Telemetry, disseminated, ground_colour)


@dataclass(frozen=True)
class QuorumParams:
    k: int = 4            # robots 0 .. k-1 are the decision-making subset


class Quorum:
    Params = QuorumParams

    def __init__(self, setup):
        p, own = setup.params, setup.strategy_params or QuorumParams()
        self.rng = setup.rng
        self.member = setup.robot_id < own.k
        self.walk = RandomWalk(p.walk, setup.rng, p.tick_rate)
        self.dmvd = Dmvd(p.dmvd, setup.rng, p.tick_rate, setup.opinion)

    def step(self, sense, inbox):
        broadcast = None
        if self.member:
            heard = disseminated(inbox) if self.dmvd.state == DISSEMINATE else ()
            if self.dmvd.step(ground_colour(sense.ground, self.rng), heard):
                broadcast = {"o": self.dmvd.opinion, "d": 1}
        role = ROLE_DM if self.member else ROLE_IDLE
        return Output(self.walk.step(sense.proximity), broadcast,
                      Telemetry(self.dmvd.opinion, role, 0, None, None))
