"""The world's side of one tick, shared by both engines.

The in-process engine calls it directly; the world process calls it behind
Zenoh. Tick t:
  ``begin(t)``: the fault schedule applied to the bodies (a robot down is
  frozen: kinematic, silent), then poses(t) and senses(t) of every robot
  (perception noise is drawn for all, down or not, so the noise stream never
  depends on who is down);
  ``finish(wheels, reported)``: the robots that did not report this tick
  (down, late or gone) get the down telemetry with their last known opinion;
  physics advances to t + 1.
"""
from __future__ import annotations

from operator import itemgetter

from subcdm.core.messages import Telemetry
from subcdm.core.params import ROLE_DOWN
from subcdm.world.world import World

_opinion = itemgetter(0)    # of a Telemetry


class WorldStepper:
    def __init__(self, world: World, down_schedule: dict, opinions: list):
        """``down_schedule``: robot id -> [(from_tick, to_tick)] (subcdm.core.faults);
        ``opinions``: every robot's initial opinion (its telemetry until it reports)."""
        self.world = world
        self.down_schedule = down_schedule
        # tick -> [(robot, down?)]: who goes down or comes back (the schedule's
        # intervals do not overlap), so a tick without a change costs nothing
        self._changes = {}
        for rid, ivs in down_schedule.items():
            for a, b in ivs:
                self._changes.setdefault(a, []).append((rid, True))
                self._changes.setdefault(b, []).append((rid, False))
        self.down = frozenset()
        self.last_opinion = list(opinions)

    @classmethod
    def of_plan(cls, plan) -> "WorldStepper":
        """The run's world (core/run_plan.py: its fault schedule and opinions)."""
        return cls(World.of_run(plan.cfg), plan.down, plan.opinions)

    def _apply_faults(self, tick: int) -> None:
        changes = self._changes.get(tick)
        if changes:
            down = set(self.down)
            for rid, going_down in changes:
                if going_down:
                    down.add(rid)
                else:
                    down.discard(rid)
                self.world.set_down(rid, going_down)
            self.down = frozenset(down)

    def begin(self, tick: int):
        """(poses, senses, down) at the start of ``tick``."""
        self._apply_faults(tick)
        return self.world.poses(), self.world.sense(tick), self.down

    def begin_arrays(self, tick: int):
        """``begin`` without the senses (the compiled controllers read them as
        arrays, World.sense_arrays, drawn after this): (poses, down)."""
        self._apply_faults(tick)
        return self.world.poses(), self.down

    def begin_readings(self, tick: int):
        """``begin`` with the senses as World.readings gives them (the world
        process's frame): (poses, ground, proximity rows seeing something, down)."""
        self._apply_faults(tick)
        g, near = self.world.readings(tick)
        return self.world.poses(), g, near, self.down

    def neighbours(self):
        """The neighbour pairs of this tick's poses (see World.neighbours)."""
        return self.world.neighbours()

    def finish(self, wheels: list, reported: list) -> list:
        """Step physics with ``wheels[k]`` ((left, right) or None: stand
        still) and return every robot's telemetry of the tick: ``reported[k]``
        (a Telemetry), or for None the down telemetry of robot k."""
        if None in reported:
            last = self.last_opinion
            telemetry = [Telemetry(last[k], ROLE_DOWN, 0, None) if t is None else t
                         for k, t in enumerate(reported)]
            for k, t in enumerate(reported):
                if t is not None:
                    last[k] = t[0]
        else:   # everyone reported: the opinions in one C-level pass
            telemetry = reported
            self.last_opinion = list(map(_opinion, reported))
        self.world.step(wheels)
        return telemetry
