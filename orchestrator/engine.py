"""In-process engine: N controllers, the World and the range gate in one process.

Lock-step semantics of tick t (the emulator does the same across processes):
  1. the world senses every robot at its pose of tick t (noise drawn here);
  2. each robot's inbox(t) is what the range gate routes from the broadcasts
     of tick t-1 with the poses of tick t-1;
  3. each live robot steps its controller -> wheels(t), broadcast(t), telemetry(t);
  4. the world applies the wheels and advances physics to tick t+1.
"""
from __future__ import annotations

import gc
import time
from contextlib import contextmanager

import numpy as np

from agent.controllers import make_controller
from agent.messages import Output, Telemetry
from agent.params import ROLE_DOWN
from agent.plan import initial_leader, initial_opinions
from agent.seeding import derive_seed
from orchestrator.faults import fault_schedule, is_down
from orchestrator.monitor import RunMonitor
from orchestrator.results import build_result
from orchestrator.trace import TraceRecorder
from world.engine import World
from world.rangegate import route_with_pairs


_NOBODY = frozenset()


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


def leader_of(cfg):
    """The initial leader, or None (not leader-based, or elected from the start)."""
    if cfg.strategy != "leader" or cfg.controller.leader.election == "start":
        return None
    return cfg.leader_id if cfg.leader_id is not None else initial_leader(cfg.seed, cfg.robots)


def make_controllers(cfg) -> list:
    ops = initial_opinions(cfg.seed, cfg.robots)
    leader = leader_of(cfg)
    return [make_controller(cfg.strategy, rid, cfg.controller, cfg.seed, ops[rid], leader)
            for rid in range(cfg.robots)]


class InProcessEngine:
    def __init__(self, cfg, trace_path=None, progress=None, observers=()):
        self.cfg = cfg
        self.world = World(cfg, cfg.seed)
        self.controllers = make_controllers(cfg)
        self.ids = self.world.ids
        self.radio_rng = np.random.default_rng(derive_seed(cfg.seed, "radio"))
        self.monitor = RunMonitor(cfg)
        self.trace = TraceRecorder(trace_path)
        self.progress = progress
        self.observers = list(observers)   # called (tick, poses, telemetry, monitor)
        self.down = set()
        self.schedule = fault_schedule(cfg, leader_of(cfg))
        self._faulty = sorted(self.schedule["down"])
        self._respawn = {back: [] for _, _, back in self.schedule["crashes"] if back is not None}
        for rid, _, back in self.schedule["crashes"]:
            if back is not None:
                self._respawn[back].append(rid)
        self.lives = {}
        self.tick = 0

    def _apply_faults(self, tick: int):
        """Who is down at ``tick`` (same schedule as the emulator's processes);
        a crashed robot that comes back gets a fresh controller."""
        down = {rid for rid in self._faulty if is_down(self.schedule["down"], rid, tick)}
        for rid in down ^ self.down:
            self.world.set_down(rid, rid in down)
        self.down = down
        ops = None
        for rid in self._respawn.get(tick, ()):
            ops = ops or initial_opinions(self.cfg.seed, self.cfg.robots)
            life = self.lives[rid] = self.lives.get(rid, 0) + 1
            self.controllers[rid] = make_controller(self.cfg.strategy, rid, self.cfg.controller,
                                                    self.cfg.seed, ops[rid], leader_of(self.cfg),
                                                    life=life)

    def step(self) -> bool:
        """Run one tick; True once the run's decision is reached."""
        cfg, tick = self.cfg, self.tick
        if self._faulty:
            self._apply_faults(tick)
        poses = self.world.poses()
        senses = self.world.sense(tick)
        if tick == 0:
            inboxes = {}
        else:
            # the World's neighbour pairs of tick t-1 spare the gate its own search
            inboxes = route_with_pairs(tick - 1, self.ids, self._prev_poses, self._prev_tx,
                                       cfg.comm, self.radio_rng, self._prev_down,
                                       self._prev_pairs, self.world.neighbour_range)
        get = inboxes.get
        if self.down:
            outs = [Output(None, None, Telemetry(ctrl.opinion, ROLE_DOWN, 0, None))
                    if rid in self.down else ctrl.step(sense, get(rid, ()))
                    for rid, ctrl, sense in zip(self.ids, self.controllers, senses)]
        else:
            # the common case as one comprehension: the loop's own overhead is
            # a visible share of a tick with 100 robots
            outs = [ctrl.step(sense, get(rid, ()))
                    for rid, ctrl, sense in zip(self.ids, self.controllers, senses)]
        # the three columns of the outputs in one C-level transposition
        wheels, broadcasts, telemetry = (list(c) for c in zip(*outs)) if outs else ([], [], [])
        tx = {rid: b for rid, b in zip(self.ids, broadcasts) if b is not None}
        pairs = self.world.neighbours()    # of this tick's poses, before they move
        self.world.step(wheels)
        self.trace.record(tick, poses, telemetry)
        done = self.monitor.observe(tick, telemetry)
        for obs in self.observers:
            obs(tick, poses, telemetry, self.monitor)
        self._prev_poses, self._prev_tx = poses, tx
        self._prev_down = frozenset(self.down) if self.down else _NOBODY
        self._prev_pairs = pairs
        self.tick += 1
        return done

    def run(self) -> dict:
        cfg = self.cfg
        start = time.perf_counter()
        status = "complete"
        try:
            with quiet_gc():
                while self.tick < cfg.max_ticks:
                    if self.step():
                        break
                    if self.progress and self.tick % (10 * cfg.tick_rate) == 0:
                        self.progress(self.tick, self.monitor, time.perf_counter() - start)
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            self.trace.close()
        wall = time.perf_counter() - start
        return build_result(cfg, self.monitor, engine="in-process", ticks=self.tick,
                            wall_time_s=wall, trace_sha256=self.trace.hexdigest(),
                            status=status)
