"""Parameters of a run's parts and the foot-bot's sensor layout (stdlib only).

Controller sections shared by every strategy (walk, dmvd; a strategy's own
section is its class's Params: core/strategies.py) and world sections (arena,
body, comm, noise); the run's whole schema is subcdm.core.config.Config.

Each field declares what it may be beside its default (``probability(0.0)``,
``integer(30, high=S_MAX)``: core/constraints.py); the config checks a value
set for it against that.

Times are in seconds, as in the paper; controllers convert them to ticks with
``tick_rate``. Defaults are the paper's values; ``REFERENCE_CODE`` holds the
values of the authors' ARGoS controllers for the shared sections (a
strategy's own are its class's ``PROFILES``; docs/configuration.md: what the
``reference-code`` profile changes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

# what each field may be, declared on the field (core/constraints.py)
from subcdm.core.constraints import (count, flag, integer, non_negative, one_of, positive,
                                     probability, sections)

TICK_RATE = 10  # ticks per second, paper and ARGoS experiment files

# The largest s any strategy may hold: s travels in telemetry and the wire's
# "s" key (core/protocol.py checks both against it), and the trace stores it as
# int16 (orchestrator/observing/trace.py); the config bounds every s_max by it.
S_MAX = 32767

# Foot-bot hardware as ARGoS models it: 24 proximity sensors every 15 deg,
# starting at 7.5 deg; 4 motor-ground sensors near the centre (body frame, m).
PROXIMITY_COUNT = 24
PROXIMITY_ANGLES = tuple(math.radians(7.5 + 15.0 * k) for k in range(PROXIMITY_COUNT))
GROUND_OFFSETS = ((0.063, 0.0116), (-0.063, 0.0116), (-0.063, -0.0116), (0.063, -0.0116))

# Roles a robot reports in its telemetry.
ROLE_IDLE, ROLE_DM, ROLE_RELAY, ROLE_LEADER, ROLE_DOWN = 0, 1, 2, 3, 4
ROLE_NAMES = ("idle", "decision-making", "relay", "leader", "down")
DM_ROLES = (ROLE_DM, ROLE_LEADER)


@dataclass(frozen=True)
class WalkParams:
    max_speed: float = non_negative(0.32)  # m/s, wheel speed the walk commands
    straight_mean_s: float = non_negative(40.0)  # go straight for Exp(mean)
    rotate_max_s: float = non_negative(4.5)  # rotate in place for U(0, max)
    hard_turn_deg: float = non_negative(90.0)  # ARGoS wheel-control thresholds
    soft_turn_deg: float = non_negative(70.0)
    no_turn_deg: float = non_negative(10.0)
    avoid_angle_deg: float = non_negative(5.0)  # obstacle-free cone of the proximity sum
    avoid_length: float = non_negative(0.1)  # ... and its length below which we go on


@dataclass(frozen=True)
class DmvdParams:
    explore_mean_s: float = non_negative(10.0)  # sigma
    dissemination_g_s: float = non_negative(10.0)  # g
    # "random-neighbour": adopt the opinion of one neighbour heard while
    # disseminating (paper). "two-neighbours": keep the last two distinct
    # neighbours and pick among them and self (reference code).
    voter_rule: str = one_of("random-neighbour", ("random-neighbour", "two-neighbours"))
    quality_floor: bool = flag(False)  # reference code floors both counts at 1
    # the decision rule at the end of a dissemination bout: "dmvd" (a voter
    # model, voter_rule above: the paper) or "dmmd" (direct modulation of
    # majority-based decisions, Valentini et al.: the majority opinion of the
    # neighbours heard while disseminating and its own, a tie by a coin flip)
    method: str = one_of("dmvd", ("dmvd", "dmmd"))


@dataclass(frozen=True, init=False)
class ControllerParams:
    """What every robot's controller gets as ``setup.params``: the tick rate,
    the shared building blocks' sections (walk, dmvd) and ``sections``, the
    strategies' own config sections (a strategy class that declares
    ``CONFIG_SECTION``, core/strategies.py: the built-ins' ``[leader]`` and
    ``[distributed]``), each its Params instance. A section reads as an
    attribute too (``params.leader``) and may be given as a keyword."""
    tick_rate: int = integer(TICK_RATE)
    walk: WalkParams = field(default_factory=WalkParams)
    dmvd: DmvdParams = field(default_factory=DmvdParams)
    # the strategies' own sections, each checked by its Params' declared constraints
    sections: dict = sections()

    def __init__(self, tick_rate: int = TICK_RATE, walk: WalkParams = None,
                 dmvd: DmvdParams = None, sections: dict = None, **own):
        from subcdm.core.sections import section_defaults, section_params
        merged = section_defaults()
        for name, value in {**(sections or {}), **own}.items():
            cls = section_params(name)     # a ValueError naming an unknown section
            if type(value) is not cls:
                raise TypeError(f"ControllerParams {name}= must be a {cls.__name__}, "
                                f"got {type(value).__name__}")
            merged[name] = value
        put = object.__setattr__
        put(self, "tick_rate", tick_rate)
        put(self, "walk", WalkParams() if walk is None else walk)
        put(self, "dmvd", DmvdParams() if dmvd is None else dmvd)
        put(self, "sections", merged)

    def __getattr__(self, name):
        # only for names that are not fields: a strategy's section
        sections = self.__dict__.get("sections")
        if sections is not None and name in sections:
            return sections[name]
        raise AttributeError(f"ControllerParams has no section {name!r}")

    def __reduce__(self):   # pickling (worker pools) goes through __init__
        return (ControllerParams, (self.tick_rate, self.walk, self.dmvd, self.sections))


# Overrides (section -> key -> value) that turn the paper's defaults into the
# values read from the authors' ARGoS code.
REFERENCE_CODE = {
    "dmvd": {"voter_rule": "two-neighbours", "quality_floor": True},
}


def _section(cls, data: dict):
    return cls(**data) if data else cls()


def controller_params_from_dict(d: dict) -> ControllerParams:
    """Rebuild ControllerParams from its ``subcdm.core.config.to_dict`` form
    (every key beside tick_rate, walk and dmvd is a strategy's section)."""
    from subcdm.core.sections import section_params
    own = {k: _section(section_params(k), v) for k, v in d.items()
           if k not in ("tick_rate", "walk", "dmvd", "sections")}
    return ControllerParams(tick_rate=d.get("tick_rate", TICK_RATE),
                            walk=_section(WalkParams, d.get("walk")),
                            dmvd=_section(DmvdParams, d.get("dmvd")), sections=own)


@dataclass(frozen=True)
class ArenaParams:
    size: float = positive(8.0)  # m, square arena with walls
    tile: float = positive(0.2)  # m, floor tile edge


@dataclass(frozen=True)
class BodyParams:
    diameter: float = positive(0.17)  # m, foot-bot
    mass: float = positive(1.6)  # kg
    proximity_range: float = non_negative(0.1)  # m, from the body's rim
    wheel_base: float = positive(0.14)  # m, foot-bot inter-wheel distance
    # m/s, the motors' cap (physics clamps commands to it)
    max_wheel_speed: float = non_negative(0.32)


@dataclass(frozen=True)
class CommParams:
    range: float = non_negative(1.0)  # m, range-and-bearing radio; inclusive boundary
    drop: float = probability(0.0)  # probability that one delivery is lost
    period: int = integer(1)   # only broadcasts sent at ticks t % period == 0 go out


@dataclass(frozen=True)
class NoiseParams:
    ground: float = probability(0.0)  # probability that a robot's ground reading is inverted
