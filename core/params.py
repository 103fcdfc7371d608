"""Parameters of a run's parts and the foot-bot's sensor layout (stdlib only).

Controller sections (walk, dmvd, leader, distributed) and world sections
(arena, body, comm, noise); the run's whole schema is subcdm.core.config.Config.

Each field declares what it may be beside its default (``probability(0.0)``,
``integer(30, high=S_MAX)``: core/constraints.py); the config checks a value
set for it against that.

Times are in seconds, as in the paper; controllers convert them to ticks with
``tick_rate``. Defaults are the paper's values; ``REFERENCE_CODE`` holds the
values of the authors' ARGoS controllers (docs/configuration.md: what the
``reference-code`` profile changes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

# what each field may be, declared on the field (core/constraints.py)
from subcdm.core.constraints import (count, flag, integer, non_negative, one_of, positive,
                                     probability)

TICK_RATE = 10  # ticks per second, paper and ARGoS experiment files

# The largest s any strategy may hold: s travels in telemetry and the wire's
# "s" key (core/protocol.py checks both against it), and the trace stores it as
# int16 (orchestrator/observing/trace.py); the config bounds every s_max by it.
S_MAX = 32767

# swarm: the whole swarm runs DMVD; leader, distributed: SubCDM's two strategies
STRATEGIES = ("swarm", "leader", "distributed")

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


@dataclass(frozen=True)
class LeaderParams:
    role_mean_s: float = non_negative(20.0)  # tau_role
    hop_timeout_s: float = non_negative(5.0)  # route cleared after this long unsupported
    # the leader's own hop count: 0 in the paper, 1 in the authors' code; its
    # direct neighbours are at hop 1 either way (the code stores hop 1 in the
    # leader and in them), so S_DM = {h <= s} is the same set
    leader_hop: int = count(0)
    # authors' code: the leader takes opinions into its evaluation only while
    # it disseminates itself (the paper: from disseminating neighbours)
    collect_while_disseminating: bool = flag(False)
    max_hops: int = integer(30)
    n_op: int = integer(10)
    r_op: float = probability(0.8)
    tau_op_s: float = non_negative(10.0)
    k: int = integer(2)
    s_time_limit_s: float = non_negative(150.0)
    max_opinions: int = integer(20)  # distinct opinions the leader keeps
    s_max: int = integer(30, high=S_MAX)
    fixed_s: int = count(0)          # > 0: hold s at this value (no evaluation steps)
    # Leader election (after Vasudevan, Kurose and Towsley 2004; value = id):
    # "off": a random initial leader and no election (the paper's baseline);
    # "fixed": the same initial leader, and an election in a component that
    # lost it (the robustness scenarios); "start": no leader at first, elected.
    election: str = one_of("off", ("off", "fixed", "start"))
    # no heartbeat of the leader for this long -> election
    election_timeout_s: float = non_negative(20.0)
    election_settle_s: float = non_negative(5.0)  # a candidate unopposed this long leads


@dataclass(frozen=True)
class DistributedParams:
    role_mean_s: float = non_negative(20.0)  # tau_role
    p_step: float = probability(0.1)  # p_i = p_step * s_i
    relay_slots: int = integer(3)
    relay_max_age_s: float = non_negative(5.0)  # entries older than this are dropped
    gamma: float = probability(0.01)
    alpha_step: float = probability(0.05)
    # "per-tick" (the default, as the authors' code does): alpha_i moves once
    # per tick per disseminating member heard (a bout reaches a neighbour as
    # ~20 identical ticks); "per-observation" (this project's first reading of
    # the text): once per opinion observed, i.e. per neighbour's bout heard.
    # The text is ambiguous; the code made the paper's figures, and the
    # verdicts over all claims favour it (docs/fidelity.md, "The default
    # reading of alpha").
    alpha_update: str = one_of("per-tick", ("per-observation", "per-tick"))
    alpha_hold_s: float = non_negative(50.0)  # code: s_i rises after 500 ticks below; 0: at once
    s_max: int = integer(10, high=S_MAX)
    virtual_opinion: bool = flag(False)  # code: non-members compare with a virtual opinion
    fixed_s: int = count(0)          # > 0: every s_i held at this value


@dataclass(frozen=True)
class ControllerParams:
    tick_rate: int = integer(TICK_RATE)
    walk: WalkParams = field(default_factory=WalkParams)
    dmvd: DmvdParams = field(default_factory=DmvdParams)
    leader: LeaderParams = field(default_factory=LeaderParams)
    distributed: DistributedParams = field(default_factory=DistributedParams)


# Overrides (section -> key -> value) that turn the paper's defaults into the
# values read from the authors' ARGoS code.
REFERENCE_CODE = {
    "dmvd": {"voter_rule": "two-neighbours", "quality_floor": True},
    "leader": {"role_mean_s": 5.0, "leader_hop": 1, "r_op": 0.75, "n_op": 11,
               "collect_while_disseminating": True},
    "distributed": {"role_mean_s": 10.0, "relay_slots": 5, "alpha_update": "per-tick",
                    "alpha_hold_s": 50.0, "virtual_opinion": True, "s_max": 10},
}


def _section(cls, data: dict):
    return cls(**data) if data else cls()


def controller_params_from_dict(d: dict) -> ControllerParams:
    """Rebuild ControllerParams from its ``dataclasses.asdict`` form (a robot
    process receives it over Zenoh as JSON)."""
    return ControllerParams(
        tick_rate=d.get("tick_rate", TICK_RATE),
        walk=_section(WalkParams, d.get("walk")),
        dmvd=_section(DmvdParams, d.get("dmvd")),
        leader=_section(LeaderParams, d.get("leader")),
        distributed=_section(DistributedParams, d.get("distributed")),
    )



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
