"""Who starts with which opinion and who leads: derived from the root seed alone,
so the orchestrator, the in-process engine and every robot agree without talking."""
from __future__ import annotations

from agent.seeding import stream


def initial_opinions(root_seed: int, robots: int) -> list:
    """Exactly 50:50 (one extra white for an odd swarm), shuffled."""
    ops = [0] * (robots // 2) + [1] * (robots - robots // 2)
    stream(root_seed, "opinions").shuffle(ops)
    return ops


def initial_leader(root_seed: int, robots: int) -> int:
    return stream(root_seed, "leader").randrange(robots)


def is_down(down: dict, rid: int, tick: int) -> bool:
    """Whether a fault schedule (robot id -> [(from_tick, to_tick)]) has the
    robot down at ``tick``."""
    return any(a <= tick < b for a, b in down.get(rid, ()))
