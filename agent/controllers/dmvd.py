"""DMVD: direct modulation of voter-based decisions (Valentini et al. 2014),
or with ``method = "dmmd"`` its majority-rule sibling DMMD (the same bouts;
the vote takes the majority of the neighbours heard and its own opinion).

The opinion-dynamics part only; motion and radio belong to the controller that
owns it. Opinion 0 is black, 1 is white.
"""
from __future__ import annotations

from subcdm.agent.controllers.walk import exp_ticks
from subcdm.core.params import DmvdParams

EXPLORE, DISSEMINATE = 0, 1


def ground_colour(ground, rng) -> int:
    """Foot-bot reading: black if more than 2 of 4 sensors see black, white if
    fewer than 2, a coin flip on a tie (reference code)."""
    black = 0
    for g in ground:
        if g < 0.5:
            black += 1
    if black > 2:
        return 0
    if black < 2:
        return 1
    return 0 if rng.random() < 0.5 else 1


class Dmvd:
    __slots__ = ("p", "rng", "tick_rate", "opinion", "state", "remaining",
                 "t_o", "t_e", "quality", "heard", "last_two", "_two", "_majority", "bouts")

    def __init__(self, p: DmvdParams, rng, tick_rate: int, opinion: int):
        self.p, self.rng, self.tick_rate = p, rng, tick_rate
        self._majority = p.method == "dmmd"
        # DMMD counts every neighbour heard (their latest opinions), whatever the voter rule
        self._two = p.voter_rule == "two-neighbours" and not self._majority
        self.opinion = opinion
        self.quality = 0.0
        self.heard = {}
        self.last_two = []
        self.bouts = 0          # dissemination bouts begun (a listener tells bouts apart)
        self.start()

    def start(self):
        """(Re)enter exploration, e.g. on joining the decision-making subset."""
        self.state = EXPLORE
        self.remaining = exp_ticks(self.rng, self.p.explore_mean_s * self.tick_rate)
        self.t_o = self.t_e = 0

    @property
    def disseminating(self) -> bool:
        return self.state == DISSEMINATE

    def step(self, colour: int, neighbours) -> bool:
        """One tick. ``neighbours``: (id, opinion) of disseminating robots heard
        this tick. Returns whether the robot disseminates (broadcasts) now."""
        self.remaining -= 1
        if self.state == EXPLORE:
            self.t_e += 1
            if colour == self.opinion:
                self.t_o += 1
            if self.remaining <= 0:
                t_o, t_e = self.t_o, self.t_e
                if self.p.quality_floor:
                    t_o, t_e = max(1, t_o), max(1, t_e)
                self.quality = t_o / t_e
                self.state = DISSEMINATE
                self.bouts += 1
                self.remaining = exp_ticks(
                    self.rng, self.quality * self.p.dissemination_g_s * self.tick_rate)
                self.heard = {}
                self.last_two = []
                return True
            return False
        if self._two:
            # the last two distinct neighbours heard, the latest last
            for rid, op in neighbours:
                pairs = [x for x in self.last_two if x[0] != rid]
                pairs.append((rid, op))
                self.last_two = pairs[-2:]
        else:
            heard = self.heard       # every neighbour heard: its latest opinion
            for rid, op in neighbours:
                heard[rid] = op
        if self.remaining <= 0:
            self.vote()
            self.start()
            return False
        return True

    def vote(self):
        """Voter model (DMVD) or majority rule (DMMD) at the end of dissemination."""
        if self._majority:
            white = sum(self.heard.values()) + self.opinion
            black = len(self.heard) + 1 - white
            if white != black:
                self.opinion = 1 if white > black else 0
            else:                # a tie: a coin flip (only then a draw)
                self.opinion = 0 if self.rng.random() < 0.5 else 1
        elif self._two:
            if len(self.last_two) == 2:
                choice = self.rng.randrange(3)
                if choice < 2:
                    self.opinion = self.last_two[choice][1]
            elif len(self.last_two) == 1 and self.last_two[0][1] != self.opinion:
                if self.rng.random() < 0.5:
                    self.opinion = self.last_two[0][1]
        elif self.heard:
            ids = sorted(self.heard)
            self.opinion = self.heard[ids[self.rng.randrange(len(ids))]]
