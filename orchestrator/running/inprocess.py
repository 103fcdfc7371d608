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

A controller that raises, or whose outputs break the contract, ends the run
at that tick (status "failed", ``error`` naming the strategy, robot, tick
and error): the cheap parts of the contract (output and telemetry types,
telemetry values, finite wheels, broadcast keys) are checked every tick,
the rest (core/strategies.output_problem: broadcast value shapes, JSON) by
the pre-start check, by every robot process in the emulator, and here on
whichever robot's output a later stage of the tick fails on.
"""
from __future__ import annotations

import gc
import math
import time
from contextlib import contextmanager
from itertools import chain

from subcdm.agent.controllers import controller_of
from subcdm.core import protocol as P
from subcdm.core import strategies
from subcdm.core.messages import Output, Telemetry
from subcdm.core.run_plan import RunPlan
from subcdm.orchestrator.observing.run_observer import RunObserver
from subcdm.orchestrator.running.native_tick import NativeTick
from subcdm.world.rangegate import RangeGate
from subcdm.world.stepper import WorldStepper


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


_BITS = frozenset((0, 1))
_ROLES = frozenset(P.ROLES)
_FINALS = frozenset((None, 0, 1))
_S_RANGE = frozenset(range(P.S_MAX + 1))
_OUTPUT, _TELEMETRY, _INT, _DICT, _TWO = {Output}, {Telemetry}, {int}, {dict}, {2}
_NO_COLUMNS = ((), (), ())


def checked_columns(outs, keys):
    """The outputs of the robots that are up, transposed (commands,
    broadcasts, telemetries), if they all pass the cheap part of the
    contract, in C-level passes (4-8 % of a tick): Output and Telemetry
    types, opinion 0/1, a known role, 0 <= s <= S_MAX (ints), alpha and
    final in range, two finite wheel speeds, broadcasts dicts of known
    ``keys``. None (anything else, a None among them too) sends the tick to
    the full check. The engine reuses the transposition."""
    if not outs:
        return _NO_COLUMNS
    try:
        if set(map(type, outs)) != _OUTPUT:
            return None
        columns = commands, broadcasts, tels = tuple(zip(*outs))
        if set(map(type, tels)) != _TELEMETRY:
            return None
        ops, roles, ss, alphas, finals = zip(*tels)
        # (the types first: a set holds 1 and 1.0 as one value)
        if (not set(ops) <= _BITS or not set(roles) <= _ROLES or not set(finals) <= _FINALS
                or set(map(type, ss)) != _INT or not set(ss) <= _S_RANGE):
            return None
        if set(map(len, commands)) != _TWO or not math.isfinite(sum(chain.from_iterable(commands))):
            return None
        alpha = set(alphas)
        alpha.discard(None)
        if alpha and not math.isfinite(sum(alpha)):
            return None
        sent = list(filter(None, broadcasts))       # the non-empty ones
        if set(map(type, sent)) <= _DICT and set(chain.from_iterable(sent)) <= keys:
            return columns
        return None
    except (TypeError, ValueError):
        return None


class InProcessEngine:
    def __init__(self, cfg, trace_path=None, progress=None, observers=(), stop=None):
        """``progress(ticks, monitor)`` every 10 simulated s; ``observers``:
        callables (tick, poses, telemetry, monitor) after every tick;
        ``stop``: a threading.Event that ends the run (interrupted) at the
        next tick once set (the caller's signal handlers; KeyboardInterrupt
        does it too)."""
        self.cfg = cfg
        self.stop = stop
        self.plan = plan = RunPlan.of(cfg)
        self.schedule = plan.schedule
        self.stepper = WorldStepper.of_plan(plan)
        self.world = self.stepper.world
        self.ids = self.world.ids
        self.gate = RangeGate.of_plan(plan)
        self._controllers = [controller_of(plan, rid) for rid in range(cfg.robots)]
        self._stale = False         # the compiled tick has moved on from them
        self.observer = RunObserver(cfg, trace_path, observers, progress)
        self.monitor, self.trace = self.observer.monitor, self.observer.trace
        self.observers = self.observer.observers   # the same list: appending adds one
        self.tick = 0
        self.strategy = strategies.resolve(cfg.strategy)
        self._keys = frozenset(self.strategy.shapes)
        self._outs = ()             # the tick's outputs, for naming a robot that broke it
        self._down = frozenset()    # the robots down at the tick (their outputs are None)
        self.error = None
        # the compiled controllers and radio (None: every robot steps in Python)
        self.native = NativeTick.of(self)

    @property
    def controllers(self) -> list:
        """Every robot's controller, as of the last tick stepped (with the
        compiled tick their state is put back into them when read)."""
        if self._stale:
            self.native.sync()
            self._stale = False
        return self._controllers

    def step(self) -> bool:
        """Run one tick; True once the run's decision is reached. A strategy
        that raises or breaks the contract: StrategyFailure naming it, the
        robot, the tick and the error."""
        self._outs = ()
        try:
            return self._step()
        except strategies.StrategyFailure:
            raise
        except Exception as exc:
            raise self._failure(exc) from exc

    def _failure(self, exc: Exception):
        """The StrategyFailure behind ``exc``: a controller's step raising
        (the robot whose controller is ``self`` in the traceback's frames), or
        the first robot whose output of this tick breaks the contract;
        ``exc`` itself if it is neither (the engine's own bug)."""
        tick, by_obj = self.tick, {id(c): rid for rid, c in zip(self.ids, self.controllers)}
        tb = exc.__traceback__
        while tb is not None:
            rid = by_obj.get(id(tb.tb_frame.f_locals.get("self")))
            if rid is not None:
                return strategies.StrategyFailure(self.cfg.strategy, rid, tick,
                                                  strategies.exception_line(exc))
            tb = tb.tb_next
        culprit = self._contract_breach()
        return culprit if culprit is not None else exc

    def _contract_breach(self):
        """StrategyFailure for the first robot whose output of this tick breaks the contract."""
        down = self._down
        for rid, out in zip(self.ids, self._outs):
            if rid in down:
                continue
            problem = strategies.output_problem(out, self.strategy)
            if problem:
                return strategies.StrategyFailure(
                    self.cfg.strategy, rid, self.tick,
                    f"its output breaks the contract: {problem}")
        return None

    def _step(self) -> bool:
        if self.native is not None:
            return self._native_step()
        tick = self.tick
        poses, senses, down = self.stepper.begin(tick)
        respawns = self.plan.respawn_at.get(tick)
        if respawns:    # a crashed robot comes back with a fresh controller (its own stream)
            for rid, life in respawns:
                self.controllers[rid] = controller_of(self.plan, rid, life=life)
        get = self.gate.deliver(tick).get
        self._down = down
        if down:
            outs = [None if rid in down else ctrl.step(sense, get(rid, ()))
                    for rid, ctrl, sense in zip(self.ids, self.controllers, senses)]
            self._outs = outs
            # a None from a robot that is up breaks the contract like any other
            self._check([o for rid, o in zip(self.ids, outs) if rid not in down])
            wheels = [o and o[0] for o in outs]
            tx = {rid: o[1] for rid, o in zip(self.ids, outs) if o and o[1] is not None}
            reported = [o and o[2] for o in outs]
        else:
            # the common case as one comprehension and the check's C-level
            # transposition of the outputs: the loop's own overhead is a
            # visible share of a tick with 100 robots
            outs = [ctrl.step(sense, get(rid, ()))
                    for rid, ctrl, sense in zip(self.ids, self.controllers, senses)]
            self._outs = outs
            wheels, broadcasts, reported = map(list, self._check(outs))
            tx = {rid: b for rid, b in zip(self.ids, broadcasts) if b is not None}
        # the world's neighbour pairs of this tick spare the gate its own search
        self.gate.send(tick, poses, tx, down, self.stepper.neighbours(),
                       self.world.neighbour_range)
        telemetry = self.stepper.finish(wheels, reported)
        self.tick += 1
        return self.observer.observe(tick, poses, telemetry)

    def _native_step(self) -> bool:
        """``_step`` with the compiled controllers and radio: the same calls
        on the world in the same order, the same trace."""
        tick = self.tick
        poses, down = self.stepper.begin_arrays(tick)
        respawns = self.plan.respawn_at.get(tick)
        if respawns:
            for rid, life in respawns:
                self._controllers[rid] = controller_of(self.plan, rid, life=life)
                self.native.load(rid, self._controllers[rid])
        self._down = down
        self._stale = True
        wheels, reported = self.native.step(tick, down)
        telemetry = self.stepper.finish(wheels, reported)
        self.tick += 1
        return self.observer.observe(tick, poses, telemetry)

    def _check(self, up):
        """The transposed outputs ``up`` of the robots that are up; a
        StrategyFailure for the first robot that broke the contract."""
        columns = checked_columns(up, self._keys)
        if columns is None:
            culprit = self._contract_breach()
            if culprit is not None:
                raise culprit
            columns = tuple(zip(*up)) if up else _NO_COLUMNS
        return columns

    def run(self) -> dict:
        """The run's result; a strategy error ends it "failed" with ``error``."""
        cfg = self.cfg
        start = time.perf_counter()
        status, extra = "complete", None
        try:
            with quiet_gc(gc_threshold(cfg.robots)):
                stop = self.stop
                while self.tick < cfg.max_ticks:
                    if stop is not None and stop.is_set():
                        raise KeyboardInterrupt
                    if self.step():
                        break
        except KeyboardInterrupt:
            status = "interrupted"
        except strategies.StrategyFailure as exc:
            status, self.error = "failed", str(exc)
            self.observer.monitor.events.append((exc.tick, str(exc)))
            extra = {"error": self.error}
        return self.observer.result(engine="in-process", wall_time_s=time.perf_counter() - start,
                                    status=status, extra=extra)
