"""A strategy one of whose robots is slow to start, for the tests of issue 26
(a signal in any phase): by ``module:Class``, ``slow_start_strategy:SlowStart``
with tests/plugins on the path.

Robot ``slow_robot`` (default 5: never robot 0, the one the pre-start check
builds in the orchestrator) takes ``hold_s`` seconds (60) to build its
controller. A robot declares itself alive only once its controller is built,
so the run stays in its start-up phase, every other robot up, for as long as
that robot is held: a test can signal the run there without racing a fast
start-up. With $SLOW_START_STAMP set, the held robot writes its pid there
when the hold begins. The other robots walk and report opinion 1.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass

from subcdm.strategy import ROLE_DM, Output, RandomWalk, Telemetry


@dataclass(frozen=True)
class SlowStartParams:
    slow_robot: int = 5
    hold_s: float = 60.0


class SlowStart:
    Params = SlowStartParams

    def __init__(self, setup):
        own = setup.strategy_params or SlowStartParams()
        if setup.robot_id == own.slow_robot:
            stamp = os.environ.get("SLOW_START_STAMP")
            if stamp:
                with open(stamp + ".part", "w") as fh:
                    fh.write(str(os.getpid()))
                os.replace(stamp + ".part", stamp)     # whole or absent
            time.sleep(own.hold_s)
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)

    def step(self, sense, inbox):
        return Output(self.walk.step(sense.proximity), {"o": 1, "d": 1},
                      Telemetry(1, ROLE_DM, 0, None, None))
