"""Random walk with proximity-based obstacle avoidance (ARGoS foot-bot style)."""
from __future__ import annotations

import math
from itertools import compress

from subcdm.core.messages import NOTHING_NEAR
from subcdm.core.params import PROXIMITY_ANGLES, WalkParams

_COS = tuple(math.cos(a) for a in PROXIMITY_ANGLES)
_SIN = tuple(math.sin(a) for a in PROXIMITY_ANGLES)

STRAIGHT, ROTATE = 0, 1
NO_TURN, SOFT_TURN, HARD_TURN = 0, 1, 2


def exp_ticks(rng, mean_ticks: float) -> int:
    """An Exp(mean) duration in whole ticks, at least one."""
    if mean_ticks <= 0:
        return 1
    return max(1, int(round(rng.expovariate(1.0 / mean_ticks))))


class RandomWalk:
    __slots__ = ("p", "rng", "tick_rate", "state", "remaining", "turn", "direction",
                 "_hard", "_soft", "_none", "_cone", "_v", "_ahead")

    def __init__(self, p: WalkParams, rng, tick_rate: int):
        self.p, self.rng, self.tick_rate = p, rng, tick_rate
        self._hard = math.radians(p.hard_turn_deg)
        self._soft = math.radians(p.soft_turn_deg)
        self._none = math.radians(p.no_turn_deg)
        self._cone = math.radians(p.avoid_angle_deg)
        self._v = p.max_speed
        self._ahead = (p.max_speed, p.max_speed)   # the common answer, one shared tuple
        self.turn = NO_TURN
        self.direction = 1
        self.state = STRAIGHT
        self.remaining = exp_ticks(rng, p.straight_mean_s * tick_rate)

    def step(self, proximity) -> tuple:
        v = self._v
        self.remaining -= 1
        if self.state == ROTATE:
            if self.remaining <= 0:
                self._go_straight()
            return (-v * self.direction, v * self.direction)
        if self.remaining <= 0:
            rot = int(self.rng.uniform(0.0, self.p.rotate_max_s * self.tick_rate))
            self.direction = 1 if self.rng.random() < 0.5 else -1
            if rot > 0:
                self.state, self.remaining = ROTATE, rot
            else:
                self._go_straight()
        if proximity is NOTHING_NEAR or not any(proximity):
            self.turn = NO_TURN
            return self._ahead
        # Sum over the rays that see something only (compress skips zero
        # readings in C): adding r * c = +-0.0 never changes a sum that starts
        # at +0.0, so the result is bit-identical to summing all 24 rays.
        sx = sy = 0.0
        for r, c, s in compress(zip(proximity, _COS, _SIN), proximity):
            sx += r * c
            sy += r * s
        angle = math.atan2(sy, sx)
        if abs(angle) <= self._cone and math.hypot(sx, sy) < self.p.avoid_length:
            self.turn = NO_TURN
            return (v, v)
        return self.wheels_towards(math.atan2(-sy, -sx))

    def _go_straight(self):
        self.state = STRAIGHT
        self.remaining = exp_ticks(self.rng, self.p.straight_mean_s * self.tick_rate)

    def wheels_towards(self, angle: float) -> tuple:
        """ARGoS's turning state machine: hard, soft or no turn towards ``angle``."""
        a = abs(angle)
        if self.turn == HARD_TURN and a <= self._soft:
            self.turn = SOFT_TURN
        elif self.turn == SOFT_TURN:
            if a > self._hard:
                self.turn = HARD_TURN
            elif a <= self._none:
                self.turn = NO_TURN
        elif self.turn == NO_TURN:
            if a > self._hard:
                self.turn = HARD_TURN
            elif a > self._none:
                self.turn = SOFT_TURN
        v = self.p.max_speed
        if self.turn == NO_TURN:
            slow = fast = v
        elif self.turn == SOFT_TURN:
            factor = (self._hard - a) / self._hard
            slow, fast = v * factor, v * (2.0 - factor)
            fast = min(fast, v)
        else:
            slow, fast = -v, v
        # positive angles are to the left: the left wheel runs slow
        return (slow, fast) if angle > 0 else (fast, slow)
