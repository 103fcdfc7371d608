"""In-process engine: N controllers, the world and the range gate in one process.

It runs the same tick as the emulator, with the same shared pieces called
directly instead of behind Zenoh (world/stepper.py, world/rangegate.RangeGate,
orchestrator/observing/run_observer.py). Tick t:
  1. the world applies the fault schedule and senses every robot at its pose
     of tick t (noise drawn here);
  2. each robot's inbox(t) is what the range gate delivers of tick t-1's
     broadcasts, routed with the poses of tick t-1;
  3. each robot that is up steps its controller -> wheels(t), broadcast(t),
     telemetry(t); the gate takes the broadcasts of tick t;
  4. the world applies the wheels and advances physics to tick t+1;
  5. the run observer takes the tick (trace, detectors, observers).
"""
from __future__ import annotations

import gc
import time
from contextlib import contextmanager

from agent.controllers import controller_of
from core.run_plan import RunPlan
from orchestrator.observing.run_observer import RunObserver
from world.rangegate import RangeGate
from world.stepper import WorldStepper


def gc_threshold(robots: int) -> int:
    """quiet_gc's generation-0 threshold for a swarm: above the containers one
    tick keeps alive at once (~10 per robot: senses, inboxes, broadcasts,
    outputs), else the collector runs, and scans them all, about every tick
    (1000 robots at 10000: 1.1 collections a tick, 13 % of the CPU time; at
    100 per robot: 0.2 %)."""
    return max(10000, 100 * robots)


@contextmanager
def quiet_gc(threshold: int = 10000):
    """Run the body with rare cyclic garbage collection.

    A tick allocates thousands of short-lived containers (senses, inboxes,
    broadcasts, outputs), freed by reference counting, yet each allocation
    counts towards CPython's generation-0 threshold (700): the collector ran
    ~9 times per tick and cost ~10 % of a 100-robot run. Here the objects
    that live through the run (world, controllers) are frozen out of the
    collector's scans and generation 0 is collected every ``threshold``
    allocations; both are restored afterwards. Collection never changes what
    the run computes, only when unreachable cycles are freed.
    """
    old = gc.get_threshold()
    gc.freeze()
    gc.set_threshold(threshold, old[1], old[2])
    try:
        yield
    finally:
        gc.set_threshold(*old)
        gc.unfreeze()


class InProcessEngine:
    def __init__(self, cfg, trace_path=None, progress=None, observers=()):
        """``progress(ticks, monitor)`` every 10 simulated s; ``observers``:
        callables (tick, poses, telemetry, monitor) after every tick."""
        self.cfg = cfg
        self.plan = plan = RunPlan.of(cfg)
        self.schedule = plan.schedule
        self.stepper = WorldStepper.of_plan(plan)
        self.world = self.stepper.world
        self.ids = self.world.ids
        self.gate = RangeGate.of_plan(plan)
        self.controllers = [controller_of(plan, rid) for rid in range(cfg.robots)]
        self.observer = RunObserver(cfg, trace_path, observers, progress)
        self.monitor, self.trace = self.observer.monitor, self.observer.trace
        self.observers = self.observer.observers   # the same list: appending adds one
        self.tick = 0

    def step(self) -> bool:
        """Run one tick; True once the run's decision is reached."""
        tick = self.tick
        poses, senses, down = self.stepper.begin(tick)
        respawns = self.plan.respawn_at.get(tick)
        if respawns:    # a crashed robot comes back with a fresh controller (its own stream)
            for rid, life in respawns:
                self.controllers[rid] = controller_of(self.plan, rid, life=life)
        get = self.gate.deliver(tick).get
        if down:
            outs = [None if rid in down else ctrl.step(sense, get(rid, ()))
                    for rid, ctrl, sense in zip(self.ids, self.controllers, senses)]
            wheels = [o and o[0] for o in outs]
            tx = {rid: o[1] for rid, o in zip(self.ids, outs) if o and o[1] is not None}
            reported = [o and o[2] for o in outs]
        else:
            # the common case as one comprehension and one C-level transposition
            # of the outputs: the loop's own overhead is a visible share of a
            # tick with 100 robots
            outs = [ctrl.step(sense, get(rid, ()))
                    for rid, ctrl, sense in zip(self.ids, self.controllers, senses)]
            wheels, broadcasts, reported = (list(c) for c in zip(*outs)) if outs else ([], [], [])
            tx = {rid: b for rid, b in zip(self.ids, broadcasts) if b is not None}
        # the world's neighbour pairs of this tick spare the gate its own search
        self.gate.send(tick, poses, tx, down, self.stepper.neighbours(),
                       self.world.neighbour_range)
        telemetry = self.stepper.finish(wheels, reported)
        self.tick += 1
        return self.observer.observe(tick, poses, telemetry)

    def run(self) -> dict:
        cfg = self.cfg
        start = time.perf_counter()
        status = "complete"
        try:
            with quiet_gc(gc_threshold(cfg.robots)):
                while self.tick < cfg.max_ticks:
                    if self.step():
                        break
        except KeyboardInterrupt:
            status = "interrupted"
        return self.observer.result(engine="in-process", wall_time_s=time.perf_counter() - start,
                                    status=status)
