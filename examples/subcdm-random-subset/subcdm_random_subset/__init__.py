"""A fixed-probability random subset: a baseline strategy for SubCDM, as a plugin.

Each robot joins the decision-making subset S_DM once, at the start, with
probability ``p_member`` (drawn from its own seeded stream), so the subset
holds about p_member x N robots whatever the task's difficulty; members run
DMVD among themselves, the others walk and stay idle (no radio). Installed,
it is the strategy ``random-subset`` (entry points ``subcdm.strategies``);
without installing, ``subcdm_random_subset:RandomSubset``.
"""
from __future__ import annotations

from dataclasses import dataclass

from subcdm.strategy import (DISSEMINATE, ROLE_DM, ROLE_IDLE, Dmvd, Output, RandomWalk,
                             Telemetry, disseminated, ground_colour)

__all__ = ["RandomSubset", "RandomSubsetParams"]


@dataclass(frozen=True)
class RandomSubsetParams:
    """The ``[strategy.random-subset]`` section."""
    p_member: float = 0.3        # probability that a robot is a decision-making member

    def __post_init__(self):
        if not 0.0 <= self.p_member <= 1.0:
            raise ValueError(f"p_member must be in [0, 1], got {self.p_member}")


class RandomSubset:
    Params = RandomSubsetParams

    def __init__(self, setup):
        p = setup.params
        self.id = setup.robot_id
        self.rng = rng = setup.rng
        own = setup.strategy_params or RandomSubsetParams()
        self.member = rng.random() < own.p_member
        self.walk = RandomWalk(p.walk, rng, p.tick_rate)
        self.dmvd = Dmvd(p.dmvd, rng, p.tick_rate, setup.opinion)
        self.role = ROLE_DM if self.member else ROLE_IDLE

    @property
    def opinion(self) -> int:
        return self.dmvd.opinion

    def step(self, sense, inbox) -> Output:
        dmvd = self.dmvd
        broadcast = None
        if self.member:
            colour = ground_colour(sense.ground, self.rng)
            heard = disseminated(inbox) if dmvd.state == DISSEMINATE else ()
            if dmvd.step(colour, heard):
                broadcast = {"o": dmvd.opinion, "d": 1}
        command = self.walk.step(sense.proximity)
        return Output(command, broadcast, Telemetry(dmvd.opinion, self.role, 0, None, None))
