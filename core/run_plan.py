"""One run's plan, built once from its config: what every engine and every
process of the run must agree on before the first tick.

``RunPlan.of(cfg)`` (the in-process engine, the emulator's orchestrator) and
``RunPlan.of_message(msg)`` (a world, gate or robot process, from the
orchestrator's ``config`` message, whose payload ``to_message`` writes) give:
  - ``opinions``: every robot's initial opinion (core/initial.py);
  - ``leader_id``: the designated initial leader, or None (not leader-based,
    or elected from the start);
  - ``down``: the fault schedule's down intervals, robot id -> [(from, to)]
    (core/faults.py); ``crashes`` and ``respawn_at`` (the orchestrator's side);
  - ``radio_seed``: the range gate's random stream (world/rangegate.py
    RangeGate.of_plan builds the gate);
  - ``floor``: the floor's recipe (``FloorPlan``: size, tile, black share and
    the seed of its tile shuffle); the world builds its tiles from it and the
    Rerun view draws the same tiles from it (world/floor.py Floor.of_plan);
  - ``stall_s``: how long a process waits for a tick before it takes the
    run as stalled; ``robot_lease_ms``: the Zenoh lease of the robots (and of
    the router), long enough for the longest scheduled freeze.
The initial poses are the world's (world/world.py World.of_run: drawn from
the root seed alone).
"""
from __future__ import annotations

from typing import NamedTuple

from subcdm.core import strategies
from subcdm.core.config import from_dict, to_dict
from subcdm.core.faults import fault_schedule, longest_down_s
from subcdm.core.initial import initial_leader, initial_opinions
from subcdm.core.seeding import derive_seed

# the Zenoh lease grows with the swarm: at least this many ms per robot (robot_lease_ms)
SCALE_LEASE_MS_PER_ROBOT = 10


class FloorPlan(NamedTuple):
    """What the floor's tiles are made from: ``Floor.of_plan`` (world/floor.py)
    lays them out. Derived here alone, so the world and the Rerun view cannot
    draw two floors."""
    size: float        # m, the arena's side
    tile: float        # m, a tile's side
    black: float       # share of black tiles
    seed: int          # the tile shuffle's seed: the "tiles" stream of the root seed


def floor_plan(arena, black: float, root_seed: int) -> FloorPlan:
    """The floor of an arena (``ArenaParams``) with this black share, drawn from
    ``root_seed`` (the run's seed; a test may give another)."""
    return FloorPlan(arena.size, arena.tile, black, derive_seed(root_seed, "tiles"))


def leader_of(cfg):
    """The initial leader, or None: the strategy's ``has_initial_leader`` hook
    on its params says whether the run has one (the built-in leader-based
    one, but for an election from the start); then the config's leader_id,
    or a robot drawn from the seed."""
    wants = strategies.hook(cfg.strategy, "has_initial_leader")
    if wants is None or not wants(strategies.run_params(cfg)):
        return None
    return cfg.leader_id if cfg.leader_id is not None else initial_leader(cfg.seed, cfg.robots)


def stall_s(cfg) -> float:
    """No tick for this long (wall clock): the run has stalled (a process is gone)."""
    return cfg.emulator.deadline_s * 2 + 10.0


def respawns_of(crashes) -> list:
    """[(robot, crash tick, return tick, life)] of the crashes (core/faults.py)
    after which the robot comes back with a fresh controller: life 1 at a
    robot's first return, 2 at its second, ... The one count of lives: the
    in-process engine makes the controller at the return tick, the emulator
    starts the process at the crash (orchestrator/running/fault_injection.py)."""
    out, lives = [], {}
    for rid, at, back in sorted(crashes, key=lambda c: (c[1], c[0])):
        if back is not None:
            lives[rid] = lives.get(rid, 0) + 1
            out.append((rid, at, back, lives[rid]))
    return out


class RunPlan:
    def __init__(self, cfg, leader_id, down: dict, crashes=()):
        self.cfg = cfg
        self.robots = cfg.robots
        self.opinions = initial_opinions(cfg.seed, cfg.robots)
        self.leader_id = leader_id
        self.down = down
        self.crashes = list(crashes)
        self.schedule = {"down": down, "crashes": self.crashes}
        self.respawn_at = {}      # return tick -> [(robot, life)]
        for rid, _, back, life in respawns_of(self.crashes):
            self.respawn_at.setdefault(back, []).append((rid, life))
        self.radio_seed = derive_seed(cfg.seed, "radio")
        self.floor = floor_plan(cfg.arena, cfg.black, cfg.seed)
        self.stall_s = stall_s(cfg)

    @classmethod
    def of(cls, cfg) -> "RunPlan":
        leader = leader_of(cfg)
        schedule = fault_schedule(cfg, leader)
        return cls(cfg, leader, schedule["down"], schedule["crashes"])

    @classmethod
    def of_message(cls, msg: dict) -> "RunPlan":
        """A process's plan from the orchestrator's config message."""
        down = {int(k): [tuple(iv) for iv in v]
                for k, v in (msg.get("down_schedule") or {}).items()}
        crashes = [tuple(c) for c in msg.get("crashes") or ()]
        return cls(from_dict(msg["config"]), msg.get("leader_id"), down, crashes)

    @property
    def return_ticks(self) -> frozenset:
        """The ticks at which a robot comes back from a scheduled absence (a
        freeze's end, a respawn's return): the gate starts one only once the
        orchestrator has delivered every fault due before it (ctl ``faults``)."""
        return frozenset(b for ivs in self.down.values() for _, b in ivs
                         if b is not None and b < self.cfg.max_ticks)

    @property
    def lease_ms(self) -> int:
        """The Zenoh lease of the world (and of a gate that hosts no router):
        emulator.lease_ms, at least SCALE_LEASE_MS_PER_ROBOT per robot."""
        return max(self.cfg.emulator.lease_ms, SCALE_LEASE_MS_PER_ROBOT * self.cfg.robots)

    @property
    def robot_lease_ms(self) -> int:
        """A frozen robot must keep its Zenoh session: its lease outlasts the
        longest scheduled malfunction even at a slow lock-step pace (5 ticks/s).
        (A robot resumed after a freeze finds it has heard nothing from the
        router for as long as it was frozen; with the router's lease as long
        as the robots' it does not drop its session on waking.)"""
        cfg = self.cfg
        # At scale, at least 10 ms per robot: the router lives in a Python
        # process (the gate's), and while its threads wait for the GIL or the
        # CPU (1000 robots joining on 2 cores) no lease is checked or renewed;
        # when they run again every link looks expired at once (seen: 775 of
        # 1000 closed in the same millisecond with a 1 s lease). 100 robots: 1 s.
        base = self.lease_ms
        down_s = longest_down_s(self.schedule, cfg.tick_rate)
        if not down_s:
            return base
        wall = down_s * cfg.tick_rate / 5.0 if cfg.emulator.clock == "lockstep" \
            else down_s / cfg.emulator.speed
        return max(base, int((wall + 10.0) * 1000))

    def to_message(self) -> dict:
        """The body of the ``config`` message (core/protocol.py)."""
        return {"config": to_dict(self.cfg), "leader_id": self.leader_id,
                "down_schedule": {str(k): v for k, v in self.down.items()},
                "crashes": [list(c) for c in self.crashes]}
