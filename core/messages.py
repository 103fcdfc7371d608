"""What a controller sees and emits: plain, tick-stamped, serializable values.

Payloads of broadcasts are dicts with short string keys and JSON-able values,
so the emulator can carry them unchanged; controllers only read them.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

from subcdm.core.params import PROXIMITY_COUNT

# The proximity readings of a robot that sees nothing, one shared tuple: the
# world hands it to every such robot, and a controller that finds this very
# object knows without looking at 24 readings that nothing is near.
NOTHING_NEAR = (0.0,) * PROXIMITY_COUNT


class Sense(NamedTuple):
    tick: int
    ground: tuple      # 4 readings, 0.0 black .. 1.0 white
    proximity: tuple   # 24 readings, 0.0 nothing .. 1.0 touching


class Received(NamedTuple):
    """One delivered broadcast. The range gate emits plain tuples of the same
    shape, so controllers index them: m[0] sender, m[3] payload."""
    sender: int
    range: float       # m
    bearing: float     # rad, in the receiver's frame
    payload: dict


class Telemetry(NamedTuple):
    """What every robot reports each tick (the trace hash and the wire carry
    these five fields as they are). ``s``, ``alpha`` and ``final`` are the
    strategy's own extras: what they mean is what its hooks read them as
    (core/strategies.py: ``summary``, ``RERUN_LAYERS``, ``waits_for_final``)."""
    opinion: int                 # 0 black, 1 white
    role: int                    # subcdm.core.params.ROLE_*
    s: int                       # the strategy's integer (a subset parameter), 0 if none
    alpha: Optional[float]       # the strategy's number (a confidence), or None
    final: Optional[int] = None  # a robot's own final decision (0/1), if any


class Output(NamedTuple):
    command: tuple               # (left, right) wheel speeds, m/s
    broadcast: Optional[dict]    # payload, or None for radio silence
    telemetry: Telemetry


class RobotSetup(NamedTuple):
    """What a strategy's controller is built from (core/strategies.py), in the
    in-process engine and in a robot process alike. A plugin draws random
    numbers only from ``rng``: the robot's own seeded stream."""
    robot_id: int
    opinion: int                 # initial opinion, 0 black or 1 white
    rng: object                  # random.Random: this robot's stream (core/seeding.py)
    params: object               # subcdm.core.params.ControllerParams: tick_rate, walk, dmvd, ...
    strategy_params: object      # the plugin's own Params (its [strategy.<name>]) or None
    leader_id: Optional[int]     # leader-based: the designated initial leader, else None
    robots: int                  # robots in the run
