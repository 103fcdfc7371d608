"""World-side parameters (arena, robot body, radio, perception noise)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ArenaParams:
    size: float = 8.0          # m, square arena with walls
    tile: float = 0.2          # m, floor tile edge


@dataclass(frozen=True)
class BodyParams:
    diameter: float = 0.17     # m, foot-bot
    mass: float = 1.6          # kg
    proximity_range: float = 0.1  # m, from the body's rim


@dataclass(frozen=True)
class CommParams:
    range: float = 1.0         # m, range-and-bearing radio; inclusive boundary
    drop: float = 0.0          # probability that one delivery is lost
    period: int = 1            # only broadcasts sent at ticks t % period == 0 go out


@dataclass(frozen=True)
class NoiseParams:
    ground: float = 0.0        # probability that a robot's ground reading is inverted
