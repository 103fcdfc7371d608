"""Initial conditions drawn from the root seed alone: who starts with which
opinion and who leads, so the orchestrator, the in-process engine and every
robot agree without talking."""
from __future__ import annotations

from subcdm.core.seeding import stream


def initial_opinions(root_seed: int, robots: int) -> list:
    """Exactly 50:50 (one extra white for an odd swarm), shuffled."""
    ops = [0] * (robots // 2) + [1] * (robots - robots // 2)
    stream(root_seed, "opinions").shuffle(ops)
    return ops


def initial_leader(root_seed: int, robots: int) -> int:
    return stream(root_seed, "leader").randrange(robots)
