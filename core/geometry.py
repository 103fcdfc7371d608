"""Geometry the config checks and the world share (stdlib only).

``placement_capacity`` bounds how many robots subcdm.world.world.place_robots, the
random placement without overlap, surely places: the config refuses more
before anything starts, instead of a placement loop that cannot finish.
"""
from __future__ import annotations

import math

PLACEMENT_GAP = 0.01      # m, least free space between two robots at the start
# Share of the area (discs of diameter 2r + gap, over the square their centres
# may reach, widened by half a disc) up to which the rejection sampling below
# of subcdm.world.world.place_robots succeeds quickly: measured 40 seeds x arenas 0.3..4 m and 8 m (0.1 s for
# 1103 robots in 8 m); it jams near 0.5 (and above ~0.45 in arenas < 1 m).
PLACEMENT_DENSITY = 0.45


def placement_capacity(size: float, radius: float, gap: float = PLACEMENT_GAP) -> int:
    """How many robots ``place_robots`` surely places in a ``size`` arena: a
    quick geometric bound, so an impossible start fails before any loop."""
    span = size - 2 * (radius + gap)          # where centres may lie
    if span < 0:
        return 0
    cell = 2 * radius + gap
    area = (span + cell / 2) ** 2
    return max(1, int(PLACEMENT_DENSITY * area / (math.pi * cell * cell / 4)))
