"""The in-process engine's compiled tick: the built-in controllers of every
robot and the radio between them in one C call per tick (world/csrc/: swarm.c,
leader.c, distributed.c), fed by the World's readings as arrays.

It runs only where it gives the pure-Python path's trace bit for bit: the
compiled module is built (world/fast.py; SUBCDM_PURE_PYTHON=1 says no), and
the run's strategy is exactly a built-in class the bank implements (a
plugin, or a subclass of a built-in, steps in Python). Each robot's state and
random stream are taken from its Python controller (so their construction,
the initial draws included, stays the Python code's) and put back by
``sync`` (the engine calls it when ``engine.controllers`` is read after a
tick), so the controllers read are what the Python path would have left.
The other way does not hold: a change made to a Python controller between
ticks (a test poking a field, a monkeypatched ``step``) is not seen by the
compiled tick; run such code with SUBCDM_PURE_PYTHON=1.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from subcdm.agent.controllers import distributed, leader, swarm, walk
from subcdm.core import strategies
from subcdm.core.messages import Telemetry
from subcdm.core.params import ROLE_DM, ROLE_IDLE, ROLE_LEADER, ROLE_RELAY
from subcdm.world import fast

_EMPTY_I = np.zeros(0, dtype=np.int64)


def _bank_class(native, cls):
    """The compiled bank of a strategy class, or None (not a built-in it has)."""
    if cls is swarm.SwarmController:
        return native.SwarmBank
    if cls is leader.LeaderController:
        return getattr(native, "LeaderBank", None)
    if cls is distributed.DistributedController:
        # None from a build older than distributed.c's bank: the Python path
        return getattr(native, "DistributedBank", None)
    return None


def _extra_args(native, bank_cls, controllers):
    """The bank's constructor arguments after SwarmBank's nine, or None if
    this run's configuration is one the bank does not step (the Python path)."""
    if bank_cls is getattr(native, "LeaderBank", None):
        # (the bank itself refuses the values it cannot hold: NotImplementedError)
        return ROLE_IDLE, ROLE_LEADER, leader.LeaderEvaluation
    if bank_cls is native.DistributedBank:
        # its buffers hold up to DISTRIBUTED_RELAY_CAP slots a robot: a
        # larger relay table steps in Python
        if controllers[0].dp.relay_slots > native.DISTRIBUTED_RELAY_CAP:
            return None
        return (ROLE_RELAY,)
    return ()


# The C keeps durations in ticks as C longs and ids as C ints: parameters
# beyond this (which no experiment uses, but the config allows) step in Python,
# where integers do not overflow.
_C_LIMIT = 1e15


def _fits_c(cfg) -> bool:
    """Whether every number of the controllers' parameters (walk, DMVD, the
    strategies' sections), the tick rate and the radio's period is finite and
    within _C_LIMIT, and the walk's hard-turn threshold is not 0."""
    params = cfg.controller
    if params.walk.hard_turn_deg == 0:
        # the walk divides by it (walk.py wheels_towards): Python's ZeroDivisionError
        # fails the run naming the robot, where C would carry an infinity on
        return False
    sections = [params.walk, params.dmvd, *params.sections.values()]
    values = [params.tick_rate, cfg.comm.period]
    for section in sections:
        values += [getattr(section, f.name) for f in dataclasses.fields(section)]
    return all(math.isfinite(v) and abs(v) <= _C_LIMIT for v in values
               if isinstance(v, (int, float)) and not isinstance(v, bool))


class NativeTick:
    """One run's compiled controllers and radio."""

    def __init__(self, bank, engine):
        self.bank = bank
        self.engine = engine
        self.world = engine.world
        self.n = len(engine._controllers)
        self.rng = engine.gate.rng
        self._down = np.zeros(self.n, dtype=np.uint8)
        self._down_of = frozenset()

    @classmethod
    def of(cls, engine) -> Optional["NativeTick"]:
        """The compiled tick for ``engine``'s run, or None for the Python path."""
        native = fast.native()
        if native is None:
            return None
        found = strategies.resolve(engine.cfg.strategy)
        bank_cls = _bank_class(native, getattr(found, "cls", None))
        controllers = engine._controllers
        if bank_cls is None or not controllers or any(type(c) is not found.cls for c in controllers):
            return None
        if not _fits_c(engine.cfg):
            return None
        extra = _extra_args(native, bank_cls, controllers)
        if extra is None:
            return None
        comm = engine.cfg.comm
        try:
            bank = bank_cls(list(controllers), walk._COS, walk._SIN, Telemetry, ROLE_DM,
                            float(comm.range), float(comm.drop), int(comm.period), math.hypot,
                            *extra)
        except (NotImplementedError, OverflowError):   # one the bank refuses: the Python path
            return None
        return cls(bank, engine)

    def load(self, rid: int, controller) -> None:
        """Robot ``rid`` has a new controller (a respawn)."""
        self.bank.load(rid, controller)

    def step(self, tick: int, down: frozenset):
        """(wheels (N, 2), reported: each robot's Telemetry, None if down)."""
        codes, prox, near = self.world.sense_arrays()
        a, b, d = self.world.neighbours()
        if down is not self._down_of:
            self._down = np.zeros(self.n, dtype=np.uint8)
            if down:
                self._down[list(down)] = 1
            self._down_of = down
        wheels, reported = self.bank.step(
            tick, np.ascontiguousarray(codes, dtype=np.int64),
            np.ascontiguousarray(prox, dtype=np.float64),
            np.ascontiguousarray(near, dtype=np.int64) if len(near) else _EMPTY_I,
            self._down, np.ascontiguousarray(a, dtype=np.int64),
            np.ascontiguousarray(b, dtype=np.int64), np.ascontiguousarray(d, dtype=np.float64),
            self.rng)
        return np.frombuffer(wheels, dtype=np.float64).reshape(self.n, 2), reported

    def sent(self) -> set:
        """The robots that broadcast at the last tick stepped (the Python
        path's ``gate.send`` sees their outboxes)."""
        return {rid for rid, flag in enumerate(self.bank.sent()) if flag}

    def sync(self) -> None:
        """Every robot's state back into its Python controller."""
        for rid, controller in enumerate(self.engine._controllers):
            self.bank.store(rid, controller)
