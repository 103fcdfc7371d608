"""A strategy that goes wrong at one robot after a given tick, for the tests
of issue 26 (fail fast on strategy errors): by ``module:Class``,
``faulty_strategy:Faulty`` with tests/plugins on the path.

Every robot walks and reports itself a decision-making member of opinion 1;
robot ``fail_robot`` (default 3: never robot 0, the one the pre-start check
builds) goes wrong from tick ``fail_tick`` on (200), past the 40 synthetic
ticks of that check, in one of these ways (``mode``):
  raise      its step raises RuntimeError
  telemetry  it reports opinion 2 (the contract: 0 or 1)
  wheels     its wheel command is NaN
  broadcast  it broadcasts a key outside BROADCAST_FIELDS
  type       its step returns a tuple, not an Output
With $FAULTY_STAMP set, the robot writes the wall time it first went wrong there.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass

from subcdm.strategy import ROLE_DM, Output, RandomWalk, Telemetry


@dataclass(frozen=True)
class FaultyParams:
    fail_robot: int = 3
    fail_tick: int = 200
    mode: str = "raise"


class Faulty:
    Params = FaultyParams

    def __init__(self, setup):
        self.id = setup.robot_id
        self.own = setup.strategy_params or FaultyParams()
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)

    def step(self, sense, inbox):
        command = self.walk.step(sense.proximity)
        telemetry = Telemetry(1, ROLE_DM, 0, None, None)
        broadcast = {"o": 1, "d": 1}
        if self.id == self.own.fail_robot and sense.tick >= self.own.fail_tick:
            stamp = os.environ.get("FAULTY_STAMP")    # when it went wrong, for the tests
            if stamp and not os.path.exists(stamp):
                with open(stamp, "w") as fh:
                    fh.write(repr(time.time()))
            mode = self.own.mode
            if mode == "raise":
                raise RuntimeError(f"the member's vote table is empty (robot {self.id})")
            if mode == "telemetry":
                telemetry = Telemetry(2, ROLE_DM, 0, None, None)
            elif mode == "wheels":
                command = (float("nan"), 0.0)
            elif mode == "broadcast":
                broadcast = {"o": 1, "zz": 3}
            elif mode == "type":
                return (command, broadcast, telemetry)
        return Output(command, broadcast, telemetry)
