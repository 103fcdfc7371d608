"""One root seed, split into named, independent streams.

A stream's seed is a hash of the root seed and the stream's name, so adding a
stream never shifts another one, and every process (world, gate, each robot)
derives the same numbers without talking to the others.
"""
from __future__ import annotations

import hashlib
import random


def derive_seed(root: int, name: str) -> int:
    digest = hashlib.sha256(f"subcdm/{int(root)}/{name}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def stream(root: int, name: str) -> random.Random:
    """A stdlib generator for one named stream (controllers use these)."""
    return random.Random(derive_seed(root, name))
